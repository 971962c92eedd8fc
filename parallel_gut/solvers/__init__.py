"""Solvers: the SNES wrapper of the package and the one PETSc-options helper
(:mod:`parallel_gut.solvers.options`)."""
from parallel_gut.solvers.snes import SNESProblem, SolveResult

__all__ = ["SNESProblem", "SolveResult"]
