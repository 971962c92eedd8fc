"""The one plotting set-up of the package: matplotlib's pyplot on the Agg backend.

Figures are written to files only (PNG, on a cluster node with no display, from any rank
count), so the backend is Agg, chosen before pyplot is first imported. The report, the
scaling study and every benchmark get pyplot from here (``plt = pyplot()``); matplotlib is
imported only when a figure is drawn, not when the modules that draw them are.
"""
from __future__ import annotations


def pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt
