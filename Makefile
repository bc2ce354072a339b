# fenicsx-drape build/test entry points (Debian 12 bookworm: dolfinx 0.5.2; Debian 13 trixie: 0.9.0).
#
#   make deps        install the Debian packages below with apt (only the missing ones)
#   make venv        .venv on Debian's /usr/bin/python3 (--system-site-packages) + editable install
#   make test        fast test suite, with every demos/*.py script run in its --quick mode
#                    (tests/test_demos.py)         make test-slow   only the tests marked `slow`
#   make demo        run $(DEMO) (default: the 4-ply hemisphere, coarse 10 mm, ~10 min on one
#                    core) into $(DEMO_OUT), then `fenicsx-drape post` for scenes with tools
#                    (shear maps, draw-in, punch force, meridians, wrinkles in $(DEMO_OUT)/post);
#                    DEMO=demos/NAME.py runs that literate demo script in full instead
#   make bench       run every benchmarks/*.py
#   make hemisphere-figures   post-process $(HEMISPHERE_RESULT) and copy the README's two PNGs
#   make clean
#
# Everything Python-related goes through /usr/bin/python3 or .venv/bin/python, never through the
# first `python3` on PATH (that may be a pyenv/conda interpreter that cannot see Debian's dolfinx).

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := test
.DELETE_ON_ERROR:

SYSTEM_PYTHON := /usr/bin/python3
VENV          := .venv
VPY           := $(VENV)/bin/python
STAMP         := $(VENV)/.fenicsx-drape-installed
DEMO          ?= demos/hemisphere.toml
DEMO_OUT      ?= results/$(basename $(notdir $(DEMO)))
HEMISPHERE_RESULT ?= results/hemisphere
PYTEST_ARGS   ?=
# pytest-xdist workers for `make test` (0: one process); test files stay whole on one worker
PYTEST_JOBS   ?= 2

# Debian packages (all exist in bookworm and trixie). numpy, mpi4py, petsc4py, basix, ffcx, ufl come
# with python3-dolfinx-real. python3-wheel: setuptools < 70 (bookworm) needs it for editable installs.
DEB_PKGS := python3-dolfinx-real python3-gmsh python3-numba python3-numpy python3-scipy python3-h5py \
            python3-pytest python3-matplotlib python3-venv python3-pip python3-setuptools python3-wheel \
            python3-meshio python3-pytest-xdist openmpi-bin
# Installed where the release has them, skipped (with a note) where not: ezdxf (an independent
# reader of the DXF outlines and flat patterns in the tests), CalculiX (the export
# round trip through a real structural solver; Debian 13 has no calculix-ccx, its test skips).
DEB_OPTIONAL := calculix-ccx python3-ezdxf

SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

# --- Open MPI settings for the targets that run code (values from the environment win) ----------
# root (CI, chroots): mpirun refuses to start without these two (Open MPI 4 and 5).
# oversubscribe: more ranks than cores; Open MPI 4 reads OMPI_MCA_*, Open MPI 5 (PRRTE) PRTE_MCA_*.
# btl: shared memory + self only; without it Open MPI 5 in a chroot prints TCP "Unable to find
#      reachable pairing" warnings. The shared-memory BTL is `vader` in 4.x and `sm` in 5.x
#      (evaluated when the recipe runs, i.e. after `deps` has installed Open MPI).
RUN_TARGETS := test test-slow demo bench
$(RUN_TARGETS): export OMPI_ALLOW_RUN_AS_ROOT ?= 1
$(RUN_TARGETS): export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM ?= 1
$(RUN_TARGETS): export OMPI_MCA_rmaps_base_oversubscribe ?= 1
$(RUN_TARGETS): export PRTE_MCA_rmaps_default_mapping_policy ?= :oversubscribe
$(RUN_TARGETS): export OMPI_MCA_btl ?= $(shell ompi_info --version 2>/dev/null | grep -q 'Open MPI v[0-4]\.' && echo self,vader || echo self,sm)
# singleton: a process that calls MPI_Init without mpirun (the CLI of `make demo`, each pytest
#      worker) forks no `orted` daemon on Open MPI 4 (Open MPI 5 forks none and ignores this).
$(RUN_TARGETS): export OMPI_MCA_ess_singleton_isolated ?= 1
# subprocesses that call `python3`/`python` (e.g. `mpirun -n 2 python3 …`) get the venv too
$(RUN_TARGETS): export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)

.PHONY: deps venv test test-slow demo bench clean print-deps hemisphere-figures

deps:
	@command -v dpkg-query >/dev/null || { echo "deps: needs Debian 12/13 (dpkg/apt)" >&2; exit 1; }
	@installed() { dpkg-query -W -f='$${Status}' "$$1" 2>/dev/null | grep -q 'install ok installed'; }; \
	available() { apt-cache policy "$$1" 2>/dev/null | grep -q 'Candidate: [0-9]'; }; \
	missing=""; optional=""; \
	for p in $(DEB_PKGS); do installed "$$p" || missing="$$missing $$p"; done; \
	for p in $(DEB_OPTIONAL); do installed "$$p" || optional="$$optional $$p"; done; \
	if [ -n "$$missing" ]; then \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get update -q; \
	fi; \
	for p in $$optional; do \
	  if available "$$p"; then missing="$$missing $$p"; \
	  else echo "deps: $$p is not in this release's archive: what needs it is skipped"; fi; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "deps: installing:$$missing"; \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $$missing; \
	else \
	  echo "deps: all $(words $(DEB_PKGS)) Debian packages present"; \
	fi

# The editable install is redone when pyproject.toml changes, and always when the venv cannot find
# this checkout's fenicsx_drape (venv missing, python broken or upgraded, checkout moved/copied).
VENV_OK := $(shell $(VPY) -c 'import sys, importlib.util as u; s = u.find_spec("fenicsx_drape"); \
             sys.exit(not (s and s.origin and s.origin.startswith("$(CURDIR)/")))' >/dev/null 2>&1 && echo yes)
ifneq ($(VENV_OK),yes)
.PHONY: $(STAMP)
endif

venv: deps $(STAMP)

$(STAMP): pyproject.toml | deps
	@if ! $(VPY) -c 'import os, sys, sysconfig; sys.exit(sys.prefix == sys.base_prefix or not os.path.isdir(sysconfig.get_path("purelib")))' >/dev/null 2>&1; then \
	  echo "venv: creating $(VENV) from $(SYSTEM_PYTHON) ($$($(SYSTEM_PYTHON) --version), --system-site-packages)"; \
	  rm -rf $(VENV); \
	  $(SYSTEM_PYTHON) -m venv --system-site-packages $(VENV); \
	fi
	@echo "venv: pip install --no-deps --no-build-isolation --no-index -e ."
	@PIP_DISABLE_PIP_VERSION_CHECK=1 $(VPY) -m pip install -q --no-deps --no-build-isolation --no-index -e .
	@touch $@

# pytest exit code 5 (no tests collected) fails the target like any other non-zero code.
test: venv
	$(VPY) -m pytest -q -n $(PYTEST_JOBS) --dist loadfile --durations=12 $(PYTEST_ARGS)

test-slow: venv
	$(VPY) -m pytest -q -m slow $(PYTEST_ARGS)

demo: venv
	@[ -f "$(DEMO)" ] || { echo "demo: $(DEMO) not found" >&2; exit 1; }
ifeq ($(suffix $(DEMO)),.py)
	$(VPY) $(DEMO) --output $(DEMO_OUT)
else
	$(VENV)/bin/fenicsx-drape run $(DEMO) --output $(DEMO_OUT)
	@if grep -q '^\[tooling\]' "$(DEMO)"; then $(VENV)/bin/fenicsx-drape post $(DEMO_OUT); fi
endif

bench: venv
	@shopt -s nullglob; files=(benchmarks/*.py); failed=""; \
	[ $${#files[@]} -gt 0 ] || { echo "bench: no benchmarks/*.py" >&2; exit 1; }; \
	for f in "$${files[@]}"; do \
	  echo "=== bench: $$f"; \
	  $(VPY) "$$f" || failed="$$failed $$f"; \
	done; \
	[ -z "$$failed" ] || { echo "bench: FAILED:$$failed" >&2; exit 1; }

# docs/img/hemisphere_*.png (README) from a finished hemisphere run; the plots and postprocess.json
# stay in $(HEMISPHERE_RESULT)/post/ (not committed).
hemisphere-figures: venv
	$(VENV)/bin/fenicsx-drape post $(HEMISPHERE_RESULT)
	cp $(HEMISPHERE_RESULT)/post/shear_maps.png docs/img/hemisphere_shear.png
	cp $(HEMISPHERE_RESULT)/post/punch_force.png docs/img/hemisphere_punch_force.png

print-deps:                       # used by .ci/chroot.sh
	@echo $(DEB_PKGS)

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache
	find . -name __pycache__ -type d -prune -not -path './.git/*' -exec rm -rf {} +
