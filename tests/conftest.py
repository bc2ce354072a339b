"""Test configuration: run from the project root, import tests/references.py by name, and set
the environment of the suite's processes (tests/test_suite_environment.py checks the three).

- PETSC_OPTIONS=-no_signal_handler, PYTHONFAULTHANDLER=1: a process that dies of a signal
  (SIGSEGV, SIGBUS, SIGFPE) in a pytest-xdist worker shows up as "node down: Not properly
  terminated" and nothing else, because PETSc's signal handler (installed when dolfinx imports
  petsc4py) takes the signal before Python's faulthandler, writes its message into pytest's
  capture and aborts (exit 59). With PETSc's handler off, faulthandler prints the Python stack
  of every thread to the worker's stderr (shown in the run's output) and the process dies of
  the signal.
- OMPI_MCA_ess_singleton_isolated=1: on Open MPI 4 (Debian 12) every process that initialises
  MPI without mpirun (each xdist worker, each CLI subprocess) forks an `orted` daemon and dies
  silently (exit 195) if that daemon goes away; isolated, it starts none (0.2 s less per
  process). Open MPI 5 (Debian 13) starts no daemon for a singleton and ignores the setting.
  Processes started by mpirun are not singletons and are not affected.

- A crashed xdist worker's Python stack is printed again after the failures (tests/crash_reports.py),
  where a log that keeps only the run's tail still shows it.

All three go through the environment, so the CLI and mpirun subprocesses of the tests inherit
them; they are set before any test module imports mpi4py or petsc4py.
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
os.chdir(ROOT)          # scenes are referenced as demos/*.toml

os.environ.setdefault("PETSC_OPTIONS", "-no_signal_handler")
os.environ.setdefault("PYTHONFAULTHANDLER", "1")
os.environ.setdefault("OMPI_MCA_ess_singleton_isolated", "1")

# the hooks of tests/crash_reports.py, as this conftest's own
from crash_reports import pytest_configure, pytest_terminal_summary, pytest_unconfigure  # noqa: E402,F401
