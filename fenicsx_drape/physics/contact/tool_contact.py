r"""Tool–ply contact: the nodes of a ply against a rigid tool's surface (:func:`tool_contact`,
state in :class:`ToolContact`; conventions: :mod:`fenicsx_drape.physics.contact`).

The tool's proximity culling gives the candidate nodes and ``gap(points) -> (g, n, closest)``
their signed distance g (> 0 outside) and outward unit normal n; the kernel uses the gap
g − offset, offset = half the ply thickness, and the law of
:func:`fenicsx_drape.physics.contact.law.penalty_friction`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from fenicsx_drape.physics.contact.law import (ACC_FRICTION, FASTMATH, N_ACC, N_STATS, STAT_ACTIVE,
                                               STAT_FX, STAT_FZ, STAT_MAX_PENETRATION,
                                               penalty_friction, released_friction, tally)
from fenicsx_drape.physics.contact.penalty import ALPHA_TOOL
from fenicsx_drape.physics.geometry import U1, U2, U3


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def tool_contact(nodes, gap, normal, v, v_tool, mass, area, dt, offset, alpha_n, alpha_t, mu,
                 damping_ratio, ft, stamp, step, f, pressure, stats, acc):
    """Node-to-rigid-surface penalty contact with regularised Coulomb friction.

    nodes (m,) int: candidate nodes (owned, from the tool's culling); gap (m,): the tool's
    signed distance g of those nodes (> 0 outside, the kernel subtracts ``offset`` = h/2);
    normal (m, 3): outward unit normal n; v (3N,): node velocities (v_{n+½}); v_tool (m, 3) or
    (1, 3): tool velocity at the contact points (one row: a translating tool); mass (3N,):
    lumped mass per entry; area (N,): nodal area (for the pressure); k = alpha_n m/Δt²,
    k_t = alpha_t m/Δt²; damping_ratio ζ: optional normal viscous damping 2ζ√(k m).
    State: ft (N, 3) stored tangential force, stamp (N,) int64 last step in contact (init −2).
    Output: f (3N,) += force on the nodes; pressure (N,) += f_n/area; stats (6,) overwritten;
    acc (2,) += [friction, damping dissipation] (friction: also of the nodes that left the contact
    since the last evaluation, :func:`~fenicsx_drape.physics.contact.law.released_friction`; a
    node that left the candidates as well is not counted). The node index is read as an unsigned
    integer (the candidates are node numbers, ≥ 0).
    """
    stats[:] = 0.0
    inv_dt2 = 1.0 / (dt * dt)
    one_row = v_tool.shape[0] == 1
    for c in range(nodes.shape[0]):
        i = np.uint64(nodes[c])
        e = i * U3
        g = gap[c] - offset
        m = mass[e]
        kt = alpha_t * m * inv_dt2
        r = 0 if one_row else c
        vx = v[e] - v_tool[r, 0]
        vy = v[e + U1] - v_tool[r, 1]
        vz = v[e + U2] - v_tool[r, 2]
        if g >= 0.0:
            if stamp[i] == step - 1:              # left the contact since the last evaluation
                acc[ACC_FRICTION] += released_friction(vx, vy, vz, kt, dt, ft, i)
            continue
        k = alpha_n * m * inv_dt2
        c_d = 2.0 * damping_ratio * math.sqrt(k * m) if damping_ratio > 0.0 else 0.0
        fx, fy, fz, fn, df, dd, en = penalty_friction(
            g, normal[c, 0], normal[c, 1], normal[c, 2], vx, vy, vz, k, kt, mu, c_d, dt, ft, i,
            stamp, step)
        f[e] += fx
        f[e + U1] += fy
        f[e + U2] += fz
        pressure[i] += fn / area[i]
        tally(stats, acc, g, fx, fy, fz, en, df, dd)


@dataclass
class ToolContact:
    """State of one tool's contact with one ply (the per node–tool stick springs).

    ``evaluate`` wraps :func:`tool_contact`; ``stats``/``acc`` as documented there. Create one
    per (tool, ply); ``n_nodes`` = local nodes of the ply (owned + ghosts; only owned nodes
    should be candidates)."""

    n_nodes: int
    mu: float
    offset: float                       # half the ply thickness
    alpha_n: float = ALPHA_TOOL
    alpha_t: float = ALPHA_TOOL
    damping_ratio: float = 0.0
    ft: np.ndarray = field(init=False, repr=False)
    stamp: np.ndarray = field(init=False, repr=False)
    stats: np.ndarray = field(init=False, repr=False)
    acc: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.ft = np.zeros((self.n_nodes, 3))
        self.stamp = np.full(self.n_nodes, -2, dtype=np.int64)
        self.stats = np.zeros(N_STATS)
        self.acc = np.zeros(N_ACC)

    def evaluate(self, nodes, gap, normal, v, v_tool, mass, area, dt, step, f, pressure):
        v_tool = np.asarray(v_tool, dtype=float).reshape(-1, 3)
        tool_contact(nodes, gap, normal, v, v_tool, mass, area, dt, self.offset, self.alpha_n,
                     self.alpha_t, self.mu, self.damping_ratio, self.ft, self.stamp, step, f,
                     pressure, self.stats, self.acc)

    @property
    def n_active(self) -> int:
        return int(self.stats[STAT_ACTIVE])

    @property
    def max_penetration(self) -> float:
        return float(self.stats[STAT_MAX_PENETRATION])

    @property
    def friction_dissipation(self) -> float:
        return float(self.acc[ACC_FRICTION])

    @property
    def tool_force(self) -> np.ndarray:
        """The reaction on the tool (minus the force on the ply), last evaluation."""
        return -self.stats[STAT_FX:STAT_FZ + 1].copy()

