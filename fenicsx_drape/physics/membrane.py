r"""The membrane term of a ply: the internal virtual work of the fibre-frame law's resultant S.

The UFL form (:func:`membrane_virtual_work`, the definition) is the membrane virtual work

    δW_int = ∫_{A₀} S : sym(Fᵀ ∇δx) dA₀ = ∫_{A₀} (F S) : ∇δx dA₀ ,

and the hand-written numba cell loops below evaluate exactly the same sum (same quadrature rule, same points) over the
owned cells, fused with the material update of :mod:`fenicsx_drape.physics.material`:

    F_q = Σ_i x_i ⊗ ∇φ_i(X_q),   S_q = law(F_q^{prev}, F_q, state_q),
    f_i += w_q |J|_q (F_q S_q) ∇φ_i(X_q).

The cells go by blocks of at most material.LAW_BLOCK points: a pass over the block's cells puts
F and the law's inputs into the block buffer (:func:`law_block`), the law runs over the block in
vectorised loops (:func:`material.update_block`), and a second pass over the cells adds each
cell's points into a local force and scatters it once (:func:`scatter_cell_force`). On a ply of
the 10 mm 4-ply demo (P2, bending, 3 points per cell; minimum of interleaved runs in one
process): shell_forces 543 ns per cell with the law vectorised, 406 with the local scatter; the
point-by-point law before had cost ≈ 410 ns per cell alone.

Only owned cells are visited; the caller adds ghost contributions across processes
(``scatter_reverse``). tests/test_shell.py checks this path against dolfinx assembly of the
UFL form to 1e-12.

These loops and the law of :mod:`fenicsx_drape.physics.material` are compiled with fastmath, as the
bending loops are (reassociation, FMA contraction, no NaN/inf semantics inside: the solver's
health checks test x and S after the pass): shell_forces on the 10 mm P2 ply of
demos/hemisphere_1ply.toml, A/B in one process on a quiet machine, 514 → 458 ns per cell
(−11 %; 511 with only reassociation, contraction, reciprocals and signed zeros: the gain is in
the no-NaN/inf and approximate-function flags); the force moves by 8e-13 of its largest entry.

Stable step (docs/method.md §6): the element eigenvalue bound of the in-plane stiffness over the
lumped mass, at the reference or in the deformed configuration (:func:`stable_time_step`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from fenicsx_drape import compat
from fenicsx_drape.model.discretisation import PlyDiscretisation, hrz_shares, triangle_shape
from fenicsx_drape.physics.geometry import (U1, U2, U3, cell_second_derivatives, node_positions,
                                           tangent_gradients)
from fenicsx_drape.physics.inplane_bending import NO_YARNS, yarn_terms
from fenicsx_drape.physics.material import (LAW_BLOCK, LAW_ROWS, ROW_C_NEW, ROW_C_PREV, ROW_GAMMA,
                                            ROW_KAPPA_NEW, ROW_KAPPA_PREV, ROW_M, ROW_S, ROW_STATE,
                                            STATE_SIZE, STATE_SIZE_BENDING, FabricLaw,
                                            right_stretch_tensors, update_block)
from fenicsx_drape.physics.term import INTERNAL, Term, assemble_into, combined_time_step


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def add_membrane_force(loc, o, dNdX, c, q, w, f00, f01, f10, f11, f20, f21, s11, s22, s12):
    """loc[o + 3i + k] += (w (F S) ∇φ_i)_k for the nodes i of cell c at point q (F S: first
    Piola resultant): the cell's local force, scattered by :func:`scatter_cell_force`."""
    q00 = w * (f00 * s11 + f01 * s12)
    q01 = w * (f00 * s12 + f01 * s22)
    q10 = w * (f10 * s11 + f11 * s12)
    q11 = w * (f10 * s12 + f11 * s22)
    q20 = w * (f20 * s11 + f21 * s12)
    q21 = w * (f20 * s12 + f21 * s22)
    for i in range(dNdX.shape[2]):
        d = o + 3 * i
        gx = dNdX[c, q, i, 0]
        gy = dNdX[c, q, i, 1]
        loc[d] += q00 * gx + q01 * gy
        loc[d + 1] += q10 * gx + q11 * gy
        loc[d + 2] += q20 * gx + q21 * gy


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def add_point_force(f, cell_dofs, dNdX, c, w, f00, f01, f10, f11, f20, f21, s11, s22, s12):
    """f[3 dof_i + k] += (w (F S) ∇φ_i)_k for the nodes i of a one-point cell c (P1): the
    nodes get each cell's one contribution, so it goes into f directly, without the local
    force and its scatter (:func:`add_membrane_force`, :func:`scatter_cell_force`): the P1
    membrane pass of the 5 mm hemisphere lattice 53.7 → 48.7 ns per cell (one process,
    interleaved). The sum is the same; the fused multiply-adds into f differ (2e-15 of the
    largest entry)."""
    q00 = w * (f00 * s11 + f01 * s12)
    q01 = w * (f00 * s12 + f01 * s22)
    q10 = w * (f10 * s11 + f11 * s12)
    q11 = w * (f10 * s12 + f11 * s22)
    q20 = w * (f20 * s11 + f21 * s12)
    q21 = w * (f20 * s12 + f21 * s22)
    for i in range(dNdX.shape[2]):
        d = np.uint64(cell_dofs[c, i]) * U3
        gx = dNdX[c, 0, i, 0]
        gy = dNdX[c, 0, i, 1]
        f[d] += q00 * gx + q01 * gy
        f[d + U1] += q10 * gx + q11 * gy
        f[d + U2] += q20 * gx + q21 * gy


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def scatter_cell_force(f, cell_dofs, c, loc, o):
    """f[3 dof_i + k] += loc[o + 3i + k] for the nodes of cell c, and the local force zeroed.
    Accumulating a cell's points locally first and scattering once (fewer indirect loads and
    read-modify-writes): shell_forces on a ply of the 10 mm 4-ply demo, 3 points per cell,
    543 → 475 ns per cell (minimum of 15 interleaved runs in one process)."""
    for i in range(cell_dofs.shape[1]):
        d = 3 * cell_dofs[c, i]
        for j in range(3):
            f[d + j] += loc[o + 3 * i + j]
            loc[o + 3 * i + j] = 0.0


#: Rows of the membrane pass's block buffer after the law's (:data:`material.LAW_BLOCK` layout): the
#: deformation gradient of each point (f00 f01 f10 f11 f20 f21), and for bending plies the unit
#: normal, 1/|a₁ × a₂| and, per cell of the block, x,αβ (x,11 x,22 x,12 by component); last,
#: one row holding the local forces of the cell being scattered (membrane at 0, bending at 18).
ROW_F = LAW_ROWS
ROW_NORMAL = ROW_F + 6
ROW_INV_C = ROW_NORMAL + 3
ROW_X2 = ROW_INV_C + 1
ROW_LOCAL = ROW_X2 + 9
BLOCK_ROWS = ROW_LOCAL + 1


def law_block() -> np.ndarray:
    """The block buffer :func:`membrane_forces` and :func:`shell_forces` work in (made once per
    ply: the step allocates nothing)."""
    return np.zeros(BLOCK_ROWS * LAW_BLOCK)


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _deformation_gradient(x, cell_dofs, dNdX, c, q):
    """F = Σ_i x_i ⊗ ∇φ_i at point q of cell c: (f00, f01, f10, f11, f20, f21)."""
    f00 = f01 = f10 = f11 = f20 = f21 = 0.0
    for i in range(dNdX.shape[2]):
        d = np.uint64(cell_dofs[c, i]) * U3
        gx = dNdX[c, q, i, 0]
        gy = dNdX[c, q, i, 1]
        f00 += x[d] * gx
        f01 += x[d] * gy
        f10 += x[d + U1] * gx
        f11 += x[d + U1] * gy
        f20 += x[d + U2] * gx
        f21 += x[d + U2] * gy
    return f00, f01, f10, f11, f20, f21


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _take_point(b, i, state, S, gamma, p, n_state):
    """The law's outputs of block slot i back to point p: its first ``n_state`` state
    components, S and γ; returns (S11, S22, S12)."""
    nb = LAW_BLOCK
    for j in range(n_state):
        state[p, j] = b[(ROW_STATE + j) * nb + i]
    s11, s22, s12 = b[ROW_S * nb + i], b[(ROW_S + 1) * nb + i], b[(ROW_S + 2) * nb + i]
    S[p, 0], S[p, 1], S[p, 2] = s11, s22, s12
    gamma[p] = b[ROW_GAMMA * nb + i]
    return s11, s22, s12


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _put_metrics(b, i, F_prev, p, F):
    """Law inputs of point p in block slot i: C = FᵀF at the previous step (from F_prev[p]) and
    now (from F); F also into its rows and into F_prev[p] for the next step."""
    nb = LAW_BLOCK
    f00, f01, f10, f11, f20, f21 = F
    p00, p01 = F_prev[p, 0, 0], F_prev[p, 0, 1]
    p10, p11 = F_prev[p, 1, 0], F_prev[p, 1, 1]
    p20, p21 = F_prev[p, 2, 0], F_prev[p, 2, 1]
    b[ROW_C_PREV * nb + i] = p00 * p00 + p10 * p10 + p20 * p20
    b[(ROW_C_PREV + 1) * nb + i] = p01 * p01 + p11 * p11 + p21 * p21
    b[(ROW_C_PREV + 2) * nb + i] = p00 * p01 + p10 * p11 + p20 * p21
    b[ROW_C_NEW * nb + i] = f00 * f00 + f10 * f10 + f20 * f20
    b[(ROW_C_NEW + 1) * nb + i] = f01 * f01 + f11 * f11 + f21 * f21
    b[(ROW_C_NEW + 2) * nb + i] = f00 * f01 + f10 * f11 + f20 * f21
    b[ROW_F * nb + i], b[(ROW_F + 1) * nb + i] = f00, f01
    b[(ROW_F + 2) * nb + i], b[(ROW_F + 3) * nb + i] = f10, f11
    b[(ROW_F + 4) * nb + i], b[(ROW_F + 5) * nb + i] = f20, f21
    F_prev[p, 0, 0], F_prev[p, 0, 1] = f00, f01
    F_prev[p, 1, 0], F_prev[p, 1, 1] = f10, f11
    F_prev[p, 2, 0], F_prev[p, 2, 1] = f20, f21


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def membrane_forces_one_point(x, cell_dofs, dNdX, wdet, a1, a2, F_prev, state, params,
                              c12_data, S, gamma, f, block):
    """:func:`membrane_forces` for one-point cells (P1), point p = cell c: the same blocks of
    LAW_BLOCK cells and the same sums, without the loops over the points of a cell and the
    tests of their number inside the cell loops: the P1 membrane pass on the 5 mm hemisphere
    lattice 0.88 of its time (one core, interleaved in one process). The same to round-off:
    compiled apart, the sums of C = FᵀF are contracted and ordered otherwise (fastmath), and
    the law's increments ½(Cₙ₊₁ − Cₙ) carry that: S moves by 7e-13 of its largest entry in
    one pass; the state after 3000 steps of the hemisphere by as much as the bending pass's
    round-off alone (7e-13 mm). The nodes' entries indexed by unsigned integers (geometry.U3,
    in :func:`_deformation_gradient` and :func:`add_point_force`): 0.88 of the pass's time
    again, the force the same to 3e-16 of its largest entry; the cell index unsigned too (the
    per-cell arrays): 0.96, bit for bit."""
    n_cells = dNdX.shape[0]
    nb = LAW_BLOCK
    for c0 in range(0, n_cells, nb):
        c1 = min(c0 + nb, n_cells)
        for ci in range(c0, c1):
            i = ci - c0
            c = np.uint64(ci)
            _put_metrics(block, i, F_prev, c, _deformation_gradient(x, cell_dofs, dNdX, c, 0))
            for j in range(STATE_SIZE):
                block[(ROW_STATE + j) * nb + i] = state[c, j]
        update_block(block, c1 - c0, a1[0], a1[1], a2[0], a2[1], params, c12_data,
                     0.0, 0.0, 0.0)
        for ci in range(c0, c1):
            i = ci - c0
            c = np.uint64(ci)
            s11, s22, s12 = _take_point(block, i, state, S, gamma, c, STATE_SIZE)
            r = ROW_F * nb + i
            add_point_force(f, cell_dofs, dNdX, c, wdet[c, 0], block[r], block[r + nb],
                            block[r + 2 * nb], block[r + 3 * nb], block[r + 4 * nb],
                            block[r + 5 * nb], s11, s22, s12)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def membrane_forces(x, cell_dofs, dNdX, wdet, a1, a2, F_prev, state, params, c12_data,
                    S, gamma, f, block):
    """Update the law at every quadrature point of the owned cells and add the internal force.

    x: (3 n_nodes,) current positions (node-major); cell_dofs: (n_cells, n_dofs) node indices;
    dNdX: (n_cells, n_q, n_dofs, 2) reference gradients of the basis; wdet: (n_cells, n_q)
    quadrature weight times |det J|; a1, a2: (2,) reference warp and weft directions;
    F_prev: (n_cells n_q, 3, 2) deformation gradient at the previous step (overwritten with the
    new one); state: (n_cells n_q, 6) fibre-frame components; S: (n_cells n_q, 3) output
    (S11, S22, S12); gamma: (n_cells n_q,) output shear angle; f: (3 n_nodes,) force, *added to*;
    block: :func:`law_block`.

    By blocks of whole cells (at most LAW_BLOCK points): F of each point and the law's inputs
    into the block, the law over the block (:func:`material.update_block`, vectorised), then S,
    γ and the state back and the force f_i += w (F S) ∇φ_i (one-point cells straight into f,
    :func:`add_point_force`; the others through the cell's local force).
    """
    n_cells, n_q = dNdX.shape[0], dNdX.shape[1]
    if n_q == 1:
        membrane_forces_one_point(x, cell_dofs, dNdX, wdet, a1, a2, F_prev, state, params,
                                  c12_data, S, gamma, f, block)
        return
    nb = LAW_BLOCK
    if n_q > nb:
        raise ValueError("membrane_forces: more quadrature points per cell than LAW_BLOCK")
    cells_per_block = nb // n_q
    for j in range(nb):
        block[ROW_LOCAL * nb + j] = 0.0
    for c0 in range(0, n_cells, cells_per_block):
        c1 = min(c0 + cells_per_block, n_cells)
        for c in range(c0, c1):
            for q in range(n_q):
                p = c * n_q + q
                i = p - c0 * n_q
                _put_metrics(block, i, F_prev, p, _deformation_gradient(x, cell_dofs, dNdX, c, q))
                for j in range(STATE_SIZE):
                    block[(ROW_STATE + j) * nb + i] = state[p, j]
        update_block(block, (c1 - c0) * n_q, a1[0], a1[1], a2[0], a2[1], params, c12_data,
                     0.0, 0.0, 0.0)
        for c in range(c0, c1):
            for q in range(n_q):
                p = c * n_q + q
                i = p - c0 * n_q
                s11, s22, s12 = _take_point(block, i, state, S, gamma, p, STATE_SIZE)
                r = ROW_F * nb + i
                add_membrane_force(block, ROW_LOCAL * nb, dNdX, c, q, wdet[c, q], block[r],
                                   block[r + nb], block[r + 2 * nb], block[r + 3 * nb],
                                   block[r + 4 * nb], block[r + 5 * nb], s11, s22, s12)
            scatter_cell_force(f, cell_dofs, c, block, ROW_LOCAL * nb)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def deformation_gradients(x, cell_dofs, dNdX, F):
    """F_q = Σ_i x_i ⊗ ∇φ_i at every quadrature point of the given cells: F (n_cells n_q, 3, 2)."""
    n_cells, n_q, n_dofs = dNdX.shape[0], dNdX.shape[1], dNdX.shape[2]
    for c in range(n_cells):
        for q in range(n_q):
            p = c * n_q + q
            for k in range(3):
                F[p, k, 0] = 0.0
                F[p, k, 1] = 0.0
            for i in range(n_dofs):
                d = 3 * cell_dofs[c, i]
                for k in range(3):
                    F[p, k, 0] += x[d + k] * dNdX[c, q, i, 0]
                    F[p, k, 1] += x[d + k] * dNdX[c, q, i, 1]


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def shell_forces(x, cell_dofs, dNdX, d2NdX2, wdet, a1, a2, F_prev, kappa_prev, state, params,
                 c12_data, dparams, S, M, gamma, f, fb, bending_cells, yarnA, yarnD, block):
    """Membrane + bending point update and the membrane internal force (bending plies).

    As :func:`membrane_forces` (the membrane force is the same sum), plus at each point the
    convected curvature of the straight P2 cell (docs/method.md §4b)

        x,αβ = Σ_i x_i φ_i,αβ  (constant per cell),  n = x,1 × x,2 / |x,1 × x,2|,
        κ_αβ = n · x,αβ          (κ⁰ = 0: flat reference ply),

    the moment update of :func:`material.update_block` (``bending``) and M_ref written to ``M``
    (M11, M22, M12 per reference area) for the UFL bending form (cell + facet terms, assembled
    by the caller). d2NdX2: (n_cells, n_dofs, 3) second derivatives (11, 22, 12) of the basis;
    kappa_prev: (n_points, 3) curvature at the previous step, overwritten with the new one;
    state: (n_points, 12). Owned cells only.

    ``bending_cells``: also the cell term of the bending virtual work at the same points into
    ``fb`` (*added to*), with the a_α, n, x,αβ just computed for the curvature:

        f_b,i += w |J| [(a₂ × h) φ_i,1 + (h × a₁) φ_i,2 + (M : ∇∇φ_i) n],
        h = (H_M − (H_M·n) n)/|a₁ × a₂|,   H_M = Σ_j x_j (M : ∇∇φ_j)

    (bending.bending_cell_forces, the same sum; its second pass over the cells is then
    not made: NumbaBending.force(cells=False) adds the facet terms).

    ``yarnA`` (n_yarns, 2), ``yarnD`` (n_yarns,): with ``bending_cells`` and n_yarns > 0 also
    the cell term of the in-plane yarn bending (inplane_bending.in_plane_cell_forces, the same
    sum) into ``fb``, from the same a_α, n and x,αβ (p = A⊗A : x,αβ), in the same scatter over
    the nodes (its facet terms then ride in the bending facet loop,
    NumbaBending.force(cells=False, in_plane=…)); (0, 2) and (0,) arrays: none.

    By blocks of whole cells as :func:`membrane_forces`; the block also carries n, 1/|a₁ × a₂|
    and x,αβ from the first pass over its cells to the second.
    """
    n_cells, n_q, n_dofs = dNdX.shape[0], dNdX.shape[1], dNdX.shape[2]
    if n_dofs != 6:
        raise ValueError("shell_forces: bending plies are P2 (6 nodes per cell)")
    nb = LAW_BLOCK
    if n_q > nb:
        raise ValueError("shell_forces: more quadrature points per cell than LAW_BLOCK")
    cells_per_block = nb // n_q
    for j in range(nb):
        block[ROW_LOCAL * nb + j] = 0.0
    for c0 in range(0, n_cells, cells_per_block):
        c1 = min(c0 + cells_per_block, n_cells)
        for c in range(c0, c1):
            # the cell's node positions, read once (geometry.node_positions)
            xs = node_positions(x, cell_dofs, c)
            # second derivatives of x, constant on the straight cell: H[k, (11, 22, 12)]
            (h00, h10, h20), (h01, h11, h21), (h02, h12, h22) = cell_second_derivatives(
                xs, d2NdX2, c)
            r = ROW_X2 * nb + c - c0
            block[r], block[r + nb], block[r + 2 * nb] = h00, h10, h20
            block[r + 3 * nb], block[r + 4 * nb], block[r + 5 * nb] = h01, h11, h21
            block[r + 6 * nb], block[r + 7 * nb], block[r + 8 * nb] = h02, h12, h22
            for q in range(n_q):
                p = c * n_q + q
                i = p - c0 * n_q
                # F = [a₁ a₂] from the node positions (geometry.tangent_gradients)
                (f00, f10, f20), (f01, f11, f21) = tangent_gradients(xs, dNdX[c], q)
                # unit normal n = x,1 × x,2 / |x,1 × x,2| and κ = n · x,αβ
                nx = f10 * f21 - f20 * f11
                ny = f20 * f01 - f00 * f21
                nz = f00 * f11 - f10 * f01
                nn = 1.0 / np.sqrt(nx * nx + ny * ny + nz * nz)
                nx *= nn
                ny *= nn
                nz *= nn
                k11 = nx * h00 + ny * h10 + nz * h20
                k22 = nx * h01 + ny * h11 + nz * h21
                k12 = nx * h02 + ny * h12 + nz * h22
                _put_metrics(block, i, F_prev, p, (f00, f01, f10, f11, f20, f21))
                for j in range(3):
                    block[(ROW_KAPPA_PREV + j) * nb + i] = kappa_prev[p, j]
                block[ROW_KAPPA_NEW * nb + i] = k11
                block[(ROW_KAPPA_NEW + 1) * nb + i] = k22
                block[(ROW_KAPPA_NEW + 2) * nb + i] = k12
                kappa_prev[p, 0], kappa_prev[p, 1], kappa_prev[p, 2] = k11, k22, k12
                for j in range(STATE_SIZE_BENDING):
                    block[(ROW_STATE + j) * nb + i] = state[p, j]
                block[ROW_NORMAL * nb + i] = nx
                block[(ROW_NORMAL + 1) * nb + i] = ny
                block[(ROW_NORMAL + 2) * nb + i] = nz
                block[ROW_INV_C * nb + i] = nn
        update_block(block, (c1 - c0) * n_q, a1[0], a1[1], a2[0], a2[1], params, c12_data,
                     dparams[0], dparams[1], dparams[2])
        loc = ROW_LOCAL * nb
        for c in range(c0, c1):
            r = ROW_X2 * nb + c - c0
            h00, h10, h20 = block[r], block[r + nb], block[r + 2 * nb]
            h01, h11, h21 = block[r + 3 * nb], block[r + 4 * nb], block[r + 5 * nb]
            h02, h12, h22 = block[r + 6 * nb], block[r + 7 * nb], block[r + 8 * nb]
            for q in range(n_q):
                p = c * n_q + q
                i = p - c0 * n_q
                s11, s22, s12 = _take_point(block, i, state, S, gamma, p, STATE_SIZE_BENDING)
                m11, m22, m12 = (block[ROW_M * nb + i], block[(ROW_M + 1) * nb + i],
                                 block[(ROW_M + 2) * nb + i])
                M[p, 0], M[p, 1], M[p, 2] = m11, m22, m12
                rf = ROW_F * nb + i
                f00, f01 = block[rf], block[rf + nb]
                f10, f11 = block[rf + 2 * nb], block[rf + 3 * nb]
                f20, f21 = block[rf + 4 * nb], block[rf + 5 * nb]
                nx, ny, nz = (block[ROW_NORMAL * nb + i], block[(ROW_NORMAL + 1) * nb + i],
                              block[(ROW_NORMAL + 2) * nb + i])
                nn = block[ROW_INV_C * nb + i]
                w = wdet[c, q]
                if bending_cells and yarnA.shape[0] == 0:
                    add_membrane_and_bending_cell_force(
                        block, loc, dNdX, d2NdX2, c, q, w, (f00, f01, f10, f11, f20, f21),
                        (s11, s22, s12), (m11, m22, m12), (nx, ny, nz), nn,
                        ((h00, h10, h20), (h01, h11, h21), (h02, h12, h22)))
                else:
                    add_membrane_force(block, loc, dNdX, c, q, w, f00, f01, f10, f11, f20, f21,
                                       s11, s22, s12)
                    if bending_cells:
                        add_bending_and_in_plane_cell_force(
                            block, loc + 18, dNdX, d2NdX2, c, q, w, w * m11, w * m22, w * m12,
                            (f00, f10, f20), (f01, f11, f21), (nx, ny, nz), nn,
                            (h00, h10, h20), (h01, h11, h21), (h02, h12, h22), yarnA, yarnD)
            scatter_cell_force(f, cell_dofs, c, block, loc)
            if bending_cells:
                scatter_cell_force(fb, cell_dofs, c, block, loc + 18)


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def add_membrane_and_bending_cell_force(loc, o, dNdX, d2NdX2, c, q, w, F, S, m, n, inv_c, h):
    """The membrane force (:func:`add_membrane_force`) into loc[o + 3i + k] and the bending cell
    term into loc[o + 18 + 3i + k] at point q of cell c, in one pass over the nodes and inlined
    by numba (shell_forces 475 → 406 ns per cell against two passes, as measured in
    :func:`scatter_cell_force`). With the weighted moments m = w M,
    H_M = m11 x,11 + m22 x,22 + 2 m12 x,12 and h̃ = (H_M − (H_M·n) n)/|c|:

        f_b,i += (a₂ × h̃) φ_i,1 + (h̃ × a₁) φ_i,2 + (m : ∇∇φ_i) n.

    F = (f00, f01, f10, f11, f20, f21) (a₁ = (f00, f10, f20), a₂ = (f01, f11, f21)); S, m:
    (11, 22, 12); n the unit normal, inv_c = 1/|a₁ × a₂|; h = (x,11, x,22, x,12), 3-vectors.
    """
    f00, f01, f10, f11, f20, f21 = F
    s11, s22, s12 = S
    q00 = w * (f00 * s11 + f01 * s12)
    q01 = w * (f00 * s12 + f01 * s22)
    q10 = w * (f10 * s11 + f11 * s12)
    q11 = w * (f10 * s12 + f11 * s22)
    q20 = w * (f20 * s11 + f21 * s12)
    q21 = w * (f20 * s12 + f21 * s22)
    m11, m22, m12 = w * m[0], w * m[1], w * m[2]
    nx, ny, nz = n
    x11, x22, x12 = h
    g0 = m11 * x11[0] + m22 * x22[0] + 2.0 * m12 * x12[0]
    g1 = m11 * x11[1] + m22 * x22[1] + 2.0 * m12 * x12[1]
    g2 = m11 * x11[2] + m22 * x22[2] + 2.0 * m12 * x12[2]
    gn = g0 * nx + g1 * ny + g2 * nz
    h0 = (g0 - gn * nx) * inv_c
    h1 = (g1 - gn * ny) * inv_c
    h2 = (g2 - gn * nz) * inv_c
    # r1 = a₂ × h̃, r2 = h̃ × a₁
    r10 = f11 * h2 - f21 * h1
    r11 = f21 * h0 - f01 * h2
    r12 = f01 * h1 - f11 * h0
    r20 = h1 * f20 - h2 * f10
    r21 = h2 * f00 - h0 * f20
    r22 = h0 * f10 - h1 * f00
    for i in range(dNdX.shape[2]):
        d = o + 3 * i
        gx = dNdX[c, q, i, 0]
        gy = dNdX[c, q, i, 1]
        pp = m11 * d2NdX2[c, i, 0] + m22 * d2NdX2[c, i, 1] + 2.0 * m12 * d2NdX2[c, i, 2]
        loc[d] += q00 * gx + q01 * gy
        loc[d + 1] += q10 * gx + q11 * gy
        loc[d + 2] += q20 * gx + q21 * gy
        loc[d + 18] += r10 * gx + r20 * gy + pp * nx
        loc[d + 19] += r11 * gx + r21 * gy + pp * ny
        loc[d + 20] += r12 * gx + r22 * gy + pp * nz


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def add_bending_and_in_plane_cell_force(loc, o, dNdX, d2NdX2, c, q, w, m11, m22, m12, a1,
                                        a2, n, inv_c, x11, x22, x12, yarnA, yarnD):
    """The bending cell term of :func:`add_membrane_and_bending_cell_force` plus the in-plane
    yarn bending cell term at the same point
    (inplane_bending: w D_g κ_g δκ_g per yarn, δκ_g = g·δn + b·δe + c·δp, p = A⊗A : x,αβ), both
    in one pass over the nodes: f_b,i += (a₂ × h + b₁) φ_i,1 + (h × a₁ + b₂) φ_i,2
    + (m : ∇∇φ_i) n + Σ_k c_k (A_k⊗A_k : ∇∇φ_i), h = (H_M + Σ_k g_k − (·n) n)/|c|."""
    g0 = m11 * x11[0] + m22 * x22[0] + 2.0 * m12 * x12[0]
    g1 = m11 * x11[1] + m22 * x22[1] + 2.0 * m12 * x12[1]
    g2 = m11 * x11[2] + m22 * x22[2] + 2.0 * m12 * x12[2]
    b10 = b11 = b12 = b20 = b21 = b22 = 0.0
    c0 = c1 = (0.0, 0.0, 0.0)
    for k in range(yarnA.shape[0]):
        A0, A1 = yarnA[k, 0], yarnA[k, 1]
        p = (A0 * A0 * x11[0] + A1 * A1 * x22[0] + 2.0 * A0 * A1 * x12[0],
             A0 * A0 * x11[1] + A1 * A1 * x22[1] + 2.0 * A0 * A1 * x12[1],
             A0 * A0 * x11[2] + A1 * A1 * x22[2] + 2.0 * A0 * A1 * x12[2])
        _, kap, gk, bk, ck = yarn_terms(n, a1, a2, A0, A1, p)
        s = w * yarnD[k] * kap
        g0 += s * gk[0]
        g1 += s * gk[1]
        g2 += s * gk[2]
        b10 += s * A0 * bk[0]
        b11 += s * A0 * bk[1]
        b12 += s * A0 * bk[2]
        b20 += s * A1 * bk[0]
        b21 += s * A1 * bk[1]
        b22 += s * A1 * bk[2]
        if k == 0:
            c0 = (s * ck[0], s * ck[1], s * ck[2])
        else:
            c1 = (s * ck[0], s * ck[1], s * ck[2])
    nx, ny, nz = n[0], n[1], n[2]
    gn = g0 * nx + g1 * ny + g2 * nz
    h0 = (g0 - gn * nx) * inv_c
    h1 = (g1 - gn * ny) * inv_c
    h2 = (g2 - gn * nz) * inv_c
    a10, a11, a12 = a1[0], a1[1], a1[2]
    a20, a21, a22 = a2[0], a2[1], a2[2]
    r10 = a21 * h2 - a22 * h1 + b10
    r11 = a22 * h0 - a20 * h2 + b11
    r12 = a20 * h1 - a21 * h0 + b12
    r20 = h1 * a12 - h2 * a11 + b20
    r21 = h2 * a10 - h0 * a12 + b21
    r22 = h0 * a11 - h1 * a10 + b22
    A00, A01 = yarnA[0, 0], yarnA[0, 1]
    two = yarnA.shape[0] > 1
    A10 = yarnA[1, 0] if two else 0.0
    A11 = yarnA[1, 1] if two else 0.0
    for i in range(dNdX.shape[2]):
        d = o + 3 * i
        gx = dNdX[c, q, i, 0]
        gy = dNdX[c, q, i, 1]
        d11, d22, d12 = d2NdX2[c, i, 0], d2NdX2[c, i, 1], d2NdX2[c, i, 2]
        pp = m11 * d11 + m22 * d22 + 2.0 * m12 * d12
        q0 = A00 * A00 * d11 + A01 * A01 * d22 + 2.0 * A00 * A01 * d12
        q1 = A10 * A10 * d11 + A11 * A11 * d22 + 2.0 * A10 * A11 * d12
        loc[d] += r10 * gx + r20 * gy + pp * nx + c0[0] * q0 + c1[0] * q1
        loc[d + 1] += r11 * gx + r21 * gy + pp * ny + c0[1] * q0 + c1[1] * q1
        loc[d + 2] += r12 * gx + r22 * gy + pp * nz + c0[2] * q0 + c1[2] * q1


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def cell_curvatures(x, cell_dofs, dNdX, d2NdX2, kappa):
    """κ = n·x,αβ at every point of the given cells (same arithmetic as :func:`shell_forces`):
    kappa (n_cells n_q, 3) = (κ11, κ22, κ12)."""
    n_cells, n_q, n_dofs = dNdX.shape[0], dNdX.shape[1], dNdX.shape[2]
    for c in range(n_cells):
        h = np.zeros((3, 3))
        for i in range(n_dofs):
            d = 3 * cell_dofs[c, i]
            for k in range(3):
                for j in range(3):
                    h[k, j] += x[d + k] * d2NdX2[c, i, j]
        for q in range(n_q):
            F = np.zeros((3, 2))
            for i in range(n_dofs):
                d = 3 * cell_dofs[c, i]
                for k in range(3):
                    F[k, 0] += x[d + k] * dNdX[c, q, i, 0]
                    F[k, 1] += x[d + k] * dNdX[c, q, i, 1]
            nx = F[1, 0] * F[2, 1] - F[2, 0] * F[1, 1]
            ny = F[2, 0] * F[0, 1] - F[0, 0] * F[2, 1]
            nz = F[0, 0] * F[1, 1] - F[1, 0] * F[0, 1]
            nn = np.sqrt(nx * nx + ny * ny + nz * nz)
            for j in range(3):
                kappa[c * n_q + q, j] = (nx * h[0, j] + ny * h[1, j] + nz * h[2, j]) / nn


# --- the UFL definition of the membrane virtual work ------------------------------------------

def membrane_virtual_work(x, S_q, v, degree: int):
    """δW_int = ∫ (F S) : ∇δx dA₀ with S = [[S11, S12], [S12, S22]] from the quadrature
    coefficient ``S_q`` = (S11, S22, S12)."""
    F = ufl.grad(x)
    S = ufl.as_matrix([[S_q[0], S_q[2]], [S_q[2], S_q[1]]])
    dx = ufl.dx(metadata={"quadrature_degree": degree, "quadrature_rule": "default"})
    return ufl.inner(ufl.dot(F, S), ufl.grad(v)) * dx


class UFLMembrane:
    """The membrane internal force assembled by dolfinx from the UFL form (the definition).

    Used by the tests to check the fast path, and available as ``solver.assembly = "ufl"``.
    """

    def __init__(self, ply: PlyDiscretisation):
        self.ply = ply
        self.Q = compat.quadrature_space(ply.msh, ply.degree, 3)
        self.S_q = fem.Function(self.Q)
        v = ufl.TestFunction(ply.V)
        self.form = fem.form(membrane_virtual_work(ply.x_fn, self.S_q, v, ply.degree))
        n_cells = ply.cell_dofs.shape[0]
        self.qdofs = compat.cell_dofs(self.Q)[:n_cells]

    def set_stress(self, S: np.ndarray) -> None:
        """Write per-point S (n_cells n_q, 3), cell → point order, into the quadrature space."""
        n_q = self.ply.quad_points.shape[0]
        arr = self.S_q.x.array.reshape(-1, 3)
        arr[self.qdofs.reshape(-1)] = S.reshape(-1, n_q, 3).reshape(-1, 3)
        compat.scatter_forward(self.S_q)

    def force(self, out: np.ndarray) -> None:
        """Assemble f_int (local, owned entries summed over processes) into ``out``."""
        out[:] = assemble_into(self.ply.f_fn, self.form)

# --- stable time step ------------------------------------------------------------------------

def largest_shear_stiffness(law: FabricLaw) -> float:
    """max(0, max C12(γ) over 0 ≤ γ ≤ 60°): the shear stiffness of the stable step's bound."""
    return max(float(np.max(law.c12(np.linspace(0.0, np.pi / 3, 61)))), 0.0)


def membrane_stiffness_voigt(law: FabricLaw, a1, a2) -> np.ndarray:
    """In-plane tangent at the reference, Voigt (11, 22, 2·12) in X axes.

    In the fibre basis (γ = 0) N11 = C11 ε11, N22 = C22 ε22, N12 = C12 γ12, so
    D_f = diag(C11, C22, max C12 over 0..60°); rotated to X axes by the fibre angle.
    """
    Df = np.diag([law.C11, law.C22, largest_shear_stiffness(law)])
    c, s = a1[0], a1[1]
    # strain transformation ε_f = T ε_X (engineering shear)
    T = np.array([[c * c, s * s, c * s],
                  [s * s, c * c, -c * s],
                  [-2 * c * s, 2 * c * s, c * c - s * s]])
    return T.T @ Df @ T


def reference_stiffness_factor(law: FabricLaw, a1, a2) -> np.ndarray:
    """Lᵀ (3, 3) with D = L Lᵀ the reference tangent (:func:`membrane_stiffness_voigt`), from
    its eigendecomposition: Lᵀ = (Q √Λ)ᵀ."""
    lam, Q = np.linalg.eigh(membrane_stiffness_voigt(law, a1, a2))
    return np.ascontiguousarray((Q * np.sqrt(np.maximum(lam, 0.0))).T)


def membrane_element_stiffness(ply: PlyDiscretisation, F=None) -> np.ndarray:
    """In-plane stiffness of every owned cell, K_e = Σ_q w_q|J| Bᵀ D B with B the
    strain–displacement matrix (ε11, ε22, 2ε12) of the in-plane dofs, ordered (u_x, u_y) per
    node: (n_cells, 2 n_dofs, 2 n_dofs); K_e = G_eᵀ G_e with G_e of
    :func:`membrane_element_factor`."""
    G = membrane_element_factor(ply, F)
    return np.matmul(G.transpose(0, 2, 1), G)


def membrane_element_factor(ply: PlyDiscretisation, F=None, law=None) -> np.ndarray:
    """G_e (n_cells, 3 n_q, 2 n_dofs) with K_e = G_eᵀ G_e (:func:`membrane_element_stiffness`):
    the rows √(w_q|J|) L_qᵀ B_q of every point, D_q = L_q L_qᵀ. Its n_q·3 rows are fewer than
    the 2 n_dofs columns (9 against 12 for P2), and the nonzero eigenvalues of GᵀG and G Gᵀ
    are the same, so the stable step takes the smaller matrix (:func:`stable_time_step`).
    ``law``: the constants of D (default the ply's law).

    At the reference (``F`` None) D is :func:`membrane_stiffness_voigt`. With the deformation
    gradient ``F`` (n_points, 3, 2) of a deformed ply, the stiffness of the current
    configuration in the tangent frame R of the polar decomposition F = R U: gradients
    ∇ₓφ = U⁻¹∇_Xφ, areas J dA₀ (J = det U), and the yarns along their current directions
    ã = U a⁰/|U a⁰|, so that

        D = C11 t₁t₁ᵀ + C22 t₂t₂ᵀ + C12 s sᵀ,   t = (ã_x², ã_y², ã_x ã_y),
        s = (2ã₁ₓã₂ₓ, 2ã₁ᵧã₂ᵧ, ã₁ₓã₂ᵧ + ã₁ᵧã₂ₓ)

    (C12 the largest over 0..60°), which at F = I is the same D. A sheared cell is thinner
    across the yarns, and this is what the step has to follow (:func:`stable_time_step`).
    """
    g = ply.dNdX                                       # (nc, nq, nd, 2)
    nc, nq, nd, _ = g.shape
    law = ply.law if law is None else law
    w = ply.wdet
    if F is None:
        Lt = np.broadcast_to(reference_stiffness_factor(law, ply.a1, ply.a2), (nc, nq, 3, 3))
    else:
        F = np.asarray(F).reshape(nc, nq, 3, 2)
        # U = √(FᵀF) in closed form, U⁻¹, det U
        U, U_inv, det_u = right_stretch_tensors(np.matmul(F.transpose(0, 1, 3, 2), F),
                                                floor=1e-300)
        g = np.matmul(g, U_inv)
        w = w * det_u
        t1 = np.matmul(U, ply.a1)
        t2 = np.matmul(U, ply.a2)
        t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
        t2 /= np.linalg.norm(t2, axis=-1, keepdims=True)
        c12_max = largest_shear_stiffness(law)

        def voigt(a):
            return np.stack([a[..., 0] ** 2, a[..., 1] ** 2, a[..., 0] * a[..., 1]], axis=-1)

        sh = np.stack([2 * t1[..., 0] * t2[..., 0], 2 * t1[..., 1] * t2[..., 1],
                       t1[..., 0] * t2[..., 1] + t1[..., 1] * t2[..., 0]], axis=-1)
        # D = L Lᵀ with the columns of L = √C11 t₁, √C22 t₂, √C12 s (Voigt vectors)
        Lt = np.stack([math.sqrt(law.C11) * voigt(t1), math.sqrt(law.C22) * voigt(t2),
                       math.sqrt(c12_max) * sh], axis=-2)
    B = np.zeros((nc, nq, 3, 2 * nd))
    B[:, :, 0, 0::2] = g[..., 0]
    B[:, :, 1, 1::2] = g[..., 1]
    B[:, :, 2, 0::2] = g[..., 1]
    B[:, :, 2, 1::2] = g[..., 0]
    G = np.matmul(Lt, B) * np.sqrt(w)[:, :, None, None]
    return G.reshape(nc, nq * 3, 2 * nd)


def element_masses(ply: PlyDiscretisation) -> np.ndarray:
    """Each owned cell's own HRZ masses (n_cells, n_dofs): its share of the assembled nodal
    masses, m_e,i = s_i ρ_A A_e (mass scaling included; :func:`hrz_shares`)."""
    area = ply.wdet.sum(axis=1)
    return ply.mass_scaling * ply.areal_density * area[:, None] * hrz_shares(ply.degree)[None, :]


def largest_element_eigenvalue(ply: PlyDiscretisation, F=None, law=None) -> float:
    """max_e λ_max(M_e^{-½} K_e M_e^{-½}) over the owned cells (numpy; the definition).

    With K_e = G_eᵀ G_e (:func:`membrane_element_factor`) and H_e = G_e M_e^{-½}, the nonzero
    eigenvalues of H_eᵀ H_e are those of H_e H_eᵀ: 9x9 for P2 instead of 12x12, 3x3 for P1."""
    G = membrane_element_factor(ply, F, law)
    minv = 1.0 / np.sqrt(np.repeat(element_masses(ply), 2, axis=1))
    H = G * minv[:, None, :]
    return float(np.max(np.linalg.eigvalsh(np.matmul(H, H.transpose(0, 2, 1)))[:, -1]))


def p1_largest_element_eigenvalue(ply: PlyDiscretisation, F=None, law=None) -> float:
    """:func:`largest_element_eigenvalue` of a P1 ply (one point, three nodes) by the compiled
    :func:`p1_element_eigenvalues`: the same matrices, each cell's 3x3 eigenvalue by
    :func:`largest_symmetric_eigenvalue_3x3`, not LAPACK's (≈ 10x faster on a 7200-cell ply)."""
    law = ply.law if law is None else law
    deformed = F is not None
    F = np.zeros((0, 3, 2)) if F is None else np.asarray(F, dtype=np.float64).reshape(-1, 3, 2)
    return p1_element_eigenvalues(ply.dNdX, ply.wdet, element_masses(ply), deformed, F,
                                  np.asarray(ply.a1, dtype=np.float64),
                                  np.asarray(ply.a2, dtype=np.float64),
                                  reference_stiffness_factor(law, ply.a1, ply.a2),
                                  math.sqrt(law.C11), math.sqrt(law.C22),
                                  math.sqrt(largest_shear_stiffness(law)))


@numba.njit(cache=True, error_model="numpy")
def jacobi_largest_eigenvalue_3x3(a):
    """λ_max of the symmetric 3x3 matrix ``a`` (overwritten) by cyclic Jacobi rotations: each
    rotation in the plane (p, q) zeroes a_pq, t = sgn θ/(|θ| + √(θ² + 1)), θ = (a_qq − a_pp)/(2a_pq),
    a_pp −= t a_pq, a_qq += t a_pq, until the off-diagonal part is below 1e-16 of the diagonal
    (quadratic convergence: a few sweeps). Accurate to round-off of |a| for any spectrum."""
    for _ in range(50):
        off = a[0, 1] * a[0, 1] + a[0, 2] * a[0, 2] + a[1, 2] * a[1, 2]
        diag = a[0, 0] * a[0, 0] + a[1, 1] * a[1, 1] + a[2, 2] * a[2, 2]
        if off <= 1e-32 * diag or off == 0.0:
            break
        for p, q, r in ((0, 1, 2), (0, 2, 1), (1, 2, 0)):
            apq = a[p, q]
            if apq == 0.0:
                continue
            theta = (a[q, q] - a[p, p]) / (2.0 * apq)
            if abs(theta) > 1e150:
                t = 0.5 / theta
            else:
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            a[p, p] -= t * apq
            a[q, q] += t * apq
            a[p, q] = a[q, p] = 0.0
            arp = a[r, p]
            arq = a[r, q]
            a[r, p] = a[p, r] = c * arp - s * arq
            a[r, q] = a[q, r] = s * arp + c * arq
    return max(a[0, 0], max(a[1, 1], a[2, 2]))


@numba.njit(cache=True, error_model="numpy")
def largest_symmetric_eigenvalue_3x3(a):
    """λ_max of the symmetric 3x3 matrix ``a`` (overwritten where Jacobi is needed).

    The closed form of the characteristic cubic: q = tr a/3, p = √(|a − qI|²_F / 6),
    r = det((a − qI)/p)/2 ∈ [−1, 1], λ_max = q + 2p cos(arccos(r)/3). Its error grows as
    ε p/√(1 + r) where the two largest eigenvalues meet (r → −1: half the digits lost; an
    undeformed cell with C11 = C22 is there exactly), so for 1 + r < 1e-6 the Jacobi
    rotations of :func:`jacobi_largest_eigenvalue_3x3` give it instead; elsewhere the closed
    form is within ≈ 1e-13 p (measured ≤ 6e-15 of λ_max on a formed ply)."""
    a00 = a[0, 0]
    a11 = a[1, 1]
    a22 = a[2, 2]
    a01 = a[0, 1]
    a02 = a[0, 2]
    a12 = a[1, 2]
    q = (a00 + a11 + a22) / 3.0
    b00 = a00 - q
    b11 = a11 - q
    b22 = a22 - q
    p = math.sqrt((b00 * b00 + b11 * b11 + b22 * b22
                   + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6.0)
    if p == 0.0:
        return q
    ip = 1.0 / p
    b00 *= ip
    b11 *= ip
    b22 *= ip
    c01 = a01 * ip
    c02 = a02 * ip
    c12 = a12 * ip
    r = 0.5 * (b00 * (b11 * b22 - c12 * c12) - c01 * (c01 * b22 - c12 * c02)
               + c02 * (c01 * c12 - b11 * c02))
    if r < -1.0 + 1e-6:
        return jacobi_largest_eigenvalue_3x3(a)
    r = min(r, 1.0)
    return q + 2.0 * p * math.cos(math.acos(r) / 3.0)


@numba.njit(cache=True, error_model="numpy")
def p1_element_eigenvalues(dNdX, wdet, me, deformed, F, a1, a2, Lt_reference, sqrt_c11,
                           sqrt_c22, sqrt_c12):
    """max_e λ_max(H_e H_eᵀ) of P1 cells, H_e = G_e M_e^{-½} (:func:`largest_element_eigenvalue`):

        H_e H_eᵀ = w L (Σ_i m_e,i⁻¹ P_i) Lᵀ,   P_i = [[g₁², 0, g₁g₂], [0, g₂², g₁g₂],
                                                    [g₁g₂, g₁g₂, g₁² + g₂²]]

    with (g₁, g₂) = ∇φ_i of node i (its x and y columns of B give P_i), w = w_q|J|, L the rows of
    :func:`membrane_element_factor`: ``Lt_reference`` at the reference; deformed, as there,
    from U = √(FᵀF) in closed form: g ← ∇_Xφ U⁻¹, w ← w J, and the yarns t_α = U a_α/|U a_α|
    in L = (√C11 v(t₁), √C22 v(t₂), √C12 s)."""
    nc = dNdX.shape[0]
    lam_max = 0.0
    L = np.empty((3, 3))
    Ui = np.empty((2, 2))
    a = np.zeros((3, 3))
    for c in range(nc):
        w = wdet[c, 0]
        if deformed:
            f00 = F[c, 0, 0]
            f01 = F[c, 0, 1]
            f10 = F[c, 1, 0]
            f11 = F[c, 1, 1]
            f20 = F[c, 2, 0]
            f21 = F[c, 2, 1]
            C00 = f00 * f00 + f10 * f10 + f20 * f20
            C11 = f01 * f01 + f11 * f11 + f21 * f21
            C01 = f00 * f01 + f10 * f11 + f20 * f21
            j = math.sqrt(max(C00 * C11 - C01 * C01, 1e-300))
            t = math.sqrt(C00 + C11 + 2.0 * j)
            U00 = (C00 + j) / t
            U11 = (C11 + j) / t
            U01 = C01 / t
            Ui[0, 0] = U11 / j
            Ui[1, 1] = U00 / j
            Ui[0, 1] = -U01 / j
            Ui[1, 0] = -U01 / j
            w *= j
            t1x = U00 * a1[0] + U01 * a1[1]
            t1y = U01 * a1[0] + U11 * a1[1]
            t2x = U00 * a2[0] + U01 * a2[1]
            t2y = U01 * a2[0] + U11 * a2[1]
            n1 = math.sqrt(t1x * t1x + t1y * t1y)
            n2 = math.sqrt(t2x * t2x + t2y * t2y)
            t1x /= n1
            t1y /= n1
            t2x /= n2
            t2y /= n2
            L[0, 0] = sqrt_c11 * t1x * t1x
            L[0, 1] = sqrt_c11 * t1y * t1y
            L[0, 2] = sqrt_c11 * t1x * t1y
            L[1, 0] = sqrt_c22 * t2x * t2x
            L[1, 1] = sqrt_c22 * t2y * t2y
            L[1, 2] = sqrt_c22 * t2x * t2y
            L[2, 0] = sqrt_c12 * 2.0 * t1x * t2x
            L[2, 1] = sqrt_c12 * 2.0 * t1y * t2y
            L[2, 2] = sqrt_c12 * (t1x * t2y + t1y * t2x)
        else:
            for r in range(3):
                for k in range(3):
                    L[r, k] = Lt_reference[r, k]
        # P = Σ_i m_i⁻¹ P_i (Voigt 11, 22, 12)
        p00 = 0.0
        p11 = 0.0
        p22 = 0.0
        p02 = 0.0
        p12 = 0.0
        for i in range(3):
            g0 = dNdX[c, 0, i, 0]
            g1 = dNdX[c, 0, i, 1]
            if deformed:
                g0, g1 = g0 * Ui[0, 0] + g1 * Ui[1, 0], g0 * Ui[0, 1] + g1 * Ui[1, 1]
            m = 1.0 / me[c, i]
            p00 += m * g0 * g0
            p11 += m * g1 * g1
            p22 += m * (g0 * g0 + g1 * g1)
            p02 += m * g0 * g1
            p12 += m * g0 * g1
        # A = w L P Lᵀ (P₀₁ = 0)
        for r in range(3):
            lp0 = L[r, 0] * p00 + L[r, 2] * p02
            lp1 = L[r, 1] * p11 + L[r, 2] * p12
            lp2 = L[r, 0] * p02 + L[r, 1] * p12 + L[r, 2] * p22
            for s in range(r, 3):
                a[r, s] = a[s, r] = w * (lp0 * L[s, 0] + lp1 * L[s, 1] + lp2 * L[s, 2])
        if a[0, 0] + a[1, 1] + a[2, 2] <= lam_max:      # λ_max ≤ tr A (A ⪰ 0): not larger
            continue
        lam = largest_symmetric_eigenvalue_3x3(a)
        if lam > lam_max:
            lam_max = lam
    return lam_max


def reference_min_altitude(ply: PlyDiscretisation) -> float:
    """The smallest altitude of the ply's owned reference cells (their geometry does not move:
    computed once per ply)."""
    value = ply.__dict__.get("_min_altitude")
    if value is None:
        nodes = compat.geometry_cell_nodes(ply.msh)[:ply.dNdX.shape[0]]
        value = float(triangle_shape(ply.msh.geometry.x[nodes])[0].min())
        ply.__dict__["_min_altitude"] = value
    return value


def stable_time_step(ply: PlyDiscretisation, comm, F=None, law=None) -> dict:
    """Critical central-difference step of the membrane from element eigenvalues.

    Each cell's in-plane stiffness K_e = Σ_q w_q|J| Bᵀ D B and lumped mass M_e bound the global
    highest frequency: ω_max² ≤ max_e λ_max(M_e^{-½} K_e M_e^{-½}), so Δt_crit = 2/ω_max is safe
    (the out-of-plane direction of a flat, unstressed membrane has no stiffness). With ``F``
    (the current deformation gradient at the points) the same bound for the current
    configuration (:func:`membrane_element_stiffness`; the masses do not change). Also returns
    the wave-speed estimate min ℓ_e / c, c = √(max(C11, C22)/ρ_A) of docs/method.md §6, for the log.
    ``law``: the stiffness of the bound, if not the ply's law (the explicit part of the law when
    the yarn tension is implicit: C11 = C22 = 0, docs/implicit-tension.md); the wave speed is
    the ply's law's.
    """
    nc = ply.dNdX.shape[0]
    lam_max = 0.0
    min_alt = np.inf
    if nc:
        if ply.dNdX.shape[1:3] == (1, 3):           # P1: the compiled twin of the definition
            lam_max = p1_largest_element_eigenvalue(ply, F, law)
        else:
            lam_max = largest_element_eigenvalue(ply, F, law)
        min_alt = reference_min_altitude(ply)
    lam_max = comm.allreduce(lam_max, op=MPI.MAX)
    min_alt = comm.allreduce(min_alt, op=MPI.MIN)
    c = np.sqrt(max(ply.law.C11, ply.law.C22) / (ply.areal_density * ply.mass_scaling))
    return {"critical": 2.0 / np.sqrt(lam_max) if lam_max > 0 else np.inf,
            "wave_speed_estimate": min_alt / c, "min_altitude": min_alt, "wave_speed": c}


# --- the term -----------------------------------------------------------------------------------


class MembraneTerm(Term):
    """The membrane force f_i = ∫ (F S) ∇φ_i dA₀ of a ply (:mod:`fenicsx_drape.physics.term`),
    with the fibre-frame law updated at every point in the same cell pass.

    The law's state lives in the ply's state (F_prev, S, γ, the frame components; for bending
    plies κ and M too), which this pass advances over [tₙ₋₁, tₙ]. On a bending ply the pass is
    :func:`shell_forces`: the law gives the moments M too, and the cell term of the bending
    term fused with it (``bending``, its array zeroed and filled here) and, fused with that, the
    in-plane yarn cell term (``yarns``: (A, D_g) of the yarns, :data:`NO_YARNS` for none).

    ``assembly = "ufl"``: the force assembled by dolfinx from :func:`membrane_virtual_work` (the
    definition; it makes its own ghost updates). Stable step: :func:`stable_time_step`, with the
    largest eigenvalue of the terms in ``same_dofs`` (in-plane bending) added.
    """

    name = "membrane"
    adds_to = INTERNAL
    remainder_work = "membrane"           # W_int less the other terms' shares (term.py)

    def __init__(self, state, assembly: str = "numba"):
        self.state = state
        ply = state.ply
        self.ufl = UFLMembrane(ply) if assembly == "ufl" else None
        self.f = ply.f_fn.x.array               # view made once (dolfinx makes one per call)
        self.ghosts_reverse = (ply.f_fn,) if self.ufl is None else ()
        self.bending = None                     # the bending term fused into this pass
        self.yarns = NO_YARNS
        self.same_dofs = []                     # terms whose eigenvalue adds to this one's
        self.step_details = {}
        # the law of the stable step when it is not the ply's (the shear-only explicit part of
        # an implicit yarn tension, solver.tension_step): None, the ply's law
        self.law = None

    def cell_pass(self) -> None:
        """The law over [tₙ₋₁, tₙ] at every owned point and the membrane force of the owned
        cells (this rank's sums, ghost entries included); with bending, M and the fused cell
        terms."""
        st = self.state
        p = st.ply
        f = self.f
        f[:] = 0.0
        if st.bending:
            b = self.bending
            fused = b.fused_cells
            if fused:
                b.f[:] = 0.0
            shell_forces(p.x, p.cell_dofs, p.dNdX, p.d2NdX2, p.wdet, p.a1, p.a2, st.F_prev,
                         st.kappa, st.state, st.params, st.c12_data, st.dparams, st.S, st.M,
                         st.gamma, f, b.f, fused, *self.yarns, st.law_block)
        else:
            membrane_forces(p.x, p.cell_dofs, p.dNdX, p.wdet, p.a1, p.a2, st.F_prev, st.state,
                            st.params, st.c12_data, st.S, st.gamma, f, st.law_block)
        if self.ufl is not None:
            self.ufl.set_stress(st.S)
            self.ufl.force(f)

    def force(self) -> np.ndarray:
        return self.f

    def stable_time_step(self, comm, deformed: bool = False) -> tuple:
        """The element bound of :func:`stable_time_step` (in the configuration of the last
        pass when ``deformed``), the eigenvalues of ``same_dofs`` added
        (term.combined_time_step); ``step_details`` keeps the wave-speed estimate."""
        ply = self.state.ply
        info = stable_time_step(ply, comm, self.state.F_prev if deformed else None, self.law)
        self.step_details = info
        crit = info["critical"]
        # the shear alone when the law of the bound is not the ply's (implicit yarn tension)
        what = [self.name if self.law is None else f"{self.name} shear"]
        for t in self.same_dofs:
            lam = t.eigenvalue(comm, deformed)
            if lam > 0.0:
                crit = combined_time_step(crit, lam)
                what.append(t.name)
        return crit, f"{' + '.join(what)} (ply '{ply.name}')"
