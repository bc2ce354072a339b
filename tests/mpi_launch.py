"""The MPI launcher for tests that run ``mpirun -n N python -m fenicsx_drape.cli …`` in a
subprocess (as a user would)."""

import os
import shutil

import pytest


def mpi_launcher():
    """(mpirun path, environment) — skips the test when there is no mpirun. The environment is
    a fresh copy (a child mpirun of a process that imported mpi4py otherwise fails); as root
    Open MPI needs the two ALLOW variables, and oversubscription is allowed for 2 ranks on
    small machines (Open MPI 4 reads OMPI_MCA_*, 5 PRTE_MCA_*); the Makefile sets them too."""
    exe = shutil.which("mpirun") or shutil.which("mpiexec")
    if exe is None:
        pytest.skip("no mpirun")
    env = dict(os.environ)
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    env.setdefault("PRTE_MCA_rmaps_default_mapping_policy", ":oversubscribe")
    return exe, env
