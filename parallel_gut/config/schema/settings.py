"""What every table of the schema is made of: a key with its documentation and range.

A field's metadata holds its documentation (``doc``), and where it applies its range
(``min``/``max``, inclusive unless ``min_open``) or its allowed ``choices``; the loader
(config/loading.py) checks every value against them. Also here: the bounds and names that
tables of several models share, and the keys of earlier versions that are gone.
"""
from __future__ import annotations

import copy
import dataclasses
from dataclasses import field

# Upper bounds shared by many keys: they keep a run within a machine (and far beyond any
# scene's needs); the cross-key limits (steps, outputs) are in config/loading.py, the mesh's
# size in mesh/estimate.py.
MAX_TIME_S = 1e6     # simulated times and intervals [s] (11.6 days)
MAX_ARC_CM = 1e4     # arc lengths and coordinates [cm]
# The lower bound of every geometry length (radii, thickness, limb lengths and spacing, slab
# sides, element sizes): 10 um, about the width of one smooth-muscle cell. Below it the
# continuum model of the wall means nothing, and the meshers fail on round-off instead of
# refusing (a slab 1e-300 cm long reached dolfinx's "Box seems to have zero width" and an
# MPI_Abort); a mesh that fine is refused by its size anyway (mesh/estimate.py).
MIN_LENGTH_CM = 1e-3

ZONE_KINDS = ("healthy", "pre_strangulation", "strangulation", "adhesion")

#: Keys of earlier versions that are gone, and what to say instead of "unknown key": the
#: message names the key that does the job now. A file or ``--set`` that still has one is
#: refused (one error line, exit 2) rather than loaded with a value that would be ignored.
REMOVED_KEYS = {
    "contact.pairing_tolerance_cm": (
        "removed (unused since issue 8): the pairing rounds are judged by the residual test "
        "alone (contact/loop.py, at the mechanics' SNES tolerances) and bounded by "
        "contact.max_pairing_iterations; delete the key, or set "
        "contact.max_pairing_iterations"),
}


class ConfigError(ValueError):
    """A configuration problem, with the offending key or file in its message."""


def setting(default, doc, *, min=None, max=None, min_open=False, choices=None):
    """A dataclass field: its default, documentation, range or choices (module doc)."""
    meta = {"doc": doc, "min": min, "max": max, "min_open": min_open, "choices": choices}
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        return field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return field(default=default, metadata=meta)
