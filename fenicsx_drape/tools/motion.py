r"""How the rigid tools move: the smooth stroke of a prescribed tool (:class:`PrescribedMotion`)
and the step loop's rigid :class:`Tool`, fixed, prescribed or driven by a force.

Every tool is rigid: its geometry (:mod:`fenicsx_drape.tools.analytic`,
:mod:`fenicsx_drape.tools.meshed`) moves by ``translate(d)`` / ``set_position(p)``, and the
tool velocity that friction sees is the change of ``position`` over the step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fenicsx_drape.physics.loads import ramp_value
from fenicsx_drape.tools.checks import positive_length

#: t/mm³ (steel): the default material of a force-driven tool, whose mass its volume gives
STEEL_DENSITY = 7.85e-9


def smooth_step(tau):
    """τ³(10 − 15τ + 6τ²) for τ clipped to [0, 1] (zero velocity and acceleration at both
    ends; the same ramp as the clamps' "smooth")."""
    if isinstance(tau, float):               # the tools' motion, every step: no numpy
        t = min(max(tau, 0.0), 1.0)
    else:
        t = np.clip(tau, 0.0, 1.0)
    return t ** 3 * (10.0 - 15.0 * t + 6.0 * t ** 2)


@dataclass
class PrescribedMotion:
    """Displacement history u(t) = stroke · s(t/duration) · direction of a tool from its start
    position; s is "smooth" (smooth_step), "linear", or "none" (u = stroke at once). The
    punch of the hemisphere scene: stroke 75 mm along (0, 0, −1)."""

    stroke: float
    duration: float
    direction: tuple = (0.0, 0.0, -1.0)
    ramp: str = "smooth"

    def __post_init__(self):
        self.duration = positive_length("motion duration", self.duration)
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or np.linalg.norm(d) == 0.0:
            raise ValueError("motion direction must be a non-zero 3-vector, "
                             f"got {self.direction!r}")
        self.direction = tuple(d / np.linalg.norm(d))
        if self.ramp not in ("smooth", "linear", "none"):
            raise ValueError(f"motion ramp must be 'smooth', 'linear' or 'none', got {self.ramp!r}")

    def _s(self, t):
        tau = float(t) / self.duration
        if self.ramp == "none":
            return 1.0, 0.0
        if self.ramp == "linear":
            return min(max(tau, 0.0), 1.0), (1.0 / self.duration if 0.0 <= tau <= 1.0 else 0.0)
        c = min(max(tau, 0.0), 1.0)
        return float(smooth_step(c)), 30.0 * c * c * (1.0 - c) ** 2 / self.duration

    def displacement(self, t) -> np.ndarray:
        return float(self.stroke) * self._s(t)[0] * np.asarray(self.direction)

    def velocity(self, t) -> np.ndarray:
        return float(self.stroke) * self._s(t)[1] * np.asarray(self.direction)


@dataclass
class Tool:
    """A rigid tool in the step loop: ``geometry`` has gap/candidates/translate/position
    (:mod:`fenicsx_drape.tools.analytic`, :mod:`fenicsx_drape.tools.meshed`); ``motion``
    "fixed", "prescribed" (``prescribed``: a PrescribedMotion from ``start``) or "force"
    (rigid body z̈ = (R_z − F(t))/mass, R_z the plies' reaction)."""

    name: str
    geometry: object
    motion: str = "fixed"
    prescribed: object = None
    force: float = 0.0            # N, downwards (motion = "force")
    force_ramp_time: float = 0.0
    mass: float = 0.0             # t (motion = "force"; 0: automatic)
    friction: float | None = None  # Coulomb coefficient with the plies (None: the solver's)
    start: np.ndarray = None
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))   # over the last step
    force_on_plies: np.ndarray = field(default_factory=lambda: np.zeros(3))  # local, last eval
    work: float = 0.0             # Σ (force on plies)·Δ(tool position), local

    def __post_init__(self):
        self.start = np.array(self.geometry.position, dtype=float)

    def applied_force(self, t: float) -> float:
        if self.force_ramp_time > 0.0:
            return self.force * ramp_value("smooth", t, self.force_ramp_time)
        return self.force

    def displacement(self) -> np.ndarray:
        return np.asarray(self.geometry.position, dtype=float) - self.start
