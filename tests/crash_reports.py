"""A pytest plugin (loaded by tests/conftest.py): the Python stack of a pytest-xdist worker
that dies of a signal, printed again at the end of the run.

A worker that crashes (SIGSEGV, SIGBUS, SIGABRT, SIGFPE) writes faulthandler's stack of every
thread to its stderr, which reaches the run's output at the moment of the crash, in the middle
of the progress dots; a log that keeps only the run's last lines (CI) then shows no more than
xdist's "worker 'gw0' crashed while running …". Here each worker writes that stack into a file
of its own instead (faulthandler.enable(file)), in a directory the controlling process makes,
and the controller prints every non-empty file in the terminal summary, after the failures.
"""

import faulthandler
import os
import shutil
import tempfile

import pytest

#: the environment variable that hands the controller's directory to its workers
CRASH_DIR = "FENICSX_DRAPE_CRASH_DIR"


@pytest.hookimpl(trylast=True)        # after pytest's own faulthandler plugin has enabled its
def pytest_configure(config):
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None:
        # the controller (or a run without xdist, whose own crash ends the run in plain view):
        # the directory exists before the workers start, and they inherit the variable
        if config.pluginmanager.hasplugin("xdist"):
            config._crash_dir = tempfile.mkdtemp(prefix="fenicsx-drape-crashes-")
            os.environ[CRASH_DIR] = config._crash_dir
        return
    directory = os.environ.get(CRASH_DIR)
    if directory and os.path.isdir(directory):
        # kept open for the life of the worker: faulthandler writes to the descriptor
        config._crash_file = open(os.path.join(directory, f"{worker}-{os.getpid()}.txt"), "w")
        faulthandler.enable(file=config._crash_file, all_threads=True)


#: frames of the test harness, left out of the printed stack (the innermost frames, the
#: test's and the code's, come first in faulthandler's order and are what the reader wants)
HARNESS = ("/_pytest/", "/pluggy/", "/xdist/", "/execnet/", '"<string>"')


def _without_harness_frames(text: str) -> str:
    """faulthandler's dump with the harness's frames left out, one line saying how many."""
    lines, dropped = [], 0
    for line in text.splitlines():
        if line.lstrip().startswith("File ") and any(h in line for h in HARNESS):
            dropped += 1
            continue
        if dropped:
            lines.append(f"  ({dropped} frames of pytest, pluggy, xdist and execnet)")
            dropped = 0
        lines.append(line)
    if dropped:
        lines.append(f"  ({dropped} frames of pytest, pluggy, xdist and execnet)")
    return "\n".join(lines)


def pytest_terminal_summary(terminalreporter, config):
    directory = getattr(config, "_crash_dir", None)
    if directory is None:
        return
    for name in sorted(os.listdir(directory)):
        with open(os.path.join(directory, name)) as f:
            text = f.read()
        if text.strip():
            worker, pid = name[:-len(".txt")].rsplit("-", 1)
            terminalreporter.section(f"worker {worker} (pid {pid}) died: its Python stack",
                                     sep="=", red=True)
            terminalreporter.line(_without_harness_frames(text).rstrip())


def pytest_unconfigure(config):
    directory = getattr(config, "_crash_dir", None)
    if directory is not None:
        shutil.rmtree(directory, ignore_errors=True)
        if os.environ.get(CRASH_DIR) == directory:
            del os.environ[CRASH_DIR]
