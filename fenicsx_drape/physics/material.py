r"""The objective two-fibre-frame hypoelastic law of woven fabrics (docs/method.md §3).

The point functions work on plain floats, compiled by numba and inlined into
:func:`update_block`, which advances the law over a block of points held in one flat array
(:data:`LAW_BLOCK`): the cell loops of :mod:`fenicsx_drape.physics.membrane` gather a block of points,
run it, and scatter the forces (no per-point allocation; the block's loops vectorise).

Kinematics at a point (docs/method.md §2). With the 3x2 deformation gradient F = ∂x/∂X,

    C = FᵀF,   U = √C = (C + √detC·I) / √(trC + 2√detC),   J = det U,

and the Green–Naghdi (GN) components of the strain increment over [tₙ, tₙ₊₁] at the midpoint
are

    dε = U⁻¹_{n+½} (Eₙ₊₁ − Eₙ) U⁻¹_{n+½},   E = ½(C − I),   U_{n+½} = √(½(Cₙ + Cₙ₊₁)).

The midpoint metric is the mean of the two metrics rather than the metric of the midpoint
configuration x_{n+½} = ½(xₙ + xₙ₊₁) of docs/method.md §2: both are second-order accurate, but only the
former is unchanged when each configuration is rotated by a *different* rigid rotation, so the
update is exactly objective for any rotation increment, not only for small ones.

Fibre directions in GN components: f_α = U a_α⁰ / |U a_α⁰|. Two orthonormal fibre frames:
g = (g1, g2) with g1 = f1 and g2 = f1 turned +90°, h = (h1, h2) with h2 = f2 and h1 = f2 turned
−90°. The law (Voigt order 11, 22, 12 with tensor shear components)

    [dN]_g = (C11 [dε]_g11, 0, C12(|γ|) [dε]_g12),
    [dN]_h = (0, C22 [dε]_h22, C12(|γ|) [dε]_h12),

is accumulated on the frame components (Hughes–Winget), which makes it objective; the GN
resultant and its work conjugate per reference area are

    N = T1 [N]_g T1ᵀ + T2 [N]_h T2ᵀ,   S = J U⁻¹ N U⁻¹       (T1 = [g1 g2], T2 = [h1 h2]).

The shear angle is γ = π/2 − acos(f1·f2) = asin(f1·f2), from the *current* fibre vectors.

Under pure shear with inextensible yarns [N]_g12 = [N]_h12 = ½∫₀^γ C12 dγ' and the shear torque
per reference area is T(γ) = cos γ ∫₀^γ C12 (docs/verification.md).

The same update is used for bending moments M from the curvature increment with D11, D22 (and
D12) in place of C11, C22 and C12 (:func:`update_block` when any of them is non-zero, one pass
for N and M; for D11 = D22 = D12 = 0 the moments are not touched).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

# Layout of the per-point state: [N]_g (11, 22, 12) then [N]_h (11, 22, 12).
STATE_SIZE = 6

#: C12 given as a polynomial in |γ| (rad) or as a piecewise-linear table.
C12_POLYNOMIAL = 0
C12_TABLE = 1


@dataclass
class FabricLaw:
    """Material constants of the fibre-frame law, in the arrays the kernels read.

    ``c12_kind`` selects how C12(|γ|) is given: a polynomial with coefficients ``c12_coeffs``
    (C12 = Σ cₖ|γ|ᵏ, N/mm) or a table ``c12_table`` of rows (γ [rad], C12 [N/mm]) interpolated
    linearly and held constant beyond its ends. ``compression_factor`` multiplies C11 (C22)
    while the warp (weft) yarn is shorter than in the reference (low compression stiffness).
    """

    C11: float
    C22: float
    c12_kind: int = C12_POLYNOMIAL
    c12_coeffs: np.ndarray = field(default_factory=lambda: np.zeros(1))
    c12_table: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    compression_factor: float = 1.0
    D11: float = 0.0
    D22: float = 0.0
    D12: float = 0.0
    #: in-plane (geodesic) bending stiffness of the warp and weft yarns, N·mm per unit width
    #: (the second-gradient term of :mod:`fenicsx_drape.physics.inplane_bending`; 0: none)
    in_plane_bending_warp: float = 0.0
    in_plane_bending_weft: float = 0.0

    def c12(self, gamma) -> np.ndarray:
        """C12(|γ|) evaluated with numpy (for time-step estimates, checks and plots)."""
        g = np.abs(np.asarray(gamma, dtype=float))
        if self.c12_kind == C12_POLYNOMIAL:
            return np.polynomial.polynomial.polyval(g, self.c12_coeffs)
        return np.interp(g, self.c12_table[:, 0], self.c12_table[:, 1])

    @property
    def params(self) -> np.ndarray:
        """Scalar parameters packed for the kernels: C11, C22, compression factor, kind."""
        return np.array([self.C11, self.C22, self.compression_factor, float(self.c12_kind)])

    @property
    def c12_data(self) -> np.ndarray:
        """C12 coefficients (polynomial) or the flattened table (γ₀, C₀, γ₁, C₁, …)."""
        if self.c12_kind == C12_POLYNOMIAL:
            return np.ascontiguousarray(self.c12_coeffs, dtype=np.float64)
        return np.ascontiguousarray(self.c12_table, dtype=np.float64).ravel()

    @property
    def has_bending(self) -> bool:
        return self.D11 != 0.0 or self.D22 != 0.0 or self.D12 != 0.0

    @property
    def has_in_plane_bending(self) -> bool:
        return self.in_plane_bending_warp > 0.0 or self.in_plane_bending_weft > 0.0

    @property
    def bending_params(self) -> np.ndarray:
        """Bending stiffnesses packed for the kernels: D11, D22, D12 (N·mm)."""
        return np.array([self.D11, self.D22, self.D12], dtype=np.float64)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def c12_value(gamma_abs, kind, data):
    """C12(|γ|): Horner evaluation of the polynomial, or linear interpolation in the table."""
    if kind == C12_POLYNOMIAL:
        v = 0.0
        for k in range(data.size - 1, -1, -1):
            v = v * gamma_abs + data[k]
        return v
    n = data.size // 2
    if gamma_abs <= data[0]:
        return data[1]
    for k in range(1, n):
        g1 = data[2 * k]
        if gamma_abs <= g1:
            g0 = data[2 * k - 2]
            w = (gamma_abs - g0) / (g1 - g0)
            return (1.0 - w) * data[2 * k - 1] + w * data[2 * k + 1]
    return data[2 * n - 1]


# --- the law at one point --------------------------------------------------------------------
# The functions that return tuples are inlined into their callers by numba itself
# (inline="always"): left to LLVM, a loop calling them was not vectorised at all (their results
# pass through memory). Those returning one number or nothing are left to LLVM (numba's own
# inlining of everything made update_block take minutes to compile).

#: Coefficients P_k of asin(x) = x + x t Σ_k P_k t^k, t = x², |x| ≤ ½: the least-squares fit of
#: degree 12 to the series of (asin √t − √t)/t^{3/2} on [0, ¼] (Chebyshev-spaced points);
#: |x| > ½ uses asin x = π/2 − 2 asin √((1 − x)/2). Relative error ≤ 5e-15 on [−1, 1]
#: (tests/test_material.py). A polynomial, unlike libm's asin, vectorises.
ASIN_COEFFS = (0.16666666666667643, 0.07499999999885876, 0.044642857285040985,
               0.03038193621384268, 0.022372426515139373, 0.017347377143775326,
               0.014036019926389462, 0.010916384634922794, 0.013632685606115151,
               -0.007546852916231067, 0.05009005877949035, -0.06238862999984403,
               0.059174173319784064)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def arcsin(x):
    """asin x for |x| ≤ 1 (:data:`ASIN_COEFFS`)."""
    a = abs(x)
    big = a > 0.5
    z = np.sqrt(0.5 * (1.0 - a)) if big else a
    t = z * z
    c = ASIN_COEFFS            # Horner, written out: a loop here would stay a loop
    p = ((((((((((((c[12] * t + c[11]) * t + c[10]) * t + c[9]) * t + c[8]) * t + c[7]) * t
                 + c[6]) * t + c[5]) * t + c[4]) * t + c[3]) * t + c[2]) * t + c[1]) * t + c[0])
    r = z + z * (t * p)
    if big:
        r = 0.5 * np.pi - 2.0 * r
    return r if x >= 0.0 else -r


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def right_stretch(c11, c22, c12):
    """U = √C for a 2x2 SPD C, its inverse and J = det U (closed form, docs/method.md §2).

    Returns (U11, U22, U12, Ui11, Ui22, Ui12, J).
    """
    det_c = c11 * c22 - c12 * c12
    s = np.sqrt(det_c)
    t = np.sqrt(c11 + c22 + 2.0 * s)
    u11 = (c11 + s) / t
    u22 = (c22 + s) / t
    u12 = c12 / t
    j = s  # det U = √det C
    return u11, u22, u12, u22 / j, u11 / j, -u12 / j, j


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def fibre_directions(u11, u22, u12, a1x, a1y, a2x, a2y):
    """GN components of the current unit fibre vectors f_α = U a_α⁰ / |U a_α⁰|, and the
    fibre stretches λ_α = |U a_α⁰|."""
    w1x = u11 * a1x + u12 * a1y
    w1y = u12 * a1x + u22 * a1y
    w2x = u11 * a2x + u12 * a2y
    w2y = u12 * a2x + u22 * a2y
    l1 = np.sqrt(w1x * w1x + w1y * w1y)
    l2 = np.sqrt(w2x * w2x + w2y * w2y)
    return w1x / l1, w1y / l1, w2x / l2, w2y / l2, l1, l2


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def shear_angle_from_fibres(f1x, f1y, f2x, f2y):
    """γ = π/2 − acos(f1·f2) = asin(f1·f2) (rad), positive when the yarns close up."""
    c = f1x * f2x + f1y * f2y
    return arcsin(min(max(c, -1.0), 1.0))


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _frame_components(t11, t22, t12, ex, ey, fx, fy):
    """e·T·f for a symmetric 2x2 tensor T."""
    return ex * (t11 * fx + t12 * fy) + ey * (t12 * fx + t22 * fy)


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _gn_increment(im11, im22, im12, d11, d22, d12):
    """U⁻¹ d U⁻¹ for symmetric 2x2 U⁻¹ and d (GN components of an increment)."""
    a11 = im11 * d11 + im12 * d12
    a12 = im11 * d12 + im12 * d22
    a21 = im12 * d11 + im22 * d12
    a22 = im12 * d12 + im22 * d22
    return (a11 * im11 + a12 * im12, a21 * im12 + a22 * im22, a11 * im12 + a12 * im22)


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _resultant_ref(state, k, s, f1x, f1y, f2x, f2y, in11, in22, in12, jn):
    """J U⁻¹ (T1 [·]_g T1ᵀ + T2 [·]_h T2ᵀ) U⁻¹ from the frame components state[k + j s],
    j = 0…5, and the frames at n+1."""
    g2x, g2y = -f1y, f1x
    h1x, h1y = f2y, -f2x
    ng11, ng22, ng12 = state[k], state[k + s], state[k + 2 * s]
    nh11, nh22, nh12 = state[k + 3 * s], state[k + 4 * s], state[k + 5 * s]
    n11 = (ng11 * f1x * f1x + ng22 * g2x * g2x + 2.0 * ng12 * f1x * g2x
           + nh11 * h1x * h1x + nh22 * f2x * f2x + 2.0 * nh12 * h1x * f2x)
    n22 = (ng11 * f1y * f1y + ng22 * g2y * g2y + 2.0 * ng12 * f1y * g2y
           + nh11 * h1y * h1y + nh22 * f2y * f2y + 2.0 * nh12 * h1y * f2y)
    n12 = (ng11 * f1x * f1y + ng22 * g2x * g2y + ng12 * (f1x * g2y + g2x * f1y)
           + nh11 * h1x * h1y + nh22 * f2x * f2y + nh12 * (h1x * f2y + f2x * h1y))
    b11 = in11 * n11 + in12 * n12
    b12 = in11 * n12 + in12 * n22
    b21 = in12 * n11 + in22 * n12
    b22 = in12 * n12 + in22 * n22
    return (jn * (b11 * in11 + b12 * in12), jn * (b21 * in12 + b22 * in22),
            jn * (b11 * in12 + b12 * in22))


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _frame_increment(state, k, s, d11, d22, d12, f1x, f1y, f2x, f2y, k11, k22, k12):
    """Hughes–Winget step of the frame components state[k + j s] = ([·]_g, [·]_h), j = 0…5,
    from the GN increment d: [d·]_g = (k11 [d]_g11, 0, k12 [d]_g12),
    [d·]_h = (0, k22 [d]_h22, k12 [d]_h12), g1 = f1, g2 = f1 turned +90°, h2 = f2, h1 = f2
    turned −90°."""
    g2x, g2y = -f1y, f1x
    h1x, h1y = f2y, -f2x
    state[k] += k11 * _frame_components(d11, d22, d12, f1x, f1y, f1x, f1y)
    state[k + 2 * s] += k12 * _frame_components(d11, d22, d12, f1x, f1y, g2x, g2y)
    state[k + 4 * s] += k22 * _frame_components(d11, d22, d12, f2x, f2y, f2x, f2y)
    state[k + 5 * s] += k12 * _frame_components(d11, d22, d12, h1x, h1y, f2x, f2y)


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _midpoint_frames(cp11, cp22, cp12, cn11, cn22, cn12, a1x, a1y, a2x, a2y):
    """The step's midpoint quantities from the metrics C = FᵀF at tₙ (cp) and tₙ₊₁ (cn):
    U⁻¹_{n+½} with U²_{n+½} = ½(Cₙ + Cₙ₊₁), the GN strain increment
    dε = U⁻¹_{n+½} ½(Cₙ₊₁ − Cₙ) U⁻¹_{n+½}, the fibre directions f_α and stretches λ_α there.

    Returns ((Ui11, Ui22, Ui12), (dε11, dε22, dε12), (f1x, f1y, f2x, f2y), λ1, λ2).
    """
    um11, um22, um12, im11, im22, im12, _ = right_stretch(0.5 * (cp11 + cn11),
                                                          0.5 * (cp22 + cn22),
                                                          0.5 * (cp12 + cn12))
    d = _gn_increment(im11, im22, im12, 0.5 * (cn11 - cp11), 0.5 * (cn22 - cp22),
                      0.5 * (cn12 - cp12))
    f1x, f1y, f2x, f2y, l1, l2 = fibre_directions(um11, um22, um12, a1x, a1y, a2x, a2y)
    return (im11, im22, im12), d, (f1x, f1y, f2x, f2y), l1, l2


# --- the law over a block of points ------------------------------------------------------------

#: The law runs over blocks of at most LAW_BLOCK points held in one flat array: quantity r of
#: point i at ``block[r * LAW_BLOCK + i]`` (one array with constant offsets between its rows,
#: so that LLVM can tell the loads and stores of a point apart from the others': rows of a 2-D
#: array, or separate arrays, have run-time distances and were not vectorised). 48 points:
#: whole cells for 1, 2, 3, 4 and 6 quadrature points per cell, 6.3 kB per 16 rows.
LAW_BLOCK = 48
ROW_C_PREV = 0        #: C = FᵀF at tₙ (11, 22, 12)
ROW_C_NEW = 3         #: C at tₙ₊₁
ROW_KAPPA_PREV = 6    #: κ at tₙ (bending plies)
ROW_KAPPA_NEW = 9     #: κ at tₙ₊₁
ROW_STATE = 12        #: 12 rows: [N]_g, [N]_h, [M]_g, [M]_h (11, 22, 12 each), in and out
ROW_S = 24            #: out: S per reference area (11, 22, 12)
ROW_M = 27            #: out: M_ref (bending plies)
ROW_GAMMA = 30        #: out: γ at tₙ₊₁
ROW_GAMMA_MID = 31    #: scratch: |γ| at the midpoint
ROW_C12 = 32          #: scratch: C12(|γ_{n+½}|)
LAW_ROWS = 33
#: a polynomial C12 of at most this many coefficients is evaluated in the update's own pass
#: over the block (:func:`update_block`)
C12_FUSED_TERMS = 8


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _c12_rows(b, nb, kind, data):
    """Row ROW_C12 = C12(row ROW_GAMMA_MID) over the block (:func:`c12_value`); the polynomial
    with the loop over points innermost, so that each Horner step vectorises."""
    g, r = ROW_GAMMA_MID * LAW_BLOCK, ROW_C12 * LAW_BLOCK
    if kind == C12_POLYNOMIAL:
        for i in range(nb):
            b[r + i] = 0.0
        for k in range(data.size - 1, -1, -1):
            ck = data[k]
            for i in range(nb):
                b[r + i] = b[r + i] * b[g + i] + ck
    else:
        for i in range(nb):
            b[r + i] = c12_value(b[g + i], kind, data)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def update_block(b, nb, a1x, a1y, a2x, a2y, params, c12_data, D11, D22, D12):
    """Advance the law (docs/method.md §3) over one step at the first ``nb`` points of block ``b``
    (layout of :data:`LAW_BLOCK`: C, κ and the state in; the state, S, M and γ out).

    a1⁰, a2⁰ the reference fibre directions; ``params`` = (C11, C22, compression factor cf, C12
    kind), ``c12_data`` as :attr:`FabricLaw.c12_data`. At each point, from the midpoint
    quantities of :func:`_midpoint_frames`,

        [dN]_g = (C11 [dε]_g11, 0, C12 [dε]_g12),   [dN]_h = (0, C22 [dε]_h22, C12 [dε]_h12),

    C12 = C12(|γ_{n+½}|), C11 (C22) times cf while the warp (weft) is shorter than in the
    reference, accumulated on the frame components (Hughes–Winget), then at tₙ₊₁

        S = J U⁻¹ (T1 [N]_g T1ᵀ + T2 [N]_h T2ᵀ) U⁻¹,   γ = asin(f1·f2).

    With any of D11, D22, D12 non-zero (a ply with bending), also the moments, from the
    curvature increment in GN components at the same
    midpoint metric, dχ = U⁻¹_{n+½} (κₙ₊₁ − κₙ) U⁻¹_{n+½}, with D11, D22, D12 in place of C11,
    C22, C12 in the frame components [M]_g, [M]_h (rows ROW_STATE+6…), and M_ref = J U⁻¹ M_e U⁻¹
    at tₙ₊₁ (rows ROW_M). κ = n·x,αβ is invariant under rigid motions and the frames are GN
    components, so the update is exactly objective.

    One pass over the block when C12 is a polynomial of at most :data:`C12_FUSED_TERMS`
    coefficients (|γ_{n+½}| and its C12 at each point, then the update); otherwise three:
    |γ_{n+½}|, C12 of it (:func:`_c12_rows`), the update. LLVM vectorises the passes across
    points (the block holds every input and output of a point at constant offsets; not the
    table's C12): the law alone, 26 against 180 ns per point in a loop over points calling the
    point functions one point at a time (AVX-512 host, one core). The three passes computed
    the midpoint quantities twice (cheaper than twelve more rows of loads and stores); the one
    pass computes them once and makes the same Horner sums (the polynomial padded with
    leading zeros): the P1 membrane pass on the 5 mm hemisphere lattice 0.86 of its time (one
    core, interleaved in one process), the results bit for bit.
    """
    nb_ = LAW_BLOCK
    # a run-time flag, not an argument: a literal True/False at the call sites made numba
    # compile the whole function twice (≈ 40 s each); LLVM still vectorises the loops
    bending = D11 != 0.0 or D22 != 0.0 or D12 != 0.0
    kind = int(params[3])
    n_c = c12_data.size
    fused = kind == C12_POLYNOMIAL and n_c <= C12_FUSED_TERMS
    if not fused:
        for i in range(nb):
            _, _, (f1x, f1y, f2x, f2y), _, _ = _midpoint_frames(
                b[ROW_C_PREV * nb_ + i], b[(ROW_C_PREV + 1) * nb_ + i],
                b[(ROW_C_PREV + 2) * nb_ + i], b[ROW_C_NEW * nb_ + i],
                b[(ROW_C_NEW + 1) * nb_ + i], b[(ROW_C_NEW + 2) * nb_ + i], a1x, a1y, a2x, a2y)
            b[ROW_GAMMA_MID * nb_ + i] = abs(shear_angle_from_fibres(f1x, f1y, f2x, f2y))
        _c12_rows(b, nb, kind, c12_data)
    # the polynomial's coefficients padded with leading zeros (0·γ + 0 = 0: the same Horner
    # sums as _c12_rows')
    q0 = c12_data[0] if fused and n_c > 0 else 0.0
    q1 = c12_data[1] if fused and n_c > 1 else 0.0
    q2 = c12_data[2] if fused and n_c > 2 else 0.0
    q3 = c12_data[3] if fused and n_c > 3 else 0.0
    q4 = c12_data[4] if fused and n_c > 4 else 0.0
    q5 = c12_data[5] if fused and n_c > 5 else 0.0
    q6 = c12_data[6] if fused and n_c > 6 else 0.0
    q7 = c12_data[7] if fused and n_c > 7 else 0.0
    C11, C22, cf = params[0], params[1], params[2]
    for i in range(nb):
        cn11 = b[ROW_C_NEW * nb_ + i]
        cn22 = b[(ROW_C_NEW + 1) * nb_ + i]
        cn12 = b[(ROW_C_NEW + 2) * nb_ + i]
        (im11, im22, im12), (d11, d22, d12), (f1x, f1y, f2x, f2y), l1, l2 = _midpoint_frames(
            b[ROW_C_PREV * nb_ + i], b[(ROW_C_PREV + 1) * nb_ + i], b[(ROW_C_PREV + 2) * nb_ + i],
            cn11, cn22, cn12, a1x, a1y, a2x, a2y)
        c11_eff = C11 if l1 >= 1.0 else C11 * cf
        c22_eff = C22 if l2 >= 1.0 else C22 * cf
        if fused:
            g = abs(shear_angle_from_fibres(f1x, f1y, f2x, f2y))
            c12 = ((((((((0.0 * g + q7) * g + q6) * g + q5) * g + q4) * g + q3) * g + q2) * g
                    + q1) * g + q0)
        else:
            c12 = b[ROW_C12 * nb_ + i]
        k = ROW_STATE * nb_ + i
        _frame_increment(b, k, nb_, d11, d22, d12, f1x, f1y, f2x, f2y, c11_eff, c22_eff, c12)
        if bending:
            kp, kn = ROW_KAPPA_PREV * nb_ + i, ROW_KAPPA_NEW * nb_ + i
            x11, x22, x12 = _gn_increment(im11, im22, im12, b[kn] - b[kp],
                                          b[kn + nb_] - b[kp + nb_],
                                          b[kn + 2 * nb_] - b[kp + 2 * nb_])
            _frame_increment(b, k + 6 * nb_, nb_, x11, x22, x12, f1x, f1y, f2x, f2y,
                             D11, D22, D12)
        # resultants at n+1 with the frames at n+1
        un11, un22, un12, in11, in22, in12, jn = right_stretch(cn11, cn22, cn12)
        f1x, f1y, f2x, f2y, l1, l2 = fibre_directions(un11, un22, un12, a1x, a1y, a2x, a2y)
        s11, s22, s12 = _resultant_ref(b, k, nb_, f1x, f1y, f2x, f2y, in11, in22, in12, jn)
        b[ROW_S * nb_ + i] = s11
        b[(ROW_S + 1) * nb_ + i] = s22
        b[(ROW_S + 2) * nb_ + i] = s12
        if bending:
            m11, m22, m12 = _resultant_ref(b, k + 6 * nb_, nb_, f1x, f1y, f2x, f2y, in11, in22,
                                           in12, jn)
            b[ROW_M * nb_ + i] = m11
            b[(ROW_M + 1) * nb_ + i] = m22
            b[(ROW_M + 2) * nb_ + i] = m12
        b[ROW_GAMMA * nb_ + i] = shear_angle_from_fibres(f1x, f1y, f2x, f2y)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def update_points(F_prev, F_new, a1, a2, state, params, c12_data, S_out, gamma_out):
    """The membrane law over flat arrays of points (the law in isolation, for unit tests): each
    point through :func:`update_block` on its own (the fibre directions may differ per point).

    F_prev, F_new: (n, 3, 2) deformation gradients at tₙ and tₙ₊₁; a1, a2: (n, 2) reference
    fibre directions; state: (n, 6) frame components, updated in place; S_out: (n, 3) second
    Piola–Kirchhoff resultant (S11, S22, S12) per reference length; gamma_out: (n,) shear
    angle at tₙ₊₁ (rad).
    """
    b = np.zeros(LAW_ROWS * LAW_BLOCK)
    nb_ = LAW_BLOCK
    # one point per block, counted at run time: a literal 1 would be a specialisation of its own
    one = 1 if F_prev.shape[0] > 0 else 0
    for p in range(F_prev.shape[0]):
        for j in range(3):
            b[(ROW_C_PREV + j) * nb_] = 0.0
            b[(ROW_C_NEW + j) * nb_] = 0.0
        for i in range(3):
            p1, p2 = F_prev[p, i, 0], F_prev[p, i, 1]
            q1, q2 = F_new[p, i, 0], F_new[p, i, 1]
            b[ROW_C_PREV * nb_] += p1 * p1
            b[(ROW_C_PREV + 1) * nb_] += p2 * p2
            b[(ROW_C_PREV + 2) * nb_] += p1 * p2
            b[ROW_C_NEW * nb_] += q1 * q1
            b[(ROW_C_NEW + 1) * nb_] += q2 * q2
            b[(ROW_C_NEW + 2) * nb_] += q1 * q2
        for j in range(STATE_SIZE):
            b[(ROW_STATE + j) * nb_] = state[p, j]
        update_block(b, one, a1[p, 0], a1[p, 1], a2[p, 0], a2[p, 1], params, c12_data,
                     0.0, 0.0, 0.0)
        for j in range(STATE_SIZE):
            state[p, j] = b[(ROW_STATE + j) * nb_]
        for j in range(3):
            S_out[p, j] = b[(ROW_S + j) * nb_]
        gamma_out[p] = b[ROW_GAMMA * nb_]


def in_plane_stability_margin(state, gamma, law) -> np.ndarray:
    """Margin of in-plane stability at each point (N/mm): C12(|γ|) + min(N_warp, N_weft).

    A yarn carrying N (its frame component, ``state[:, 0]`` warp, ``state[:, 4]`` weft: the
    resultant per current length) turns in plane against the shear stiffness plus its own
    tension: for the mode that turns it, v·K·v = (C12 + N)/λ ∫ (∂v/∂ξ)² dA₀
    (tests/test_stability.py). A compressed yarn with N < −C12 therefore makes the ply lose
    in-plane stability (the shear-mode kink of fibre composites, Rosen's σ_c = G); with no
    in-plane yarn bending in the model nothing sets the width of the band, and it collapses
    one row of cells. Negative margin: beyond that limit. ``law``: the ply's FabricLaw."""
    state = np.asarray(state)
    return law.c12(np.abs(np.asarray(gamma))) + np.minimum(state[:, 0], state[:, 4])


def right_stretch_tensors(C, floor=None):
    """The array form of :func:`right_stretch` (numpy): U = √C of symmetric positive definite
    2x2 tensors C (..., 2, 2), its inverse and J = det U, in closed form (Cayley–Hamilton):

        U = (C + √det C I) / √(tr C + 2 √det C),   U⁻¹ = adj(U)/J,   J = √det C.

    ``floor``: det C taken at least this, so that a degenerate cell stays finite."""
    det = C[..., 0, 0] * C[..., 1, 1] - C[..., 0, 1] ** 2
    j = np.sqrt(det if floor is None else np.maximum(det, floor))
    t = np.sqrt(C[..., 0, 0] + C[..., 1, 1] + 2 * j)
    U = (C + j[..., None, None] * np.eye(2)) / t[..., None, None]
    U_inv = np.empty_like(U)
    U_inv[..., 0, 0] = U[..., 1, 1]
    U_inv[..., 1, 1] = U[..., 0, 0]
    U_inv[..., 0, 1] = -U[..., 0, 1]
    U_inv[..., 1, 0] = -U[..., 1, 0]
    return U, U_inv / j[..., None, None], j


def fibre_frame_resultants(F, a1, a2, state):
    """GN resultant N (n, 2, 2), fibre stretches (n, 2) and current 3D fibre vectors (n, 2, 3)
    at the points from F (n, 3, 2) and the frame components (numpy; used at output frames).

    N = T1 [N]_g T1ᵀ + T2 [N]_h T2ᵀ as in the kernel; the 3D fibre vectors are F a_α⁰ / |F a_α⁰|.
    """
    F = np.asarray(F)
    U, _, _ = right_stretch_tensors(np.einsum("pia,pib->pab", F, F))
    w1 = np.einsum("pab,pb->pa", U, a1)
    w2 = np.einsum("pab,pb->pa", U, a2)
    l1 = np.linalg.norm(w1, axis=1)
    l2 = np.linalg.norm(w2, axis=1)
    f1 = w1 / l1[:, None]
    f2 = w2 / l2[:, None]
    g2 = np.stack([-f1[:, 1], f1[:, 0]], axis=1)
    h1 = np.stack([f2[:, 1], -f2[:, 0]], axis=1)

    def outer(a, b):
        return np.einsum("pa,pb->pab", a, b)

    N = (state[:, 0, None, None] * outer(f1, f1) + state[:, 1, None, None] * outer(g2, g2)
         + state[:, 2, None, None] * (outer(f1, g2) + outer(g2, f1))
         + state[:, 3, None, None] * outer(h1, h1) + state[:, 4, None, None] * outer(f2, f2)
         + state[:, 5, None, None] * (outer(h1, f2) + outer(f2, h1)))
    x1 = np.einsum("pia,pa->pi", F, a1)
    x2 = np.einsum("pia,pa->pi", F, a2)
    fib = np.stack([x1 / np.linalg.norm(x1, axis=1)[:, None],
                    x2 / np.linalg.norm(x2, axis=1)[:, None]], axis=1)
    return N, np.stack([l1, l2], axis=1), fib


def shear_angle(F, a1, a2) -> np.ndarray:
    """Shear angle γ (rad) from the current fibre vectors F a_α⁰ (numpy, any number of points)."""
    x1 = np.einsum("pia,pa->pi", F, a1)
    x2 = np.einsum("pia,pa->pi", F, a2)
    c = np.einsum("pi,pi->p", x1, x2) / (np.linalg.norm(x1, axis=1) * np.linalg.norm(x2, axis=1))
    return np.arcsin(np.clip(c, -1.0, 1.0))


# --- bending: moments from the curvature increment (docs/method.md §3, §4b) -----------------------------

#: Per-point state of a ply with bending: [N]_g, [N]_h, [M]_g, [M]_h (11, 22, 12 each).
STATE_SIZE_BENDING = 12
