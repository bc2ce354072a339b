"""Running a scene file in the test's own process: the tests' helper, not the solver's."""

from mpi4py import MPI

from fenicsx_drape.run import prepare
from fenicsx_drape.scene import load_scene


def run(path, overrides=()):
    """(solver, result) of the scene at ``path`` with ``overrides`` (``key=value``), run on
    MPI.COMM_WORLD without output or progress lines."""
    solver = prepare(load_scene(path, list(overrides)), MPI.COMM_WORLD,
                     log=lambda *a, **k: None)
    return solver, solver.run(None)
