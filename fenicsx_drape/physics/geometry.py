r"""Shared numba geometry (inlined kernels on scalars and tuples): 3-vectors, straight P2 cells,
kinks, and the closest point of a triangle.

Small functions on tuples (no allocation inside the loops), inlined by numba
(``inline="always"``): left to LLVM their results went through memory, and the bending
interior-facet loop on a 10 mm demo ply took 1127 against 498 ns per cell (minimum of 12
interleaved runs in one process, equal to 6e-16).

At a point of a straight P2 cell with node positions x_i, basis gradients ∇φ_i and constant
second derivatives φ_i,αβ (docs/method.md §2):

    a_α = Σ_i x_i φ_i,α,   c = a₁ × a₂,   n = c/|c|,   x,αβ = Σ_i x_i φ_i,αβ,
    H_P = Σ_i x_i (P : ∇∇φ_i)  for a constant symmetric 2×2 P,

and the half angle θ = 2 atan(s/(1 + c)) of a kink with its derivatives (:func:`half_angle`).

For the rigid tools and the contact search: the closest point of a triangle abc to a point p,
as barycentric weights (wa, wb, wc) with wa + wb + wc = 1 and the feature of the triangle it
lies on (face, edge or vertex): the walk of the Voronoi regions of the vertices, edges and face
of Ericson, Real-Time Collision Detection §5.1.5. Scalar arguments only (no arrays), so that the kernels that call it read
the coordinates in place.
"""

from __future__ import annotations

import numba
import numpy as np

#: 1, 2 and 3 as unsigned integers: the entries 3i + k of the flat (3N,) arrays indexed by
#: unsigned numbers need no test for a negative index (numba's wraparound), which a signed
#: index read from an array (``cell_dofs``, a node list) does at each access (a compare and a
#: conditional move): the kernels' gathers and scatters read i as np.uint64 and use these
U1, U2, U3 = np.uint64(1), np.uint64(2), np.uint64(3)


@numba.njit(cache=True, fastmath=True, inline="always")
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@numba.njit(cache=True, fastmath=True, inline="always")
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def unit(v):
    """(v/|v|, 1/|v|)."""
    i = 1.0 / np.sqrt(dot(v, v))
    return (v[0] * i, v[1] * i, v[2] * i), i


@numba.njit(cache=True, fastmath=True, inline="always")
def node_positions(x, dofs, r):
    """The positions x_i of the six nodes dofs[r] of a P2 cell as six 3-tuples. Read once per
    cell or facet side and indexed by loops of a fixed length, they stay in registers: not read
    again after each store into a force array (which the compiler cannot tell apart from x),
    −13 % on the interior-facet loop."""
    d0, d1, d2 = 3 * dofs[r, 0], 3 * dofs[r, 1], 3 * dofs[r, 2]
    d3, d4, d5 = 3 * dofs[r, 3], 3 * dofs[r, 4], 3 * dofs[r, 5]
    return ((x[d0], x[d0 + 1], x[d0 + 2]), (x[d1], x[d1 + 1], x[d1 + 2]),
            (x[d2], x[d2 + 1], x[d2 + 2]), (x[d3], x[d3 + 1], x[d3 + 2]),
            (x[d4], x[d4 + 1], x[d4 + 2]), (x[d5], x[d5 + 1], x[d5 + 2]))


@numba.njit(cache=True, fastmath=True, inline="always")
def tangent_gradients(xs, grad, g):
    """a₁ = Σ_i x_i φ_i,1, a₂ = Σ_i x_i φ_i,2 with xs = :func:`node_positions` (P2) and
    ∇φ_i = grad[g, i]."""
    a10 = a11 = a12 = a20 = a21 = a22 = 0.0
    for i in range(6):
        gx = grad[g, i, 0]
        gy = grad[g, i, 1]
        x0, x1, x2 = xs[i]
        a10 += x0 * gx
        a11 += x1 * gx
        a12 += x2 * gx
        a20 += x0 * gy
        a21 += x1 * gy
        a22 += x2 * gy
    return (a10, a11, a12), (a20, a21, a22)


@numba.njit(cache=True, fastmath=True, inline="always")
def projected_second_derivative(xs, r, pd2):
    """H_P = Σ_i x_i (P : ∇∇φ_i), xs = :func:`node_positions` (P2), the numbers P : ∇∇φ_i in
    pd2[r]."""
    h0 = h1 = h2 = 0.0
    for i in range(6):
        p = pd2[r, i]
        x0, x1, x2 = xs[i]
        h0 += x0 * p
        h1 += x1 * p
        h2 += x2 * p
    return (h0, h1, h2)


@numba.njit(cache=True, fastmath=True, inline="always")
def side_frame(xs, grad, g):
    """(a₁, a₂, n, 1/|a₁ × a₂|) at point row g: tangents (:func:`tangent_gradients`) and the
    unit normal n = a₁ × a₂/|a₁ × a₂|."""
    a1, a2 = tangent_gradients(xs, grad, g)
    n, inv_c = unit(cross(a1, a2))
    return a1, a2, n, inv_c


@numba.njit(cache=True, fastmath=True, inline="always")
def cell_second_derivatives(xs, d2NdX2, c):
    """x,11, x,22, x,12 = Σ_i x_i φ_i,αβ of straight P2 cell c (constant on it), xs =
    :func:`node_positions`, d2NdX2 (n_cells, 6, 3) = (φ,11, φ,22, φ,12)."""
    h00 = h01 = h02 = h10 = h11 = h12 = h20 = h21 = h22 = 0.0
    for i in range(6):
        x0, x1, x2 = xs[i]
        b0, b1, b2 = d2NdX2[c, i, 0], d2NdX2[c, i, 1], d2NdX2[c, i, 2]
        h00 += x0 * b0
        h01 += x0 * b1
        h02 += x0 * b2
        h10 += x1 * b0
        h11 += x1 * b1
        h12 += x1 * b2
        h20 += x2 * b0
        h21 += x2 * b1
        h22 += x2 * b2
    return (h00, h10, h20), (h01, h11, h21), (h02, h12, h22)


#: Taylor coefficients (−1)ᵏ/(2k + 1), k = 0…11, of atan(y)/y in y²: on |y| ≤ tan(π/16) the
#: first term left out is below 2e-17 of the sum
ATAN_TAYLOR = tuple((-1.0) ** k / (2 * k + 1) for k in range(12))


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def half_angle(s, c):
    """θ = 2 atan(s/(1 + c)) and its partial derivatives θ_s = ∂θ/∂s = 2(1 + c)/((1 + c)² + s²),
    θ_c = ∂θ/∂c = −2 s/((1 + c)² + s²) (not simplified with s² + c² = 1).

    atan without libm (whose call does not vectorise): with e = 1 + c ≥ 0 and y = tan(θ/2) =
    s/e, three half-angle steps tan(φ/2) = y/(1 + √(1 + y²)), the first written
    s/(e + √(e² + s²)) (no overflow as e → 0), give y₃ = tan(θ/16), |y₃| < tan(π/16) for
    |θ| < π, and θ = 16 atan(y₃) by the Taylor series of :data:`ATAN_TAYLOR`
    (tests/test_bending_numba.py: within 2e-15 of 2 atan(s/(1 + c)) over (−π, π))."""
    e = 1.0 + c
    den = e * e + s * s
    y = s / (e + np.sqrt(den))
    y = y / (1.0 + np.sqrt(1.0 + y * y))
    y = y / (1.0 + np.sqrt(1.0 + y * y))
    z = y * y
    a = ATAN_TAYLOR            # Horner, written out: a loop here would stay a loop
    p = (((((((((((a[11] * z + a[10]) * z + a[9]) * z + a[8]) * z + a[7]) * z + a[6]) * z
                + a[5]) * z + a[4]) * z + a[3]) * z + a[2]) * z + a[1]) * z + a[0])
    return 16.0 * y * p, 2.0 * e / den, -2.0 * s / den


# --- point–triangle ---------------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def closest_barycentric(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle abc to p as barycentric weights (wa, wb, wc) and its feature:
    0 face, 1/2/3 vertex a/b/c, 4/5/6 edge ab/bc/ca (Ericson, Real-Time Collision Detection
    §5.1.5: walk of the Voronoi regions of the vertices, edges and face)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0, 1
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0, 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return 1.0 - t, t, 0.0, 4
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0, 3
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return 1.0 - t, 0.0, t, 6
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 0.0, 1.0 - t, t, 5
    den = 1.0 / (va + vb + vc)
    wb = vb * den
    wc = vc * den
    return 1.0 - wb - wc, wb, wc, 0

