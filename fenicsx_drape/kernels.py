r"""Hand-written numba cell loops: the fast path of the internal virtual work.

The UFL form of :mod:`fenicsx_drape.shell` defines the membrane virtual work

    δW_int = ∫_{A₀} S : sym(Fᵀ ∇δx) dA₀ = ∫_{A₀} (F S) : ∇δx dA₀ ,

and this module evaluates exactly the same sum (same quadrature rule, same points) in one pass
over the owned cells, fused with the material update of :mod:`fenicsx_drape.material`:

    F_q = Σ_i x_i ⊗ ∇φ_i(X_q),   S_q = law(F_q^{prev}, F_q, state_q),
    f_i += w_q |J|_q (F_q S_q) ∇φ_i(X_q).

Only owned cells are visited; the caller adds ghost contributions across processes
(``scatter_reverse``). tests/test_shell.py checks this path against dolfinx assembly of the
UFL form to 1e-12.
"""

from __future__ import annotations

import numba
import numpy as np

from .material import STATE_SIZE, fibre_frame_update


@numba.njit(cache=True, error_model="numpy")
def membrane_forces(x, cell_dofs, dNdX, wdet, a1, a2, F_prev, state, params, c12_data,
                    S, gamma, f):
    """Update the law at every quadrature point of the owned cells and add the internal force.

    x: (3 n_nodes,) current positions (node-major); cell_dofs: (n_cells, n_dofs) node indices;
    dNdX: (n_cells, n_q, n_dofs, 2) reference gradients of the basis; wdet: (n_cells, n_q)
    quadrature weight times |det J|; a1, a2: (2,) reference warp and weft directions;
    F_prev: (n_cells n_q, 3, 2) deformation gradient at the previous step (overwritten with the
    new one); state: (n_cells n_q, 6) fibre-frame components; S: (n_cells n_q, 3) output
    (S11, S22, S12); gamma: (n_cells n_q,) output shear angle; f: (3 n_nodes,) force, *added to*.
    """
    n_cells, n_q, n_dofs = dNdX.shape[0], dNdX.shape[1], dNdX.shape[2]
    flat = state.reshape(-1)
    a1x, a1y, a2x, a2y = a1[0], a1[1], a2[0], a2[1]
    for c in range(n_cells):
        for q in range(n_q):
            p = c * n_q + q
            f00 = f01 = f10 = f11 = f20 = f21 = 0.0
            for i in range(n_dofs):
                d = 3 * cell_dofs[c, i]
                gx = dNdX[c, q, i, 0]
                gy = dNdX[c, q, i, 1]
                f00 += x[d] * gx
                f01 += x[d] * gy
                f10 += x[d + 1] * gx
                f11 += x[d + 1] * gy
                f20 += x[d + 2] * gx
                f21 += x[d + 2] * gy
            p00, p01 = F_prev[p, 0, 0], F_prev[p, 0, 1]
            p10, p11 = F_prev[p, 1, 0], F_prev[p, 1, 1]
            p20, p21 = F_prev[p, 2, 0], F_prev[p, 2, 1]
            s11, s22, s12, g = fibre_frame_update(
                p00 * p00 + p10 * p10 + p20 * p20, p01 * p01 + p11 * p11 + p21 * p21,
                p00 * p01 + p10 * p11 + p20 * p21,
                f00 * f00 + f10 * f10 + f20 * f20, f01 * f01 + f11 * f11 + f21 * f21,
                f00 * f01 + f10 * f11 + f20 * f21,
                a1x, a1y, a2x, a2y, flat, STATE_SIZE * p, params, c12_data)
            F_prev[p, 0, 0], F_prev[p, 0, 1] = f00, f01
            F_prev[p, 1, 0], F_prev[p, 1, 1] = f10, f11
            F_prev[p, 2, 0], F_prev[p, 2, 1] = f20, f21
            S[p, 0], S[p, 1], S[p, 2] = s11, s22, s12
            gamma[p] = g
            # first Piola resultant P = F S (3x2), weighted
            w = wdet[c, q]
            q00 = w * (f00 * s11 + f01 * s12)
            q01 = w * (f00 * s12 + f01 * s22)
            q10 = w * (f10 * s11 + f11 * s12)
            q11 = w * (f10 * s12 + f11 * s22)
            q20 = w * (f20 * s11 + f21 * s12)
            q21 = w * (f20 * s12 + f21 * s22)
            for i in range(n_dofs):
                d = 3 * cell_dofs[c, i]
                gx = dNdX[c, q, i, 0]
                gy = dNdX[c, q, i, 1]
                f[d] += q00 * gx + q01 * gy
                f[d + 1] += q10 * gx + q11 * gy
                f[d + 2] += q20 * gx + q21 * gy


@numba.njit(cache=True, error_model="numpy")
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


@numba.njit(cache=True, error_model="numpy")
def central_difference_update(x, v, f_int, f_ext, inv_mass, dt, damping, n_owned3):
    """Advance the owned entries by one central-difference step with mass-proportional damping.

        v_{n+½} = [(1 − cΔt/2) v_{n−½} + Δt m⁻¹ (f_ext − f_int)] / (1 + cΔt/2),
        x_{n+1} = xₙ + Δt v_{n+½}.
    """
    a = 1.0 - 0.5 * damping * dt
    b = 1.0 / (1.0 + 0.5 * damping * dt)
    for i in range(n_owned3):
        v[i] = (a * v[i] + dt * inv_mass[i] * (f_ext[i] - f_int[i])) * b
        x[i] += dt * v[i]
