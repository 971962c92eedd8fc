"""The PETSc options database: the one place where the package puts its solver defaults.

Solver choices are PETSc options under a prefix (``-mech_ksp_type``, ``-ep_ts_type``, ...).
:func:`set_defaults` puts the package's defaults into the database without overriding what
the user gave on the command line; a later solver with the same prefix may replace an earlier
*default* (e.g. a direct solver after a fieldsplit one in the same process), never a user's
value. :func:`temporary` sets options for a block and restores the previous values (tests,
verification problems, benchmarks that compare solver settings in one process).
"""
from __future__ import annotations

from contextlib import contextmanager

from petsc4py import PETSc

# Options the package put in the database as defaults, with the value it put.
_DEFAULTED: dict[str, str] = {}


def set_defaults(prefix: str, defaults: dict) -> None:
    """Put ``prefix + key = value`` for each of ``defaults`` unless the user gave the key."""
    opts = PETSc.Options()
    for key, value in defaults.items():
        name = prefix + key
        if not opts.hasName(name) or opts.getString(name) == _DEFAULTED.get(name):
            opts[name] = value
            _DEFAULTED[name] = opts.getString(name)


def replace_defaults(prefix: str, defaults: dict) -> None:
    """:func:`set_defaults`, after removing the package's earlier defaults under ``prefix``
    that ``defaults`` does not name (a preset's options must not linger into the next
    preset's solver in the same process); the user's values stay."""
    opts = PETSc.Options()
    for name in [n for n in _DEFAULTED if n.startswith(prefix) and n[len(prefix):] not in
                 defaults]:
        if opts.hasName(name) and opts.getString(name) == _DEFAULTED[name]:
            opts.delValue(name)
        del _DEFAULTED[name]
    set_defaults(prefix, defaults)


@contextmanager
def temporary(options: dict):
    """Set ``options`` (full names, no leading dash) for the block, as if the user had given
    them; restore the previous values (or absence) afterwards."""
    opts = PETSc.Options()
    previous = {k: (opts.getString(k) if opts.hasName(k) else None) for k in options}
    defaulted = {k: _DEFAULTED.pop(k) for k in options if k in _DEFAULTED}
    for key, value in options.items():
        opts[key] = value
    try:
        yield
    finally:
        for key, value in previous.items():
            if value is None:
                opts.delValue(key)
            else:
                opts[key] = value
        _DEFAULTED.update(defaulted)


def user_gave(name: str) -> bool:
    """Whether option ``name`` is in the database by the user's choice (not as a default)."""
    opts = PETSc.Options()
    return opts.hasName(name) and opts.getString(name) != _DEFAULTED.get(name)
