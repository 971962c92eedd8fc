"""PETSc options on the command line: telling them from ours, and reporting those never used.

The rule (``python -m parallel_gut --help`` states it):

* everything after a bare ``--`` goes to PETSc verbatim;
* before it, a single-dash token (``-snes_monitor``; not ``-v``/``-h`` nor a number) is a
  PETSc option, and the token after it is its value unless that token starts with ``-``
  (a negative number is a value), or is a positional argument of ours: a command, a
  built-in scene or benchmark name, a ``.toml`` file, or an existing path. So
  ``-snes_monitor ep-cable`` runs ep-cable with ``-snes_monitor``, where PETSc's own rule
  (``PetscOptionsInsertArgs``: any token not starting with ``-`` is the value) would have
  taken the scene name as the option's value and run the default scene. A value that is
  itself such a name goes after ``--``.

PETSc ignores options that no solver reads (misspelled, or under another solver's prefix:
this package's solvers read ``-ep_...`` and ``-mech_...``, not ``-snes_...``).
:func:`warn_unused` reports, at the end of a command, each option the user gave that was
never read, on one ``warning:`` line each. It asks PETSc's options table
(``PetscOptionsUsed``, the flag behind ``-options_left``; petsc4py has no call for it)
through the PETSc library petsc4py loaded. Only the options the command line gave are
checked, never the package's defaults (parallel_gut/solvers/options.py).
"""
from __future__ import annotations

import ctypes
import re
import sys
from typing import Callable

_NUMBER = re.compile(r"^-?\d+(\.\d*)?([eE][-+]?\d+)?$")

#: Options PETSc reads only in PetscFinalize, after the check: never reported.
READ_AT_FINALIZE = frozenset({"options_left", "options_view"})


def _is_option(token: str) -> bool:
    return token.startswith("-") and not token.startswith("--") and len(token) > 2 \
        and not _NUMBER.match(token)


def split(argv: list[str], is_ours: Callable[[str], bool] = lambda token: False
          ) -> tuple[list[str], list[str]]:
    """(our arguments, PETSc's) from ``argv`` by the rule above; ``is_ours(token)``: whether
    a token is one of our positional arguments (never an option's value)."""
    if "--" in argv:
        cut = argv.index("--")
        ours, petsc = split(argv[:cut], is_ours)
        return ours, petsc + argv[cut + 1:]
    ours, petsc = [], []
    i = 0
    while i < len(argv):
        token = argv[i]
        if not _is_option(token):
            ours.append(token)
        else:
            petsc.append(token)
            following = argv[i + 1] if i + 1 < len(argv) else None
            if following is not None and (_NUMBER.match(following) or (
                    not following.startswith("-") and not is_ours(following))):
                petsc.append(following)
                i += 1
        i += 1
    return ours, petsc


def option_names(petsc: list[str]) -> list[str]:
    """The option names (without the dash) among PETSc's arguments, in order, once each."""
    names = [token[1:] for token in petsc if _is_option(token)]
    return list(dict.fromkeys(names))


def _used_flag():
    """PETSc's ``PetscOptionsUsed(options, name, &used)`` through ctypes, or None where the
    library does not offer it. Looked up through petsc4py's extension module, whose
    dependencies include libpetsc."""
    from petsc4py import PETSc
    try:
        function = ctypes.CDLL(PETSc.__file__).PetscOptionsUsed
    except (OSError, AttributeError):
        return None
    function.restype = ctypes.c_int
    function.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.POINTER(ctypes.c_int)]
    return function


def unused(names: list[str]) -> list[str] | None:
    """Those of ``names`` that nothing read from the options database (in this process);
    None if PETSc cannot tell."""
    used_flag = _used_flag()
    if used_flag is None:
        return None
    left = []
    for name in names:
        flag = ctypes.c_int(0)
        if used_flag(None, name.encode(), ctypes.byref(flag)) != 0:
            return None
        if not flag.value and name.lower() not in READ_AT_FINALIZE:
            left.append(name)
    return left


def warn_unused(petsc: list[str], rank: int) -> list[str]:
    """Print (rank 0) one ``warning:`` line per PETSc option of the command line that was
    never used, on stderr; returns their names. Reads this rank's options table only: no
    communication, so it is safe after any failure."""
    names = option_names(petsc)
    if not names:
        return []
    left = unused(names)
    if rank == 0:
        if left is None:
            print("warning: PETSc cannot tell here which options were used; the check for "
                  "unused PETSc options is skipped", file=sys.stderr, flush=True)
        for name in left or []:
            print(f"warning: PETSc option -{name} was never used (misspelled, or not an "
                  f"option of this command's solvers?)", file=sys.stderr, flush=True)
    return left or []
