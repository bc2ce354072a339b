"""The environment tests/conftest.py gives the suite's processes.

- A process that dies of a signal says where. PETSc's signal handler, installed when dolfinx
  initialises petsc4py, turns a SIGSEGV into a silent MPI_Abort (exit 59) inside pytest's
  capture, so that a crashed pytest-xdist worker leaves only "node down: Not properly
  terminated". With PETSC_OPTIONS=-no_signal_handler and PYTHONFAULTHANDLER=1 a subprocess
  that imports dolfinx (and with it PETSc) and then reads address 0 must die of SIGSEGV with
  the Python stack of the faulting line on stderr; the control, PETSc's handler on, must be
  PETSc's abort.
- An MPI process started without mpirun forks no daemon (Open MPI 4's `orted`; Open MPI 5
  starts none anyway).
"""

import os
import signal
import subprocess
import sys
import textwrap

_CRASH = textwrap.dedent("""
    import ctypes, resource
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))     # the deliberate crash leaves no core
    import dolfinx
    from petsc4py import PETSc
    assert PETSc.Sys.isInitialized()
    def read_address_zero():
        return ctypes.string_at(0)
    read_address_zero()
""")

_CHILDREN = textwrap.dedent("""
    import os, subprocess
    from mpi4py import MPI
    assert MPI.COMM_WORLD.size == 1 and MPI.COMM_WORLD.allreduce(2.0) == 2.0
    rows = subprocess.run(["ps", "-o", "ppid=,args=", "-e"], capture_output=True,
                          text=True).stdout.splitlines()
    rows = [r.split(None, 1) for r in rows]
    print([args for ppid, args in rows if int(ppid) == os.getpid() and not args.startswith("ps ")])
""")


def _run(code, env, cwd):
    """``code`` in a fresh interpreter in ``cwd``."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=env, cwd=cwd)


def test_segfault_in_a_test_process_prints_the_python_stack(tmp_path):
    assert "-no_signal_handler" in os.environ.get("PETSC_OPTIONS", "")
    p = _run(_CRASH, dict(os.environ), tmp_path)
    assert p.returncode == -signal.SIGSEGV, (p.returncode, p.stderr)
    assert "Fatal Python error: Segmentation fault" in p.stderr, p.stderr
    assert "read_address_zero" in p.stderr, p.stderr


def test_without_the_setting_petsc_aborts_silently(tmp_path):
    """The control: the same crash with PETSc's handler on is PETSc's MPI_Abort (exit 59), its
    message and no Python stack, which is all a crashed worker could say before."""
    p = _run(_CRASH, dict(os.environ, PETSC_OPTIONS=""), tmp_path)
    assert p.returncode == 59, (p.returncode, p.stderr)
    assert "Caught signal number 11 SEGV" in p.stderr, p.stderr
    assert "read_address_zero" not in p.stderr, p.stderr


def test_a_process_without_mpirun_starts_no_mpi_daemon(tmp_path):
    p = _run(_CHILDREN, dict(os.environ), tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]", p.stdout


_CRASHING_TEST = textwrap.dedent("""
    import ctypes

    def read_address_zero():
        return ctypes.string_at(0)

    def test_dies_of_a_signal():
        read_address_zero()
""")


def test_a_crashed_worker_stack_is_printed_after_the_failures(tmp_path):
    """A pytest-xdist worker that dies of SIGSEGV: its Python stack appears in the run's
    last lines, after xdist's "crashed" failure (tests/crash_reports.py), not only among the
    progress dots. Without the plugin the stack is not there."""
    (tmp_path / "test_crash.py").write_text(_CRASHING_TEST)
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTEST_XDIST_WORKER", "PYTEST_XDIST_WORKER_COUNT", "FENICSX_DRAPE_CRASH_DIR",
                        "PYTEST_ADDOPTS")}
    env["PYTHONPATH"] = os.path.dirname(os.path.abspath(__file__))

    def run(*plugin):
        p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "1", "-p", "no:cacheprovider",
                            *plugin, "test_crash.py"], capture_output=True, text=True,
                           timeout=300, env=env, cwd=tmp_path)
        return p.returncode, p.stdout + p.stderr

    rc, out = run("-p", "crash_reports")
    assert rc == 1, out
    tail = out[out.index("crashed while running"):]
    assert "died: its Python stack" in tail and "read_address_zero" in tail, out
    rc, out = run()
    assert rc == 1 and "died: its Python stack" not in out, out
