r"""The heavy elastica: an inextensible strip clamped horizontally, bent by its own weight.

Per unit width, weight q = ρ_A g and bending stiffness D; with t = s/L and κ = q L³ / D,

    θ'' = −κ (1 − t) cos θ,   θ(0) = 0,  θ'(1) = 0,   ξ' = cos θ,  ζ' = −sin θ,

θ the slope below the horizontal, (ξ, ζ) = (x, z)/L with z upward (the strip hangs at z ≤ 0).
Solved by shooting from the clamp: θ(0) = 0, θ'(0) = m, integrated towards t = 1 (DOP853).
The hanging strip has θ > 0 on (0, 1] and θ'(1) = 0; miss(m) = θ'(1) increases with m (a
larger clamp curvature lowers cos θ, hence the load's curvature). Far too small an m bends the
strip back up through θ = 0 (the integration stops there, and beyond θ = −π/2 the load would
turn): miss = −1 then. miss(κ/2) = κ ∫₀¹ (1 − t)(1 − cos θ) dt ≥ 0, so m is the root of miss in
(0, κ/2] (brentq; miss is smooth about the root). (Shooting from the free end instead is ill-conditioned for κ ≳ 50:
the tip angle lies within 10⁻² of π/2, where θ ≡ π/2 is itself a solution.)

Peirce's cantilever test reads the overhang l at which the chord from the clamp to the tip
lies at 41.5° below the horizontal; the elastica reaches that chord angle at
κ* = :func:`kappa_at_chord_angle` (41.5°) ≈ 8.004, so the bending length is
c = l / κ*^{1/3} and D = ρ_A g c³ = ρ_A g l³ / κ* (Peirce's c = l/2 takes κ* = 8).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import integrate, optimize


@dataclass
class ElasticaShape:
    """Dimensionless shape: ``t`` = s/L, ``theta``, ``x`` = x/L, ``z`` = z/L (z ≤ 0)."""

    kappa: float
    t: np.ndarray
    theta: np.ndarray
    x: np.ndarray
    z: np.ndarray

    @property
    def chord_angle_deg(self) -> float:
        """Angle of the chord clamp → tip below the horizontal [°]."""
        return math.degrees(math.atan2(-self.z[-1], self.x[-1]))


def _rhs(kappa):
    def f(t, y):
        c, s = math.cos(y[0]), math.sin(y[0])
        return [y[1], -kappa * (1.0 - t) * c, c, -s]
    return f


def _bends_back_up(t, y):
    return y[0]


_bends_back_up.terminal = True
_bends_back_up.direction = -1


def _shoot(kappa, m, t_eval=None):
    return integrate.solve_ivp(_rhs(kappa), (0.0, 1.0), [0.0, m, 0.0, 0.0], method="DOP853",
                               rtol=1e-11, atol=1e-12, t_eval=t_eval,
                               events=None if t_eval is not None else _bends_back_up)


def _miss(kappa, m):
    """θ'(1), or −1 when θ returns through 0 before t = 1."""
    if m <= 0.0:
        return -1.0
    sol = _shoot(kappa, m)
    if sol.t_events[0].size:
        return -1.0
    return float(sol.y[1, -1])


def heavy_elastica(kappa, n=401) -> ElasticaShape:
    """The elastica for κ = ρ_A g L³ / D at ``n`` equally spaced points of t ∈ [0, 1]."""
    kappa = float(kappa)
    if not (kappa >= 0.0 and math.isfinite(kappa)):
        raise ValueError(f"κ must be finite and >= 0, got {kappa}")
    t = np.linspace(0.0, 1.0, n)
    if kappa == 0.0:
        return ElasticaShape(0.0, t, np.zeros(n), t.copy(), np.zeros(n))
    m = optimize.brentq(lambda mm: _miss(kappa, mm), 0.0, 0.5 * kappa,
                        xtol=1e-14 * kappa, rtol=1e-14)
    y = _shoot(kappa, m, t_eval=t).y
    return ElasticaShape(kappa, t, y[0], y[2], y[3])


def chord_angle(kappa) -> float:
    """Chord angle of the elastica below the horizontal [°] for κ."""
    return heavy_elastica(kappa, n=2).chord_angle_deg


@functools.lru_cache(maxsize=16)
def kappa_at_chord_angle(angle_deg=41.5) -> float:
    """κ at which the chord clamp → tip lies ``angle_deg`` below the horizontal (brentq)."""
    if not 0.0 < angle_deg < 80.0:
        raise ValueError(f"chord angle must lie in (0°, 80°), got {angle_deg:g}°")
    return optimize.brentq(lambda k: chord_angle(k) - angle_deg, 1e-3, 200.0, xtol=1e-12,
                           rtol=1e-13)
