"""parallel_gut: MPI-parallel electromechanics of intestinal motility with self-contact.

``__version__`` is the package's one version number: pyproject.toml reads it from here
(``[tool.setuptools.dynamic]``), ``python -m parallel_gut --version`` prints it and every
summary.json records it (parallel_gut/io/provenance.py).
"""
__version__ = "0.1.0"
