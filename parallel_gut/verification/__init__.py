"""Verification problems shared by tests and benchmarks: :mod:`~parallel_gut.verification.ep`
(manufactured solution, temporal convergence) and :mod:`~parallel_gut.verification.hertz`
(Hertz contact). Import the submodule you need; this package imports nothing itself."""
