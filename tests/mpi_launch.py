"""The MPI launcher for tests that run ``mpirun -n N python -m fenicsx_drape.cli …`` in a
subprocess (as a user would)."""

import json
import re

import pytest

from fenicsx_drape.launch import mpirun_environment


def mpi_launcher():
    """(mpirun path, environment) of :func:`fenicsx_drape.launch.mpirun_environment`; skips the
    test when there is no mpirun."""
    exe, env = mpirun_environment()
    if exe is None:
        pytest.skip("no mpirun")
    return exe, env


def last_json_line(stdout: str) -> dict:
    """The last line of a child's output that is a JSON object. Terminal control sequences
    (some MPI installations print a colour reset, ESC [0m, at exit) and other lines are
    skipped."""
    for line in reversed(stdout.splitlines()):
        line = re.sub(r"\x1b\[[0-9;]*m", "", line).strip()
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError(f"no JSON line in the output:\n{stdout}")
