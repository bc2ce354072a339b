r"""Hand-written numba cell loops: the fast path of the internal virtual work.

The UFL form of :mod:`fenicsx_drape.physics.shell` defines the membrane virtual work

    δW_int = ∫_{A₀} S : sym(Fᵀ ∇δx) dA₀ = ∫_{A₀} (F S) : ∇δx dA₀ ,

and this module evaluates exactly the same sum (same quadrature rule, same points) over the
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
"""

from __future__ import annotations

import numba
import numpy as np

from fenicsx_drape.physics.bending_kernel import _tangent_gradients, cell_second_derivatives, node_positions
from fenicsx_drape.physics.inplane_bending import yarn_terms
from fenicsx_drape.physics.material import (LAW_BLOCK, LAW_ROWS, ROW_C_NEW, ROW_C_PREV, ROW_GAMMA, ROW_KAPPA_NEW,
                       ROW_KAPPA_PREV, ROW_M, ROW_S, ROW_STATE, STATE_SIZE, STATE_SIZE_BENDING,
                       update_block)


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


#: Rows of the kernels' block buffer after the law's (:data:`material.LAW_BLOCK` layout): the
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
        d = 3 * cell_dofs[c, i]
        gx = dNdX[c, q, i, 0]
        gy = dNdX[c, q, i, 1]
        f00 += x[d] * gx
        f01 += x[d] * gy
        f10 += x[d + 1] * gx
        f11 += x[d + 1] * gy
        f20 += x[d + 2] * gx
        f21 += x[d + 2] * gy
    return f00, f01, f10, f11, f20, f21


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
    γ and the state back and the force f_i += w (F S) ∇φ_i.
    """
    n_cells, n_q = dNdX.shape[0], dNdX.shape[1]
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
                for j in range(STATE_SIZE):
                    state[p, j] = block[(ROW_STATE + j) * nb + i]
                s11, s22, s12 = (block[ROW_S * nb + i], block[(ROW_S + 1) * nb + i],
                                 block[(ROW_S + 2) * nb + i])
                S[p, 0], S[p, 1], S[p, 2] = s11, s22, s12
                gamma[p] = block[ROW_GAMMA * nb + i]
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
    convected curvature of the straight P2 cell (DESIGN §4b)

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

    (bending_kernel.bending_cell_forces, the same sum; its second pass over the cells is then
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
            # the cell's node positions, read once (bending_kernel.node_positions)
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
                # F = [a₁ a₂] from the node positions (bending_kernel._tangent_gradients)
                (f00, f10, f20), (f01, f11, f21) = _tangent_gradients(xs, dNdX[c], q)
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
                for j in range(STATE_SIZE_BENDING):
                    state[p, j] = block[(ROW_STATE + j) * nb + i]
                s11, s22, s12 = (block[ROW_S * nb + i], block[(ROW_S + 1) * nb + i],
                                 block[(ROW_S + 2) * nb + i])
                m11, m22, m12 = (block[ROW_M * nb + i], block[(ROW_M + 1) * nb + i],
                                 block[(ROW_M + 2) * nb + i])
                S[p, 0], S[p, 1], S[p, 2] = s11, s22, s12
                M[p, 0], M[p, 1], M[p, 2] = m11, m22, m12
                gamma[p] = block[ROW_GAMMA * nb + i]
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


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def work_increment(f, v_old, v_new, dt, n3):
    """Σ f·½Δt(v_old + v_new) over the owned entries (the bending share of W_int)."""
    w = 0.0
    for i in range(n3):
        w += f[i] * 0.5 * dt * (v_old[i] + v_new[i])
    return w
