r"""The objective two-fibre-frame hypoelastic law of woven fabrics (shared/DESIGN.md §3).

Everything here works at one quadrature point on plain floats, compiled by numba, so that the
cell loops of :mod:`fenicsx_drape.kernels` can inline it (no per-point allocation).

Kinematics at a point (DESIGN §2). With the 3x2 deformation gradient F = ∂x/∂X,

    C = FᵀF,   U = √C = (C + √detC·I) / √(trC + 2√detC),   J = det U,

and the Green–Naghdi (GN) components of the strain increment over [tₙ, tₙ₊₁] at the midpoint
are

    dε = U⁻¹_{n+½} (Eₙ₊₁ − Eₙ) U⁻¹_{n+½},   E = ½(C − I),   U_{n+½} = √(½(Cₙ + Cₙ₊₁)).

The midpoint metric is the mean of the two metrics rather than the metric of the midpoint
configuration x_{n+½} = ½(xₙ + xₙ₊₁) of DESIGN §2: both are second-order accurate, but only the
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
per reference area is T(γ) = cos γ ∫₀^γ C12 (DESIGN §8).

The same update is used for bending moments M from the curvature increment with D11, D22 (and
D12) in place of C11, C22 and C12 (:func:`shell_frame_update`, one pass for N and M; the
membrane-only :func:`fibre_frame_update` is untouched and used when D11 = D22 = D12 = 0).
"""

from __future__ import annotations

import math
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
    #: (the second-gradient term of :mod:`fenicsx_drape.inplane_bending`; 0: none)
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


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def right_stretch(c11, c22, c12):
    """U = √C for a 2x2 SPD C, its inverse and J = det U (closed form, DESIGN §2).

    Returns (U11, U22, U12, Ui11, Ui22, Ui12, J).
    """
    det_c = c11 * c22 - c12 * c12
    s = math.sqrt(det_c)
    t = math.sqrt(c11 + c22 + 2.0 * s)
    u11 = (c11 + s) / t
    u22 = (c22 + s) / t
    u12 = c12 / t
    j = s  # det U = √det C
    return u11, u22, u12, u22 / j, u11 / j, -u12 / j, j


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _unit(x, y):
    n = math.sqrt(x * x + y * y)
    return x / n, y / n


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def fibre_directions(u11, u22, u12, a1x, a1y, a2x, a2y):
    """GN components of the current unit fibre vectors f_α = U a_α⁰ / |U a_α⁰|, and the
    fibre stretches λ_α = |U a_α⁰|."""
    w1x = u11 * a1x + u12 * a1y
    w1y = u12 * a1x + u22 * a1y
    w2x = u11 * a2x + u12 * a2y
    w2y = u12 * a2x + u22 * a2y
    l1 = math.sqrt(w1x * w1x + w1y * w1y)
    l2 = math.sqrt(w2x * w2x + w2y * w2y)
    return w1x / l1, w1y / l1, w2x / l2, w2y / l2, l1, l2


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def shear_angle_from_fibres(f1x, f1y, f2x, f2y):
    """γ = π/2 − acos(f1·f2) = asin(f1·f2) (rad), positive when the yarns close up."""
    c = f1x * f2x + f1y * f2y
    if c > 1.0:
        c = 1.0
    elif c < -1.0:
        c = -1.0
    return math.asin(c)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _frame_components(t11, t22, t12, ex, ey, fx, fy):
    """e·T·f for a symmetric 2x2 tensor T."""
    return ex * (t11 * fx + t12 * fy) + ey * (t12 * fx + t22 * fy)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _gn_increment(im11, im22, im12, d11, d22, d12):
    """U⁻¹ d U⁻¹ for symmetric 2x2 U⁻¹ and d (GN components of an increment)."""
    a11 = im11 * d11 + im12 * d12
    a12 = im11 * d12 + im12 * d22
    a21 = im12 * d11 + im22 * d12
    a22 = im12 * d12 + im22 * d22
    return (a11 * im11 + a12 * im12, a21 * im12 + a22 * im22, a11 * im12 + a12 * im22)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _resultant_ref(state, k, f1x, f1y, f2x, f2y, in11, in22, in12, jn):
    """J U⁻¹ (T1 [·]_g T1ᵀ + T2 [·]_h T2ᵀ) U⁻¹ from state[k:k+6] and the frames at n+1."""
    g2x, g2y = -f1y, f1x
    h1x, h1y = f2y, -f2x
    ng11, ng22, ng12 = state[k + 0], state[k + 1], state[k + 2]
    nh11, nh22, nh12 = state[k + 3], state[k + 4], state[k + 5]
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
def _frame_increment(state, k, d11, d22, d12, f1x, f1y, f2x, f2y, k11, k22, k12):
    """Hughes–Winget step of the frame components state[k:k+6] = ([·]_g, [·]_h) from the GN
    increment d: [d·]_g = (k11 [d]_g11, 0, k12 [d]_g12), [d·]_h = (0, k22 [d]_h22, k12 [d]_h12),
    g1 = f1, g2 = f1 turned +90°, h2 = f2, h1 = f2 turned −90°."""
    g2x, g2y = -f1y, f1x
    h1x, h1y = f2y, -f2x
    state[k + 0] += k11 * _frame_components(d11, d22, d12, f1x, f1y, f1x, f1y)
    state[k + 2] += k12 * _frame_components(d11, d22, d12, f1x, f1y, g2x, g2y)
    state[k + 4] += k22 * _frame_components(d11, d22, d12, f2x, f2y, f2x, f2y)
    state[k + 5] += k12 * _frame_components(d11, d22, d12, h1x, h1y, f2x, f2y)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def fibre_frame_update(cp11, cp22, cp12, cn11, cn22, cn12,
                       a1x, a1y, a2x, a2y, state, k, params, c12_data):
    """Advance the frame components of one point over one step and return S (per ref. area).

    Arguments: the metric C = FᵀF at the previous step (cp) and at the new step (cn);
    reference fibre directions a1⁰, a2⁰;
    ``state[k:k+6]`` = ([N]_g, [N]_h) updated in place; ``params`` = (C11, C22,
    compression factor, C12 kind); ``c12_data`` as :attr:`FabricLaw.c12_data`.

    Returns (S11, S22, S12, γ at n+1).
    """
    kind = int(params[3])
    # midpoint stretch, fibre frames and strain increment dε = U⁻¹ dE U⁻¹
    um11, um22, um12, im11, im22, im12, jm = right_stretch(0.5 * (cp11 + cn11), 0.5 * (cp22 + cn22),
                                                           0.5 * (cp12 + cn12))
    d11, d22, d12 = _gn_increment(im11, im22, im12, 0.5 * (cn11 - cp11), 0.5 * (cn22 - cp22),
                                  0.5 * (cn12 - cp12))
    f1x, f1y, f2x, f2y, l1, l2 = fibre_directions(um11, um22, um12, a1x, a1y, a2x, a2y)
    c12 = c12_value(abs(shear_angle_from_fibres(f1x, f1y, f2x, f2y)), kind, c12_data)
    c11_eff = params[0] if l1 >= 1.0 else params[0] * params[2]
    c22_eff = params[1] if l2 >= 1.0 else params[1] * params[2]
    _frame_increment(state, k, d11, d22, d12, f1x, f1y, f2x, f2y, c11_eff, c22_eff, c12)
    # resultant at n+1 with the frames at n+1: S = J U⁻¹ (T1 [N]_g T1ᵀ + T2 [N]_h T2ᵀ) U⁻¹
    un11, un22, un12, in11, in22, in12, jn = right_stretch(cn11, cn22, cn12)
    f1x, f1y, f2x, f2y, l1, l2 = fibre_directions(un11, un22, un12, a1x, a1y, a2x, a2y)
    s11, s22, s12 = _resultant_ref(state, k, f1x, f1y, f2x, f2y, in11, in22, in12, jn)
    return s11, s22, s12, shear_angle_from_fibres(f1x, f1y, f2x, f2y)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def update_points(F_prev, F_new, a1, a2, state, params, c12_data, S_out, gamma_out):
    """The law over flat arrays of points (the kernel in isolation, used by unit tests).

    F_prev, F_new: (n, 3, 2) deformation gradients at tₙ and tₙ₊₁; a1, a2: (n, 2) reference
    fibre directions; state: (n, 6) frame components, updated in place; S_out: (n, 3) second
    Piola–Kirchhoff resultant (S11, S22, S12) per reference length; gamma_out: (n,) shear
    angle at tₙ₊₁ (rad).
    """
    n = F_prev.shape[0]
    flat = state.reshape(-1)
    for p in range(n):
        cp11 = cp22 = cp12 = cn11 = cn22 = cn12 = 0.0
        for i in range(3):
            p1, p2 = F_prev[p, i, 0], F_prev[p, i, 1]
            q1, q2 = F_new[p, i, 0], F_new[p, i, 1]
            cp11 += p1 * p1
            cp22 += p2 * p2
            cp12 += p1 * p2
            cn11 += q1 * q1
            cn22 += q2 * q2
            cn12 += q1 * q2
        s11, s22, s12, g = fibre_frame_update(cp11, cp22, cp12, cn11, cn22, cn12,
                                              a1[p, 0], a1[p, 1], a2[p, 0], a2[p, 1],
                                              flat, STATE_SIZE * p, params, c12_data)
        S_out[p, 0] = s11
        S_out[p, 1] = s22
        S_out[p, 2] = s12
        gamma_out[p] = g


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


# --- bending: moments from the curvature increment (DESIGN §3, §4b) -----------------------------

#: Per-point state of a ply with bending: [N]_g, [N]_h, [M]_g, [M]_h (11, 22, 12 each).
STATE_SIZE_BENDING = 12


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def shell_frame_update(cp11, cp22, cp12, cn11, cn22, cn12, kp11, kp22, kp12, kn11, kn22, kn12,
                       a1x, a1y, a2x, a2y, state, k, params, c12_data, dparams):
    """Membrane *and* bending update of one point in one pass (DESIGN §3 with M).

    As :func:`fibre_frame_update` (same arithmetic for N, so the membrane part agrees with it
    to round-off: fastmath lets LLVM contract each caller's loop its own way), plus the curvature increment in GN components at the same midpoint
    metric, dχ = U⁻¹_{n+½} (κₙ₊₁ − κₙ) U⁻¹_{n+½} with U²_{n+½} = ½(Cₙ + Cₙ₊₁), and

        [dM]_g = (D11 [dχ]_g11, 0, D12 [dχ]_g12),  [dM]_h = (0, D22 [dχ]_h22, D12 [dχ]_h12),

    accumulated in ``state[k+6:k+12]`` (Hughes–Winget on the frame components), then
    M_ref = J U⁻¹ M_e U⁻¹ at n+1. κ = n·x,αβ is invariant under rigid motions and the frames
    are GN components, so the update is exactly objective. ``dparams`` = (D11, D22, D12).

    Returns (S11, S22, S12, M11, M22, M12, γ at n+1), S and M per reference area.
    """
    kind = int(params[3])
    um11, um22, um12, im11, im22, im12, jm = right_stretch(0.5 * (cp11 + cn11), 0.5 * (cp22 + cn22),
                                                           0.5 * (cp12 + cn12))
    d11, d22, d12 = _gn_increment(im11, im22, im12, 0.5 * (cn11 - cp11), 0.5 * (cn22 - cp22),
                                  0.5 * (cn12 - cp12))
    f1x, f1y, f2x, f2y, l1, l2 = fibre_directions(um11, um22, um12, a1x, a1y, a2x, a2y)
    c12 = c12_value(abs(shear_angle_from_fibres(f1x, f1y, f2x, f2y)), kind, c12_data)
    c11_eff = params[0] if l1 >= 1.0 else params[0] * params[2]
    c22_eff = params[1] if l2 >= 1.0 else params[1] * params[2]
    _frame_increment(state, k, d11, d22, d12, f1x, f1y, f2x, f2y, c11_eff, c22_eff, c12)
    # curvature increment in GN components, same midpoint frames, moments in state[k+6:k+12]
    x11, x22, x12 = _gn_increment(im11, im22, im12, kn11 - kp11, kn22 - kp22, kn12 - kp12)
    _frame_increment(state, k + 6, x11, x22, x12, f1x, f1y, f2x, f2y,
                     dparams[0], dparams[1], dparams[2])
    # resultants at n+1 with the frames at n+1
    un11, un22, un12, in11, in22, in12, jn = right_stretch(cn11, cn22, cn12)
    f1x, f1y, f2x, f2y, l1, l2 = fibre_directions(un11, un22, un12, a1x, a1y, a2x, a2y)
    s11, s22, s12 = _resultant_ref(state, k, f1x, f1y, f2x, f2y, in11, in22, in12, jn)
    m11, m22, m12 = _resultant_ref(state, k + 6, f1x, f1y, f2x, f2y, in11, in22, in12, jn)
    return s11, s22, s12, m11, m22, m12, shear_angle_from_fibres(f1x, f1y, f2x, f2y)
