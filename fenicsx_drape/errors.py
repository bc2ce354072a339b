"""The errors a run can stop with, each naming the problem (a scene's own errors are
:class:`fenicsx_drape.scene.SceneError`)."""


class SolverError(RuntimeError):
    """The run cannot go on (unstable step, divergence): the message says why."""
