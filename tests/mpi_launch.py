"""The MPI launcher for tests that run ``mpirun -n N python -m fenicsx_drape.cli …`` in a
subprocess (as a user would)."""

import pytest

from fenicsx_drape.launch import mpirun_environment


def mpi_launcher():
    """(mpirun path, environment) of :func:`fenicsx_drape.launch.mpirun_environment`; skips the
    test when there is no mpirun."""
    exe, env = mpirun_environment()
    if exe is None:
        pytest.skip("no mpirun")
    return exe, env
