# parallel_gut: set-up, default run and tests on a fresh Debian 12 or 13 machine (as root).
#   make setup   apt packages + .venv (system site packages, so Debian's FEniCSx is visible)
#   make run     the default scene on 2 MPI ranks
#   make test    the test suite, serially and on 2 ranks
#   make test-quick  the unit-level tests (not marked slow), serially and on 2 ranks
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
NP ?= 2
DEBIAN_MAJOR := $(shell cut -d. -f1 /etc/debian_version 2>/dev/null)
APT_PKGS := python3-dolfinx python3-gmsh python3-scipy python3-matplotlib python3-pytest \
            python3-pytest-mpi python3-pytest-timeout python3-hypothesis python3-venv \
            python3-pip python3-setuptools python3-h5py openmpi-bin make git slurm-wlm munge \
            libpmix-dev
ifeq ($(DEBIAN_MAJOR),13)
APT_PKGS += python3-adios2 python3-adios2-mpi
endif
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1
MPIRUN := mpirun -n $(NP)
# Under mpirun a timed-out test ends its rank (and so the job) instead of leaving the other
# rank waiting in a collective.
MPI_PYTEST := $(PY) -m pytest -q --with-mpi --timeout-method=thread

.PHONY: setup run test test-serial test-mpi test-quick bench clean-meshes

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml Makefile
	@missing=$$(for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "apt: installing $$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	fi
	[ -x $(PY) ] || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	$(PY) -m pip install -q --no-build-isolation --no-deps -e .
	@# Debian 12 has no adios2 for Python: the PyPI wheel (serial) serves the checkpoints.
	$(PY) -c "import adios2" 2>/dev/null || $(PY) -m pip install -q adios2
	touch $@

run: setup
	$(MPIRUN) $(PY) -m parallel_gut $(ARGS)

test: setup test-serial test-mpi

test-serial: setup
	$(PY) -m pytest -q --durations=15 --with-mpi tests

test-mpi: setup
	timeout 1500 $(MPIRUN) $(MPI_PYTEST) -m mpi tests

test-quick: setup
	$(PY) -m pytest -q --with-mpi -m "not slow" tests
	timeout 900 $(MPIRUN) $(MPI_PYTEST) -m "mpi and not slow" tests

bench: setup
	$(PY) -m parallel_gut bench $(NAME) $(ARGS)

clean-meshes:
	rm -rf meshes/u-tube-*/ checkpoints/
