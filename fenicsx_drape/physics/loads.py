r"""Prescribed motions and loads of a ply: clamps (node sets moved by a ramped translation,
rotation or in-plane affine map) and follower edge moments m(t) = s(t) m; the load terms
(physics/term.py) of gravity and the edge moments.

The ramp s(t) ∈ [0, 1] is a smooth step τ³(10 − 15τ + 6τ²), linear τ or a jump, τ = t/T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
from mpi4py import MPI

from fenicsx_drape.physics.term import EXTERNAL, Term


# --- clamps ------------------------------------------------------------------------------------

def ramp_value(kind: str, t: float, T: float) -> float:
    """s(t) in [0, 1]: smooth step τ³(10 − 15τ + 6τ²) (zero velocity and acceleration at both
    ends), linear τ, or 1 ('none'), with τ = t/T clipped to [0, 1]."""
    if kind == "none":
        return 1.0
    tau = min(max(t / T, 0.0), 1.0)
    if kind == "linear":
        return tau
    return tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2)


def rotation_matrix(axis, angle_rad: float) -> np.ndarray:
    """Rodrigues' rotation Q = I + sin φ K + (1 − cos φ) K² about the unit ``axis``."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * (K @ K)


def affine_at(A: np.ndarray, s: float, path: str) -> np.ndarray:
    """The in-plane map after a fraction s of the ramp (3x3, z untouched).

    'linear': I + s(A − I), i.e. displacements interpolated linearly. 'pinned_frame': each
    column a_j = A e_j turns from e_j to its final direction at a length ramped linearly from 1
    to |a_j|, so the sides of a pin-jointed frame (|a_j| = 1) keep their length all the way
    (picture frame: the yarns are never compressed on the way).
    """
    if path == "linear":
        return np.eye(3) + s * (A - np.eye(3))
    M = np.eye(3)
    for j in range(2):
        phi0 = 0.0 if j == 0 else 0.5 * math.pi
        phi1 = math.atan2(A[1, j], A[0, j])
        phi1 += 2 * math.pi * round((phi0 - phi1) / (2 * math.pi))
        length = 1.0 + s * (math.hypot(A[0, j], A[1, j]) - 1.0)
        phi = phi0 + s * (phi1 - phi0)
        M[0, j], M[1, j] = length * math.cos(phi), length * math.sin(phi)
    return M


@dataclass
class Clamp:
    """A node set of one ply with a prescribed motion of its held ``components`` (see
    :class:`scene.ClampSpec`)."""

    name: str
    ply: int                      # index into the solver's plies
    nodes: np.ndarray             # local node indices (owned and ghost)
    owned: np.ndarray             # mask of ``nodes`` owned by this rank
    X: np.ndarray                 # (n, 3) reference positions of the nodes
    center: np.ndarray            # (3,)
    A: np.ndarray                 # (3, 3) in-plane affine map embedded in 3D
    displacement: np.ndarray      # (3,)
    rotation_axis: np.ndarray
    rotation_angle: float         # rad
    ramp: str
    ramp_time: float
    affine_path: str = "linear"
    facets: np.ndarray | None = None   # local boundary facets whose nodes are all clamped
    slope: bool = True                 # bending plies: prescribe the edge tangent (normal n̂(t))
    components: tuple = (0, 1, 2)      # the components held (0, 1, 2 = x, y, z); the others free
    held: np.ndarray = field(init=False)      # ``components`` as an index array
    entries: np.ndarray = field(init=False)   # the held entries 3i + c, node by node

    def __post_init__(self):
        self.held = np.asarray(self.components, dtype=np.int64)
        self.entries = (3 * self.nodes[:, None] + self.held[None, :]).ravel()

    def map_at(self, t: float):
        """(M, s u) of x̂(t) = c + M (X − c) + s u, M = Q(sθ)(I + s(A − I))."""
        s = ramp_value(self.ramp, t, self.ramp_time)
        M = affine_at(self.A, s, self.affine_path)
        if self.rotation_angle:
            M = rotation_matrix(self.rotation_axis, s * self.rotation_angle) @ M
        return M, s * self.displacement

    def positions(self, t: float) -> np.ndarray:
        """x̂(t) = c + Q(sθ)(I + s(A − I))(X − c) + s u, shape (n, 3)."""
        M, su = self.map_at(t)
        return self.center + (self.X - self.center) @ M.T + su

    def apply(self, t: float, x: np.ndarray, v: np.ndarray, dt: float) -> None:
        """Move the clamped entries of x (the held components of its nodes) to x̂(t) and set
        v = (x̂ − x_old)/Δt (x_old = x − Δt v before the move), in place: no per-step arrays
        (the step loop calls it every step)."""
        if not hasattr(self, "_Xc"):
            self._Xc = np.ascontiguousarray(self.X - self.center)
        M, su = self.map_at(t)
        _apply_clamp(x, v, self.nodes, self._Xc, self.center, M, su, dt, self.held)

    def normal(self, t: float) -> np.ndarray:
        """Prescribed unit normal n̂(t) of a clamped edge: the clamp's rotation applied to e_z
        (the in-plane affine part keeps the plane, det A > 0 keeps its orientation)."""
        e_z = np.array([0.0, 0.0, 1.0])
        if not self.rotation_angle:
            return e_z
        s = ramp_value(self.ramp, t, self.ramp_time)
        return rotation_matrix(self.rotation_axis, s * self.rotation_angle) @ e_z

    def translation(self, t: float) -> list:
        """The translation part s(t)·u of the prescribed motion (force–displacement curves)."""
        return (ramp_value(self.ramp, t, self.ramp_time) * self.displacement).tolist()


# --- clamps sharing entries --------------------------------------------------------------------
#
# Two clamps of a ply whose node sets overlap may hold the same component of a shared node (an
# edge and a corner, two edges meeting at a corner). Such an entry has one prescribed motion
# (clamps prescribing two are refused, :func:`conflicting_clamps`) and one reaction, reported
# by the first clamp holding it in the scene's order (:func:`reported_entries`), so the
# reactions of all clamps sum to the support force.

#: two clamps' prescribed positions of an entry they share agree to this fraction of the
#: largest reference coordinate of the shared nodes (at least of 1 mm): round-off
MOTION_TOLERANCE = 1e-9
#: the times t_k = k T/n, k = 0…n, T the longer of the two ramps, at which two clamps' motions of
#: a shared entry are compared (after both ramps the motions are constant; on them, smooth
#: functions of the ramps s(t) that agree at so many times only differ in between by design)
MOTION_SAMPLES = 64


def shared_entries(a: Clamp, b: Clamp):
    """(ka, kb, held) of the entries that clamps ``a`` and ``b`` (of the same ply) both hold:
    the positions ka, kb of the shared nodes in ``a.nodes``, ``b.nodes`` and the components
    both hold; empty arrays when they share none (``b`` of another ply shares none)."""
    none = np.zeros(0, dtype=np.int64)
    if a.ply != b.ply:
        return none, none, none
    held = np.intersect1d(a.held, b.held)
    _, ka, kb = np.intersect1d(a.nodes, b.nodes, assume_unique=True, return_indices=True)
    if held.size == 0 or ka.size == 0:
        return none, none, none
    return ka, kb, held


def motion_difference(a: Clamp, b: Clamp, ka, kb, held) -> np.ndarray:
    """max over the times t_k (:data:`MOTION_SAMPLES`) of |x̂_a(t) − x̂_b(t)|, the two clamps'
    prescribed positions of the entries they share: shape (len(ka), len(held))."""
    diff = np.zeros((ka.size, held.size))
    T = max(a.ramp_time, b.ramp_time)
    for t in np.linspace(0.0, T, MOTION_SAMPLES + 1):
        xa = a.positions(t)[ka][:, held]
        xb = b.positions(t)[kb][:, held]
        np.maximum(diff, np.abs(xa - xb), out=diff)
    return diff


def conflicting_clamps(clamps, comm) -> list:
    """The pairs (a, b, n, d) of clamps (in the scene's order, a before b) that prescribe
    different motions to entries they both hold: n the number of such entries (owned, over the
    ranks), d the largest difference of their prescribed positions (mm). The motions of an
    entry agree when |x̂_a(t) − x̂_b(t)| ≤ :data:`MOTION_TOLERANCE` max(1, max |X|) at every
    compared time: two fixed holds always do, whatever their ramps (collective)."""
    pairs = [(a, b) for i, a in enumerate(clamps) for b in clamps[i + 1:] if a.ply == b.ply]
    local = np.zeros((2, len(pairs)))
    for p, (a, b) in enumerate(pairs):
        ka, kb, held = shared_entries(a, b)
        if ka.size == 0:
            continue
        scale = max(1.0, float(np.abs(a.X[ka]).max()))
        diff = motion_difference(a, b, ka, kb, held)
        differ = diff > MOTION_TOLERANCE * scale
        if differ.any():
            local[:, p] = (differ[a.owned[ka]].sum(), diff.max())
    n, d = np.zeros(len(pairs)), np.zeros(len(pairs))
    comm.Allreduce(local[0].copy(), n, op=MPI.SUM)
    comm.Allreduce(local[1].copy(), d, op=MPI.MAX)
    return [(a, b, int(n[p]), float(d[p])) for p, (a, b) in enumerate(pairs) if d[p] > 0.0]


def clamp_conflicts(clamps, ply_names, comm) -> list:
    """A message per pair of :func:`conflicting_clamps`, naming both clamps and their ply
    (``ply_names`` by the clamps' ``ply`` index; collective)."""
    return [f"[clamp '{a.name}'] and [clamp '{b.name}'] prescribe different motions to "
            f"components of nodes of ply '{ply_names[a.ply]}' that both hold ({n} node "
            f"component(s), up to {d:.3g} mm apart): a clamped component has one motion; let one "
            f"clamp hold it (a smaller box, fewer components) or give both the same motion"
            for a, b, n, d in conflicting_clamps(clamps, comm)]


def reported_entries(clamps) -> list:
    """Per clamp, the mask over its ``entries`` of those whose reaction it reports: owned by
    this rank and held by no clamp of the same ply before it in the scene's order (each
    clamped entry reported once, by the first clamp that holds it)."""
    out = []
    for i, c in enumerate(clamps):
        k = len(c.held)
        mask = np.repeat(c.owned, k).reshape(-1, k)
        for e in clamps[:i]:
            ka, kb, held = shared_entries(c, e)
            if ka.size:
                mask[np.ix_(ka, np.flatnonzero(np.isin(c.held, held)))] = False
        out.append(mask.ravel())
    return out


@numba.njit(cache=True, fastmath=True)
def _apply_clamp(x, v, nodes, Xc, center, M, su, dt, held):
    """x̂_i = c + M Xc_i + s u for the clamped nodes, the components r ∈ ``held`` of each;
    v_i = (x̂_i − (x_i − Δt v_i))/Δt."""
    for k in range(nodes.shape[0]):
        d = 3 * nodes[k]
        for r in held:
            xn = center[r] + M[r, 0] * Xc[k, 0] + M[r, 1] * Xc[k, 1] + M[r, 2] * Xc[k, 2] + su[r]
            v[d + r] = (xn - (x[d + r] - dt * v[d + r])) / dt
            x[d + r] = xn


@dataclass
class EdgeMoment:
    """A moment per unit reference length m(t) = s(t)·m on boundary edges of a ply (a follower
    moment about the edge tangent; positive rolls the edge towards the ply's +normal side;
    see :func:`bending.edge_rotation_variation`)."""

    name: str
    ply: int
    facets: np.ndarray
    moment: float                 # N·mm/mm
    ramp: str
    ramp_time: float

    def value(self, t: float) -> float:
        return ramp_value(self.ramp, t, self.ramp_time) * self.moment


# --- load terms (physics/term.py) --------------------------------------------------------------

class GravityTerm(Term):
    """The weight of a ply, f = m_phys g per entry: the lumped mass before mass scaling (gravity
    acts on the physical mass, not the scaled one). A dead load: constant in time."""

    name = "gravity"
    adds_to = EXTERNAL
    time_dependent = False

    def __init__(self, ply, gravity):
        g = np.zeros(3) if gravity is None else np.asarray(gravity, dtype=float)
        self.f_gravity = (ply.mass.reshape(-1, 3) / ply.mass_scaling * g).ravel()

    def force(self) -> np.ndarray:
        return self.f_gravity


class EdgeMomentTerm(Term):
    """The edge-moment loads of a ply, δW_m = Σ_j m_j(t) ∫_{Γ_j} δφ ds₀ (follower moments,
    bending.edge_rotation_variation): their form is the bending term's (same facet tags), the
    values m_j(t) = s(t) m_j of ``moments`` (:class:`EdgeMoment`) set at each time."""

    name = "edge moments"
    adds_to = EXTERNAL
    time_dependent = True

    def __init__(self, bending, moments):
        self.bending = bending
        self.moments = list(moments)

    def set_time(self, t: float) -> None:
        for c, m in zip(self.bending.bend.moment, self.moments):
            c.value = m.value(t)

    def force(self) -> np.ndarray:
        return self.bending.bend.moment_force()
