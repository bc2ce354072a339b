r"""Implicit yarn tension on the P1 lattice: the stretch of every warp and weft yarn segment
resolved after the explicit predictor, with its real compliance (docs/implicit-tension.md).

Segments. On the aligned lattice every warp (weft) yarn line (:mod:`fenicsx_drape.model.
yarn_lines`) is a chain of nodes x_0 … x_{n−1}; its segment j joins x_j and x_{j+1}, with rest
length ℓ_j, tributary width w_j (the width of yarn it stands for: the mean of its two nodes'
½|(X_q − X_p)·a⊥|, the gaps to the neighbouring lines) and axial stiffness

    k_j = C w_j / ℓ_j   (C = C11 for the warp, C22 for the weft; × the law's compression
                         factor while the segment is shorter than ℓ_j),

so that its force T_j = k_j C_j, C_j(x) = |x_{j+1} − x_j| − ℓ_j, is the law's N = C ε over the
width w_j.

The step. The explicit predictor (every force but the yarn tension) gives x*, v*; the tension
at the end of the step is then implicit (backward Euler in the tension alone):

    x = x* + h² M⁻¹ f_T(x),   f_T(x) = −∇C(x)ᵀ T,   v = v* + (x − x*)/Δt_x,

with h² = Δt Δt_x / (1 + ½ c Δt) for the damped leapfrog of
:mod:`fenicsx_drape.solver.integrator` (velocity step Δt, position step Δt_x, damping c).
With the multipliers λ_j = h² T_j and the compliances α_j = 1/(k_j h²) = ℓ_j/(C w_j h²) this is
the compliant-constraint system (XPBD, Macklin et al. 2016; the fast projection of Goldenthal
et al. 2007 is its limit α → 0):

    g(x, λ) = M (x − x*) + ∇C(x)ᵀ λ = 0,      c_j(x, λ) = C_j(x) − α_j λ_j = 0.

Its solution is sought by sweeps of a quasi-Newton iteration, one yarn family at a time (block
Gauss–Seidel, warp then weft). For the family F, with both residuals evaluated exactly,

    (J_F M̃⁻¹ J_Fᵀ + α) Δλ = c − J_F M̃⁻¹ g,      Δx = −M̃⁻¹ (g + J_Fᵀ Δλ),

J_F = ∇C_F(x). Row j of J_F M̃⁻¹ J_Fᵀ couples segment j only to j ± 1 of its own line (a node is
on at most one line of a family), so the system is tridiagonal per line and is solved exactly,
line by line, by the Thomas algorithm (:func:`thomas`) in O(n): the row multiplied by
κ_j = 1/α_j = k_j h²,

    −κ_j (n_{j−1}·W̃_j n_j) Δλ_{j−1} + (1 + κ_j n_j·(W̃_j + W̃_{j+1}) n_j) Δλ_j
        − κ_j (n_j·W̃_{j+1} n_{j+1}) Δλ_{j+1} = κ_j (C_j − n_j·(u_{j+1} − u_j)) − λ_j,

n_j the unit segment direction, W̃ = M̃⁻¹ per node (0 on clamped entries), u = W̃ g, is
strictly diagonally dominant (so the Thomas algorithm needs no pivoting) and stays valid for a
segment of zero stiffness (compression factor 0: the row gives λ_j + Δλ_j = 0).
M̃ = M + D_G is the lumped mass plus a bound of the geometric stiffness Σ λ_j ∇²C_j that the
tridiagonal Jacobian leaves out: per node the 3 × 3 block D_G,i = Σ_{j∋i} 2|λ_j|/|x_{j+1} − x_j|
(I − n_j n_jᵀ), so that M̃ ≥ M + Σ λ_j ∇²C_j (((u_a − u_b)ᵀP(u_a − u_b) ≤ 2 u_aᵀPu_a + 2 u_bᵀPu_b
for P = I − n nᵀ) and along a straight line M̃ = M in the yarn direction. (A compressed
segment's λ_j ∇²C_j is negative semidefinite and needs no bound for that inequality, but its
term is kept: without it a kicked net at strain −10⁻³ and 150× the explicit step diverges,
docs/implicit-tension.md.) The correction of the
balance residual g then does not overshoot when the tension's transverse (string) frequency
ω_s has h ω_s > 1, and the fixed point is the exact implicit step (g = 0, c = 0), not the
linearised one of plain XPBD (which drops g).

Stopping criterion, after each sweep (warp and weft): both residuals as strains,

    r_c = max_j |κ_j C_j − λ_j| / (k_j h² ℓ_j),   r_g = max_e |x_e − x*_e + W_e (∇Cᵀλ)_e| / ℓ_min
        (W = M⁻¹, free entries),

stop when max(r_c, r_g) ≤ ``tol`` (or after ``max_sweeps``, reported). The multipliers start
from the last step's, scaled by h²_new/h²_old (warm start).

Cost. A sweep makes two passes over the segments of both families (:func:`constraint_impulse`:
∇Cᵀλ, the geometric bound G, the segments' geometry and r_c in one pass): one after the warp
solve, for the weft's; one after the weft solve, which is both the residual of the sweep and
the start of the next sweep's warp solve. The line solves read the segments' geometry from it
(the positions do not move within a family's solve until its end).

Output: T_j = λ_j / h² (N), N_j = T_j / w_j (N/mm, the N11 or N22 of the segment's yarn), the
nodal tension force f_T = −∇C(x)ᵀλ / h² (for the energy balance: its work over the step is
W_T = f_T·(x − xₙ)), the stored energy U_T = Σ ½ k_j C_j².

No MPI here: the lines are whole in the arrays given (on several processes the time loop
gathers them on rank 0, :mod:`fenicsx_drape.solver.yarn_gather`).

It lives in solver/, not physics/: it is no force term of :mod:`fenicsx_drape.physics.term`
(no force at xₙ for the loop to sum) but a correction of the step's positions and velocities,
part of the time integration beside :mod:`fenicsx_drape.solver.integrator`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from fenicsx_drape.model.yarn_lines import WARP, WEFT, YarnLines, cross_chords, hinge_width

__all__ = ["YarnChains", "yarn_chains", "segment_widths", "thomas", "ImplicitYarnTension",
           "TensionSolve", "explicit_tension_time_step", "cell_segments", "cell_tension", "WARP",
           "WEFT"]


@dataclass
class YarnChains:
    """The segments of the lines of one yarn family: line k is the nodes
    ``nodes[offsets[k]:offsets[k + 1]]`` and its segments are
    ``offsets[k] − k … offsets[k + 1] − k − 2`` of the per-segment arrays."""

    family: int
    offsets: np.ndarray            # (n_lines + 1,) int64
    nodes: np.ndarray              # (offsets[-1],) int64
    rest_length: np.ndarray        # ℓ_j (mm)
    width: np.ndarray              # w_j (mm)
    stiffness: np.ndarray          # k_j = C w_j / ℓ_j (N/mm), in tension
    compression_factor: float = 1.0

    @property
    def n_lines(self) -> int:
        return len(self.offsets) - 1

    @property
    def n_segments(self) -> int:
        return len(self.rest_length)

    def segment_ends(self) -> tuple[np.ndarray, np.ndarray]:
        """(a, b): the two nodes of every segment, a before b along the line."""
        a, b = [], []
        for k in range(self.n_lines):
            ln = self.nodes[self.offsets[k]:self.offsets[k + 1]]
            a.append(ln[:-1])
            b.append(ln[1:])
        if not a:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.concatenate(a), np.concatenate(b)

    @staticmethod
    def from_lines(family, points, lines, width, C, compression_factor=1.0) -> "YarnChains":
        """Chains from lists of node indices ``lines`` of reference ``points`` (N, 2 or 3),
        with one width per segment (``width`` an array over all segments, line after line, or
        a number) and the law's stiffness C (N/mm)."""
        lines = [np.asarray(ln, dtype=np.int64) for ln in lines if len(ln) >= 2]
        offsets = np.zeros(len(lines) + 1, dtype=np.int64)
        offsets[1:] = np.cumsum([len(ln) for ln in lines])
        nodes = np.concatenate(lines) if lines else np.zeros(0, np.int64)
        points = np.asarray(points, dtype=float)
        ell = np.concatenate([np.linalg.norm(points[ln[1:]] - points[ln[:-1]], axis=1)
                              for ln in lines]) if lines else np.zeros(0)
        w = np.broadcast_to(np.asarray(width, dtype=float), ell.shape).copy()
        return YarnChains(family, offsets, nodes, ell, w, C * w / ell, float(compression_factor))


def segment_widths(points, cells, lines: YarnLines, other: YarnLines) -> np.ndarray:
    """w_j = ½(w_a + w_b) of every segment of ``lines`` (line after line), w of a node the
    hinge width ½|(X_q − X_p)·a⊥| of its cross chord on the ``other`` family (half a gap on the
    ply's edge): on a grid of spacing s, s inside and s/2 on the edge lines."""
    points = np.asarray(points, dtype=float)[:, :2]
    pq = cross_chords(points, cells, lines, other, lines.nodes)
    w_node = hinge_width(points, pq, lines)
    out = []
    for k in range(lines.n_lines):
        wk = w_node[lines.offsets[k]:lines.offsets[k + 1]]
        out.append(0.5 * (wk[:-1] + wk[1:]))
    return np.concatenate(out) if out else np.zeros(0)


def yarn_chains(points, cells, warp: YarnLines, weft: YarnLines, law) -> tuple:
    """(warp chains, weft chains) of a lattice mesh (reference points (N, 2), cells (M, 3)),
    with the law's C11 (warp), C22 (weft) and compression factor
    (:class:`fenicsx_drape.physics.material.FabricLaw`)."""
    points = np.asarray(points, dtype=float)[:, :2]
    out = []
    for lines, other, C in ((warp, weft, law.C11), (weft, warp, law.C22)):
        w = segment_widths(points, cells, lines, other)
        out.append(YarnChains.from_lines(lines.family, points,
                                         [lines.line(k) for k in range(lines.n_lines)], w, C,
                                         law.compression_factor))
    return tuple(out)


def explicit_tension_time_step(chains, mass) -> float:
    """The central-difference bound of the yarn tension alone, Δt = 2/√ω², ω² the Gershgorin
    bound max_i 2 Σ_{j∋i} k_j / m_i of M⁻¹K (node masses ``mass`` (N,)): the step the implicit
    solve frees the explicit one from (exact, 2√(m/(4k))·…, for a long uniform chain)."""
    mass = np.asarray(mass, dtype=float)
    ksum = np.zeros(len(mass))
    for ch in chains:
        a, b = ch.segment_ends()
        np.add.at(ksum, a, ch.stiffness)
        np.add.at(ksum, b, ch.stiffness)
    return float(2.0 / np.sqrt(np.max(2.0 * ksum / mass)))


def cell_segments(cells, chains) -> np.ndarray:
    """(n_cells, n_families): the segment (its index in the family's per-segment arrays) that
    is an edge of each triangle, −1 where the triangle has no edge on a line of that family
    (a cut piece of a lattice at a general angle). On the aligned lattice every triangle has
    one warp and one weft edge (:func:`fenicsx_drape.model.plies.aligned_lattice`)."""
    cells = np.asarray(cells, dtype=np.int64)
    out = np.full((len(cells), len(chains)), -1, dtype=np.int64)
    if len(cells) == 0:
        return out
    n = int(cells.max()) + 1
    for f, ch in enumerate(chains):
        a, b = ch.segment_ends()
        if len(a) == 0:
            continue
        n = max(n, int(max(a.max(), b.max())) + 1)
        keys = np.minimum(a, b) * n + np.maximum(a, b)
        order = np.argsort(keys)
        sorted_keys = keys[order]
        for i, j in ((0, 1), (1, 2), (2, 0)):
            ck = np.minimum(cells[:, i], cells[:, j]) * n + np.maximum(cells[:, i], cells[:, j])
            pos = np.minimum(np.searchsorted(sorted_keys, ck), len(keys) - 1)
            hit = (sorted_keys[pos] == ck) & (out[:, f] < 0)
            out[hit, f] = order[pos[hit]]
    return out


def cell_tension(cells, segments, chains, tension) -> np.ndarray:
    """(n_cells, n_families): the yarn tension N (N/mm) of each family in every triangle, the
    N_j = T_j/w_j of its edge on a line of that family (``segments``, :func:`cell_segments`;
    ``tension``: N_j of every segment, one array per family). A triangle without such an edge
    takes the mean over its nodes on a line of the family of the mean N of their segments (0
    where none of its nodes is on one)."""
    cells = np.asarray(cells, dtype=np.int64)
    out = np.zeros((len(cells), len(chains)))
    if len(cells) == 0:
        return out
    for f, (ch, N) in enumerate(zip(chains, tension)):
        has = segments[:, f] >= 0
        out[has, f] = N[segments[has, f]]
        if has.all():
            continue
        a, b = ch.segment_ends()
        n = int(max(cells.max(), a.max(initial=0), b.max(initial=0))) + 1
        total, count = np.zeros(n), np.zeros(n)
        for e in (a, b):
            np.add.at(total, e, N)
            np.add.at(count, e, 1.0)
        node = np.divide(total, count, out=np.zeros(n), where=count > 0)
        c = cells[~has]
        on = count[c] > 0
        k = on.sum(axis=1)
        out[~has, f] = np.divide((node[c] * on).sum(axis=1), k, out=np.zeros(len(c)),
                                 where=k > 0)
    return out


# --- compiled kernels --------------------------------------------------------------------------

@numba.njit(inline="always")
def segment(x, a, b):
    """(x_b − x_a, |x_b − x_a|) of the yarn segment from node a to node b: (dx, dy, dz, L)."""
    dx = x[3 * b] - x[3 * a]
    dy = x[3 * b + 1] - x[3 * a + 1]
    dz = x[3 * b + 2] - x[3 * a + 2]
    return dx, dy, dz, np.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True, error_model="numpy")
def thomas(lower, diag, upper, rhs, n, work, out):
    """out[:n] ← the solution of the tridiagonal system
    lower[j] y_{j−1} + diag[j] y_j + upper[j] y_{j+1} = rhs[j]  (lower[0], upper[n−1] unused),
    by the Thomas algorithm (forward elimination, back substitution; no pivoting: for
    diagonally dominant rows). ``work`` (≥ n) holds the modified upper diagonal."""
    if n == 0:
        return
    beta = diag[0]
    work[0] = upper[0] / beta
    out[0] = rhs[0] / beta
    for j in range(1, n):
        beta = diag[j] - lower[j] * work[j - 1]
        work[j] = upper[j] / beta
        out[j] = (rhs[j] - lower[j] * out[j - 1]) / beta
    for j in range(n - 2, -1, -1):
        out[j] -= work[j] * out[j + 1]


@numba.njit(cache=True, error_model="numpy")
def constraint_impulse(x, offsets, nodes, rest, k_t, k_c, h2, lam, q, G, geom):
    """q += ∇C(x)ᵀλ of one family (node a of a segment gets −n λ, node b +n λ), the
    geometric-stiffness bound G_i += 2|λ_j| / |x_b − x_a| (I − n_j n_jᵀ) at both nodes
    (G (N, 6): the xx, yy, zz, xy, xz, yz entries) and
    geom[j] ← (x_b − x_a, |x_b − x_a|) of every segment (what the family's line solve needs at
    the same x), in one pass; returns the family's r_c = max_j |κ_j C_j − λ_j| / (k_j h² ℓ_j)
    at x (module docstring)."""
    r = 0.0
    s = 0
    for k in range(len(offsets) - 1):
        for p in range(offsets[k], offsets[k + 1] - 1):
            a = nodes[p]
            b = nodes[p + 1]
            dx, dy, dz, L = segment(x, a, b)
            geom[s, 0] = dx
            geom[s, 1] = dy
            geom[s, 2] = dz
            geom[s, 3] = L
            C = L - rest[s]
            kap = (k_t[s] if C >= 0.0 else k_c[s]) * h2
            r = max(r, abs(kap * C - lam[s]) / (k_t[s] * h2 * rest[s]))
            li = lam[s] / L
            q[3 * a] -= li * dx
            q[3 * a + 1] -= li * dy
            q[3 * a + 2] -= li * dz
            q[3 * b] += li * dx
            q[3 * b + 1] += li * dy
            q[3 * b + 2] += li * dz
            gb = 2.0 * abs(li)
            nx = dx / L
            ny = dy / L
            nz = dz / L
            for i in (a, b):
                G[i, 0] += gb * (1.0 - nx * nx)
                G[i, 1] += gb * (1.0 - ny * ny)
                G[i, 2] += gb * (1.0 - nz * nz)
                G[i, 3] -= gb * nx * ny
                G[i, 4] -= gb * nx * nz
                G[i, 5] -= gb * ny * nz
            s += 1
    return r


@numba.njit(cache=True, error_model="numpy")
def effective_inverse_mass(mass, clamped, G, wt):
    """wt[i] (3 × 3, row-major) ← W̃_i = (M̃_i restricted to the free entries)⁻¹, zero on the
    clamped entries, M̃_i = diag(m_{3i}, m_{3i+1}, m_{3i+2}) + G_i."""
    A = np.empty((3, 3))
    inv = np.empty((3, 3))
    for i in range(G.shape[0]):
        A[0, 0] = mass[3 * i] + G[i, 0]
        A[1, 1] = mass[3 * i + 1] + G[i, 1]
        A[2, 2] = mass[3 * i + 2] + G[i, 2]
        A[0, 1] = A[1, 0] = G[i, 3]
        A[0, 2] = A[2, 0] = G[i, 4]
        A[1, 2] = A[2, 1] = G[i, 5]
        for c in range(3):
            if clamped[3 * i + c]:
                for d in range(3):
                    A[c, d] = 0.0
                    A[d, c] = 0.0
                A[c, c] = 1.0
        c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
        c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
        c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
        det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
        inv[0, 0] = c00 / det
        inv[1, 0] = c01 / det
        inv[2, 0] = c02 / det
        inv[0, 1] = (A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]) / det
        inv[1, 1] = (A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]) / det
        inv[2, 1] = (A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]) / det
        inv[0, 2] = (A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]) / det
        inv[1, 2] = (A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]) / det
        inv[2, 2] = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) / det
        for c in range(3):
            for d in range(3):
                if clamped[3 * i + c] or clamped[3 * i + d]:
                    inv[c, d] = 0.0
                wt[i, 3 * c + d] = inv[c, d]


@numba.njit(cache=True, error_model="numpy")
def quadratic(wt, i, ax, ay, az, bx, by, bz):
    """aᵀ W̃_i b."""
    return (ax * (wt[i, 0] * bx + wt[i, 1] * by + wt[i, 2] * bz)
            + ay * (wt[i, 3] * bx + wt[i, 4] * by + wt[i, 5] * bz)
            + az * (wt[i, 6] * bx + wt[i, 7] * by + wt[i, 8] * bz))


@numba.njit(cache=True, error_model="numpy")
def family_sweep(x, x_star, mass, clamped, q, G, offsets, nodes, rest, k_t, k_c, h2, lam,
                 geom, u, wt, p, lower, diag, upper, rhs, work, dlam):
    """One exact solve of the linearised system of one family (module docstring), in place:
    λ ← λ + Δλ of its segments, x ← x − W̃(g + J_FᵀΔλ) on every free entry. ``q``, ``G``
    hold ∇Cᵀλ of all families and the geometric bound at the current x, ``geom`` the family's
    segments there (:func:`constraint_impulse`); u, p (3N), wt (N, 9) and lower … dlam (≥ the
    longest line) are work arrays."""
    n = G.shape[0]
    effective_inverse_mass(mass, clamped, G, wt)
    for i in range(n):
        g0 = 0.0 if clamped[3 * i] else mass[3 * i] * (x[3 * i] - x_star[3 * i]) + q[3 * i]
        g1 = 0.0 if clamped[3 * i + 1] else \
            mass[3 * i + 1] * (x[3 * i + 1] - x_star[3 * i + 1]) + q[3 * i + 1]
        g2 = 0.0 if clamped[3 * i + 2] else \
            mass[3 * i + 2] * (x[3 * i + 2] - x_star[3 * i + 2]) + q[3 * i + 2]
        for c in range(3):
            u[3 * i + c] = wt[i, 3 * c] * g0 + wt[i, 3 * c + 1] * g1 + wt[i, 3 * c + 2] * g2
            p[3 * i + c] = 0.0
    s0 = 0
    for k in range(len(offsets) - 1):
        first = offsets[k]
        m = offsets[k + 1] - first - 1            # segments of the line
        px = 0.0
        py = 0.0
        pz = 0.0
        for j in range(m):
            a = nodes[first + j]
            b = nodes[first + j + 1]
            dx = geom[s0 + j, 0]
            dy = geom[s0 + j, 1]
            dz = geom[s0 + j, 2]
            L = geom[s0 + j, 3]
            nx = dx / L
            ny = dy / L
            nz = dz / L
            C = L - rest[s0 + j]
            kap = (k_t[s0 + j] if C >= 0.0 else k_c[s0 + j]) * h2
            Ju = nx * (u[3 * b] - u[3 * a]) + ny * (u[3 * b + 1] - u[3 * a + 1]) \
                + nz * (u[3 * b + 2] - u[3 * a + 2])
            diag[j] = 1.0 + kap * (quadratic(wt, a, nx, ny, nz, nx, ny, nz)
                                   + quadratic(wt, b, nx, ny, nz, nx, ny, nz))
            rhs[j] = kap * (C - Ju) - lam[s0 + j]
            upper[j] = 0.0
            lower[j] = 0.0
            if j > 0:
                # a is shared with segment j − 1 (direction p): n_j·W̃_a n_{j−1}
                wpn = quadratic(wt, a, nx, ny, nz, px, py, pz)
                lower[j] = -kap * wpn
                upper[j - 1] = -work[j - 1] * wpn
            work[j] = kap          # κ_j, for upper[j] (the Thomas solve reuses the array)
            px = nx
            py = ny
            pz = nz
        thomas(lower, diag, upper, rhs, m, work, dlam)
        for j in range(m):
            a = nodes[first + j]
            b = nodes[first + j + 1]
            dx = geom[s0 + j, 0]
            dy = geom[s0 + j, 1]
            dz = geom[s0 + j, 2]
            d = dlam[j] / geom[s0 + j, 3]
            lam[s0 + j] += dlam[j]
            p[3 * a] -= d * dx
            p[3 * a + 1] -= d * dy
            p[3 * a + 2] -= d * dz
            p[3 * b] += d * dx
            p[3 * b + 1] += d * dy
            p[3 * b + 2] += d * dz
        s0 += m
    for i in range(n):
        for c in range(3):
            x[3 * i + c] -= u[3 * i + c] + (wt[i, 3 * c] * p[3 * i] + wt[i, 3 * c + 1]
                                            * p[3 * i + 1] + wt[i, 3 * c + 2] * p[3 * i + 2])


@numba.njit(cache=True, error_model="numpy")
def balance_residual(x, x_star, mass, clamped, q, length):
    """r_g = max over free entries of |x − x* + M⁻¹ q| / ``length`` (q = ∇Cᵀλ)."""
    r = 0.0
    for e in range(x.size):
        if not clamped[e]:
            r = max(r, abs(x[e] - x_star[e] + q[e] / mass[e]))
    return r / length


@numba.njit(cache=True, error_model="numpy")
def tension_energy(x, offsets, nodes, rest, k_t, k_c):
    """U_T = Σ ½ k_j C_j² of one family (k_j × the compression factor where C_j < 0)."""
    U = 0.0
    s = 0
    for k in range(len(offsets) - 1):
        for p in range(offsets[k], offsets[k + 1] - 1):
            a = nodes[p]
            b = nodes[p + 1]
            C = segment(x, a, b)[3] - rest[s]
            U += 0.5 * (k_t[s] if C >= 0.0 else k_c[s]) * C * C
            s += 1
    return U


# --- the solver the loop calls -----------------------------------------------------------------

@dataclass
class TensionSolve:
    """What one :meth:`ImplicitYarnTension.project` did: sweeps made, the residuals (strain)
    after each sweep, and whether ``tol`` was reached."""

    sweeps: int
    residual: float
    converged: bool
    history: list = field(default_factory=list)


class ImplicitYarnTension:
    """The implicit yarn tension of one ply (module docstring).

    Interface for the time loop, after the explicit predictor of every other force (positions
    x* and velocities v* of the step, clamped entries already at their prescribed positions)::

        solve = tension.project(ply.x, state.v, state.mass, state.clamped, dt, dt_x, damping)

    x and v (flat, 3 entries per node, node-major as the ply's arrays) are changed in place to
    the end of the step: x solves the implicit tension, v ← v + (x − x*)/Δt_x. Then
    :meth:`force` is the nodal tension force f_T (for W_int and the outputs), :meth:`tension`
    the N of every segment, :meth:`energy` U_T. The explicit membrane must then leave the yarn
    tension out (C11 = C22 = 0 in its law), or it is counted twice.
    """

    def __init__(self, chains, n_nodes: int, tol: float = 1e-7, max_sweeps: int = 50,
                 warm_start: bool = True):
        self.chains = tuple(chains)
        self.n_nodes = int(n_nodes)
        self.tol = float(tol)
        self.max_sweeps = int(max_sweeps)
        self.warm_start = bool(warm_start)
        # the multipliers of all families in one array (``lam`` its views, one per family) and
        # the h² of the last step: what the warm start of the next step needs (checkpoints)
        sizes = [c.n_segments for c in self.chains]
        self.multipliers = np.zeros(sum(sizes))
        ends = np.cumsum([0] + sizes)
        self.lam = [self.multipliers[a:b] for a, b in zip(ends[:-1], ends[1:])]
        self.last_h2 = np.zeros(1)
        self.k_c = [c.stiffness * c.compression_factor for c in self.chains]
        self.length = min((float(c.rest_length.min()) for c in self.chains if c.n_segments),
                          default=1.0)
        longest = max((int(np.diff(c.offsets).max()) for c in self.chains if c.n_lines),
                      default=1)
        n3 = 3 * self.n_nodes
        self.x_star = np.zeros(n3)
        self.x_end = np.zeros(n3)      # the positions the last solve ended at (moved_by)
        self.q = np.zeros(n3)
        self.G = np.zeros((self.n_nodes, 6))
        self._u, self._wt, self._p = np.zeros(n3), np.zeros((self.n_nodes, 9)), np.zeros(n3)
        self._line = [np.zeros(longest) for _ in range(6)]
        self._geom = [np.zeros((c.n_segments, 4)) for c in self.chains]
        # the residual moved_by left at x_end (q, G, geometry there): iterate's first one
        self.moved_residual = None

    @property
    def h2(self) -> float:
        """h² = Δt Δt_x/(1 + ½cΔt) of the last step (0 before the first)."""
        return float(self.last_h2[0])

    def impulses(self, x) -> float:
        """q ← ∇C(x)ᵀλ of all families, G ← the geometric-stiffness bound, the segments'
        geometry at x for the line solves; returns max r_c over the families."""
        self.q[:] = 0.0
        self.G[:] = 0.0
        r = 0.0
        for c, lam, kc, geom in zip(self.chains, self.lam, self.k_c, self._geom):
            r = max(r, constraint_impulse(x, c.offsets, c.nodes, c.rest_length, c.stiffness,
                                          kc, self.h2, lam, self.q, self.G, geom))
        return r

    def residual(self, x, mass, clamped) -> float:
        """max(r_c, r_g) at x and the current multipliers (module docstring); q, G and the
        segments' geometry are then those at x (what the next sweep starts from)."""
        r = self.impulses(x)
        return max(r, balance_residual(x, self.x_star, mass, clamped, self.q, self.length))

    def sweep(self, x, mass, clamped, current: bool = False) -> None:
        """One block Gauss–Seidel sweep: the exact line solves of each family in turn
        (``current``: q, G and the geometry are already at x, from :meth:`residual`)."""
        for f, (c, lam, kc, geom) in enumerate(zip(self.chains, self.lam, self.k_c,
                                                   self._geom)):
            if f > 0 or not current:
                self.impulses(x)
            family_sweep(x, self.x_star, mass, clamped, self.q, self.G, c.offsets, c.nodes,
                         c.rest_length, c.stiffness, kc, self.h2, lam, geom, self._u,
                         self._wt, self._p, *self._line)

    def project(self, x, v, mass, clamped, dt: float, dt_x: float | None = None,
                damping: float = 0.0) -> TensionSolve:
        """Resolve the yarn tension of the step in place (class docstring); ``mass`` and
        ``clamped`` per entry (3N), dt the velocity step, dt_x the position step (dt if None),
        damping the mass-proportional c (1/s)."""
        dt_x = dt if dt_x is None else dt_x
        solve = self.solve(x, mass, clamped, dt, dt_x, damping)
        v += (x - self.x_star) / dt_x
        return solve

    def solve(self, x, mass, clamped, dt: float, dt_x: float, damping: float) -> TensionSolve:
        """The positions of :meth:`project` alone: x (the predictor's x*) ← the step's end, x*
        kept in ``x_star`` (the velocity update v += (x − x*)/Δt_x is the caller's)."""
        h2 = dt * dt_x / (1.0 + 0.5 * damping * dt)
        if self.warm_start and self.h2 > 0.0:
            self.multipliers *= h2 / self.h2
        else:
            self.multipliers[:] = 0.0
        self.last_h2[0] = h2
        self.x_star[:] = x
        self.moved_residual = None
        return self.iterate(x, mass, clamped)

    def iterate(self, x, mass, clamped) -> TensionSolve:
        """Sweeps from x (in place) at the current multipliers, x* and h², until the residual
        is ≤ ``tol`` or ``max_sweeps`` were made; x is then also kept as ``x_end``. Each
        residual leaves q, G and the segments' geometry at x, where the next sweep's first
        family starts (not computed twice); so does :meth:`moved_by`'s, which is taken as the
        first residual when x is still its ``x_end``."""
        history = []
        r = self.moved_residual
        if r is None or not np.array_equal(x, self.x_end):
            r = self.residual(x, mass, clamped)
        self.moved_residual = None
        k = 0
        while r > self.tol and k < self.max_sweeps:
            self.sweep(x, mass, clamped, current=True)
            k += 1
            r = self.residual(x, mass, clamped)
            history.append(r)
        self.x_end[:] = x
        return TensionSolve(k, r, r <= self.tol, history)

    def moved_by(self, x, mass, clamped) -> float:
        """Another projection of the step (the kinematic contact, docs/implicit-tension.md
        "With kinematic contact") has moved the last solve's end ``x_end`` to x by impulses
        d = x − x_end, i.e. by the force M d/h² of the step: it is taken into the predictor,
        x* ← x* + d (so that g = M(x − x*) + ∇Cᵀλ still counts every force of the step but
        the tension), and the residual max(r_c, r_g) at x is returned (q, G then at x: the
        force of :meth:`force` is the one at x). Then :meth:`iterate` solves the step again
        from x, the multipliers as they are (no warm-start scaling: the same step)."""
        self.x_star += x - self.x_end
        self.x_end[:] = x
        self.moved_residual = self.residual(x, mass, clamped)
        return self.moved_residual

    def force(self) -> np.ndarray:
        """f_T = −∇C(x)ᵀλ / h² at the x of the last residual (after :meth:`project`: the end
        of the step), (3N,) N."""
        return -self.q / self.h2

    def tension(self, family: int) -> np.ndarray:
        """N_j = λ_j / (h² w_j) of every segment of the family's chains (N/mm)."""
        i = [c.family for c in self.chains].index(family)
        return self.lam[i] / (self.h2 * self.chains[i].width)

    def energy(self, x) -> float:
        """U_T = Σ ½ k_j C_j(x)² over both families (N·mm)."""
        return float(sum(tension_energy(x, c.offsets, c.nodes, c.rest_length, c.stiffness, kc)
                         for c, kc in zip(self.chains, self.k_c)))
