"""Independent closed-form and ODE references for the fenicsx-drape verification tests.

Nothing here imports ``fenicsx_drape``: these are the numbers the solver is compared against
(docs/method.md §3, docs/verification.md). Plain numpy/scipy functions; angles in radians unless a name says
``_deg``; units as in docs/method.md §1 (mm, N, s, t).

Contents
--------
1. Shear law under pure shear: ``c12_polynomial``, ``c12_table``, ``shear_torque``,
   ``shear_energy``.
2. Bias extension, three-zone energy method: ``bias_extension_gamma_A``,
   ``bias_extension_dgamma_A``, ``bias_extension_force``, ``bias_extension_energy``,
   ``bias_extension_selfcheck``.
3. Picture frame: ``picture_frame_angles``, ``picture_frame_gamma``,
   ``picture_frame_displacement``, ``picture_frame_affine``, ``picture_frame_force``,
   ``rotation_3d``.
4. Heavy elastica: ``heavy_elastica``, ``elastica_tip_deflection``, ``peirce_chord_angle``.
5. End-moment roll-up (Sze 2004): ``rollup_tip``.
6. Clamped square plate under uniform load: ``clamped_plate_centre_coefficient``.
"""

import math

import numpy as np
from scipy import integrate, optimize

__all__ = [
    "c12_polynomial", "c12_table", "shear_torque", "shear_energy",
    "bias_extension_gamma_A", "bias_extension_dgamma_A", "bias_extension_force",
    "bias_extension_energy", "bias_extension_selfcheck",
    "picture_frame_angles", "picture_frame_gamma", "picture_frame_displacement",
    "picture_frame_affine", "picture_frame_force", "rotation_3d",
    "heavy_elastica", "elastica_tip_deflection", "peirce_chord_angle",
    "rollup_tip", "clamped_plate_centre_coefficient", "ELASTICA_TABLE",
]

# --------------------------------------------------------------------------------------------
# 1. Shear law under pure shear (docs/method.md §3)
# --------------------------------------------------------------------------------------------


def c12_polynomial(coeffs):
    """Shear stiffness C12(|γ|) = Σ_i c_i |γ|^i  (γ in rad, C12 in N/mm), as in the scene file.

    ``coeffs = [c0, c1, c2, ...]`` (lowest power first, the order of ``C12 = [...]`` in the
    TOML scene). Returns a vectorised callable ``C12(g)`` evaluated at |g|. The callable carries
    ``.coeffs`` and ``.antiderivative(gamma)`` = ∫₀^γ C12(|g|) dg (odd in γ), which
    ``shear_torque`` uses instead of quadrature.
    """
    c = np.atleast_1d(np.asarray(coeffs, dtype=float))
    poly = np.polynomial.Polynomial(c)
    prim = poly.integ()  # P(γ) = Σ c_i γ^(i+1)/(i+1), P(0) = 0

    def C12(g):
        return poly(np.abs(np.asarray(g, dtype=float)))

    def antiderivative(gamma):
        g = np.asarray(gamma, dtype=float)
        return np.sign(g) * prim(np.abs(g))

    C12.coeffs = c
    C12.antiderivative = antiderivative
    return C12


def c12_table(points):
    """Tabulated shear stiffness: ``points = [[γ0, C0], [γ1, C1], ...]`` (γ ≥ 0, rad, sorted).

    Piecewise linear in |γ|, constant beyond the table ends (``numpy.interp``). The callable
    carries an exact ``.antiderivative(gamma)`` = ∫₀^γ C12(|g|) dg like ``c12_polynomial``.
    """
    p = np.asarray(points, dtype=float)
    gs, cs = p[:, 0], p[:, 1]
    if gs[0] > 0.0:  # constant extension down to 0
        gs, cs = np.concatenate([[0.0], gs]), np.concatenate([[cs[0]], cs])
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (cs[1:] + cs[:-1]) * np.diff(gs))])

    def C12(g):
        return np.interp(np.abs(np.asarray(g, dtype=float)), gs, cs)

    def antiderivative(gamma):
        g = np.asarray(gamma, dtype=float)
        a = np.abs(g)
        i = np.clip(np.searchsorted(gs, a, side="right") - 1, 0, len(gs) - 1)
        # exact integral of the linear piece from gs[i] to a (constant beyond the last point)
        ca = C12(a)
        return np.sign(g) * (cum[i] + 0.5 * (cs[i] + ca) * (a - gs[i]))

    C12.antiderivative = antiderivative
    return C12


def _c12_integral(gamma, c12):
    """∫₀^γ C12(|g|) dg (scalar γ), exact for polynomials, adaptive quadrature otherwise."""
    if hasattr(c12, "antiderivative"):
        return float(c12.antiderivative(gamma))
    val, _ = integrate.quad(lambda g: float(c12(g)), 0.0, float(gamma),
                            epsabs=1e-15, epsrel=1e-13, limit=200)
    return val


def shear_torque(gamma, c12):
    """Shear torque per reference area of the §3 law under pure shear.

        T(γ) = cos γ · ∫₀^γ C12(|g|) dg            [N/mm = N·mm/mm²]

    (the fibre-frame components accumulate dN12 = C12 dγ, and the work conjugate of γ per
    reference area is cos γ times that resultant). ``gamma`` scalar or array (rad); ``c12`` a
    callable of |γ| such as ``c12_polynomial(...)`` or a number (constant stiffness G, then
    T = G γ cos γ).
    """
    c12 = _as_c12(c12)
    g = np.asarray(gamma, dtype=float)
    if hasattr(c12, "antiderivative"):
        return np.cos(g) * c12.antiderivative(g)
    flat = np.array([_c12_integral(x, c12) for x in g.ravel()]).reshape(g.shape)
    out = np.cos(g) * flat
    return float(out) if out.ndim == 0 else out


def shear_energy(gamma, c12):
    """Shear energy per reference area W(γ) = ∫₀^γ T(g) dg   (scalar γ, quadrature)."""
    c12 = _as_c12(c12)
    val, _ = integrate.quad(lambda g: float(shear_torque(g, c12)), 0.0, float(gamma),
                            epsabs=1e-16, epsrel=1e-13, limit=200)
    return val


def _as_c12(c12):
    if callable(c12):
        return c12
    return c12_polynomial([float(c12)])


# --------------------------------------------------------------------------------------------
# 2. Bias extension: three-zone energy method (docs/verification.md)
# --------------------------------------------------------------------------------------------


def bias_extension_gamma_A(d, H, W):
    """Zone-A (centre) shear angle of the three-zone bias-extension idealisation.

    H×W specimen (H the clamped-to-clamped length, W the width), yarns at ±45°,
    L0 = H − W, clamp displacement d:

        γ_A(d) = π/2 − 2 acos( (L0 + d) / (√2 L0) )

    γ_A(0) = 0; γ_A = π/2 at d = (√2 − 1) L0. Zone B has γ_A/2, the clamped zone C zero.
    """
    L0 = H - W
    return np.pi / 2 - 2.0 * np.arccos((L0 + np.asarray(d, dtype=float)) / (math.sqrt(2) * L0))


def bias_extension_dgamma_A(d, H, W):
    """Analytic derivative  dγ_A/dd = 2 / ( √2 L0 · √(1 − u²) ),  u = (L0 + d)/(√2 L0)."""
    L0 = H - W
    u = (L0 + np.asarray(d, dtype=float)) / (math.sqrt(2) * L0)
    return 2.0 / (math.sqrt(2) * L0 * np.sqrt(1.0 - u * u))


def _bias_areas(H, W):
    """A_A = (2HW − 3W²)/2 (centre zone), A_B = W² (the four half-sheared triangles)."""
    return (2.0 * H * W - 3.0 * W * W) / 2.0, W * W


def bias_extension_force(d, H, W, c12):
    """Reference reaction force of the bias-extension test by the energy method [N].

        F = A_A · T(γ_A) · dγ_A/dd  +  A_B · T(γ_A/2) · ½ dγ_A/dd,
        A_A = (2HW − 3W²)/2,   A_B = W²,

    with T(γ) = ``shear_torque`` (cos γ ∫₀^γ C12) and γ_A = ``bias_extension_gamma_A``.
    ``d`` scalar or array; ``c12`` callable of |γ| or a constant.
    """
    c12 = _as_c12(c12)
    A_A, A_B = _bias_areas(H, W)
    gA = bias_extension_gamma_A(d, H, W)
    dg = bias_extension_dgamma_A(d, H, W)
    return A_A * shear_torque(gA, c12) * dg + A_B * shear_torque(gA / 2.0, c12) * 0.5 * dg


def bias_extension_energy(d, H, W, c12):
    """Three-zone shear energy  E(d) = A_A ∫₀^{γ_A} T dg + A_B ∫₀^{γ_A/2} T dg   [N·mm].

    Its derivative dE/dd is ``bias_extension_force`` (see ``bias_extension_selfcheck``).
    Scalar ``d``.
    """
    c12 = _as_c12(c12)
    A_A, A_B = _bias_areas(H, W)
    gA = float(bias_extension_gamma_A(d, H, W))
    return A_A * shear_energy(gA, c12) + A_B * shear_energy(gA / 2.0, c12)


def bias_extension_selfcheck(d, H, W, c12, h=None):
    """Relative difference between dE/dd (5-point central difference of
    ``bias_extension_energy``, step h, error O(h⁴)) and ``bias_extension_force`` at d.

    Returns (dE_dd, F, rel) with rel = |dE/dd − F| / |F|.
    """
    if h is None:
        h = 1e-2 * max(1.0, abs(d)) * (H - W) / 100.0
    E = lambda x: bias_extension_energy(x, H, W, c12)  # noqa: E731
    dE = (-E(d + 2 * h) + 8 * E(d + h) - 8 * E(d - h) + E(d - 2 * h)) / (12 * h)
    F = float(bias_extension_force(d, H, W, c12))
    return dE, F, abs(dE - F) / abs(F)


# --------------------------------------------------------------------------------------------
# 3. Picture frame (docs/verification.md)
# --------------------------------------------------------------------------------------------


def picture_frame_angles(d, L_frame):
    """Frame half-angle θ and shear γ for a picture frame pulled along a diagonal.

    Square frame of side L_frame (pin-jointed), pulled apart by d along one diagonal:
    the pulled diagonal has length 2 L cos θ = √2 L + d, so

        cos θ = (√2 L_frame + d) / (2 L_frame),     γ = π/2 − 2θ

    (θ = π/4 and γ = 0 at d = 0; θ is half the frame angle at the pulled corners,
    that angle being 90° − γ). Returns (θ, γ) in rad.
    """
    c = (math.sqrt(2) * L_frame + np.asarray(d, dtype=float)) / (2.0 * L_frame)
    theta = np.arccos(c)
    return theta, np.pi / 2 - 2.0 * theta


def picture_frame_gamma(d, L_frame):
    """Shear angle γ(d) = π/2 − 2 acos((√2 L + d)/(2L)) of the picture frame [rad]."""
    return picture_frame_angles(d, L_frame)[1]


def picture_frame_displacement(gamma, L_frame):
    """Inverse: diagonal displacement d = 2L cos(π/4 − γ/2) − √2 L for a frame shear γ."""
    return 2.0 * L_frame * np.cos(np.pi / 4 - np.asarray(gamma, dtype=float) / 2) \
        - math.sqrt(2) * L_frame


def picture_frame_affine(gamma):
    """In-plane affine map A of the pinned rhombus frame at shear angle γ (rad).

    Convention: the reference square has its sides (= the fibres, inextensible) along
    e1 = x and e2 = y; the frame is pulled along the diagonal (1, 1)/√2, which stays fixed
    in direction and lengthens, while (1, −1)/√2 shortens. The deformed fibre directions
    are the columns

        A e1 = (cos γ/2, sin γ/2),   A e2 = (sin γ/2, cos γ/2),

    i.e. unit vectors at −(45° − γ/2) and +(45° − γ/2) from the diagonal (1, 1)/√2, so

        A = [[cos γ/2, sin γ/2],
             [sin γ/2, cos γ/2]],   |A e1| = |A e2| = 1,   A e1 · A e2 = sin γ,

    the angle between the fibres is 90° − γ, det A = cos γ (area ratio), and A is symmetric
    (pure stretch, no rotation). A point X moves to X0 + A (X − X0) (scene clamp
    ``affine = {matrix = A, center = X0}``). With L_frame the side, the pulled diagonal
    grows by d = ``picture_frame_displacement(γ, L_frame)``. Negative γ shears the other way.
    """
    g = float(gamma)
    c, s = math.cos(g / 2), math.sin(g / 2)
    return np.array([[c, s], [s, c]])


def picture_frame_force(d, L_frame, c12):
    """Picture-frame reference forces by the energy method (area L², uniform shear γ).

    F dd = L² T(γ) dγ with dd = L sin θ dγ, hence

        F = L T(γ) / sin θ,     F_s = F / (2 cos θ) = L T(γ) / cos γ = L ∫₀^γ C12,

    where F_s is the normalised shear force (docs/verification.md). Returns (F, F_s) [N].
    """
    c12 = _as_c12(c12)
    theta, gamma = picture_frame_angles(d, L_frame)
    T = shear_torque(gamma, c12)
    F = L_frame * T / np.sin(theta)
    return F, F / (2.0 * np.cos(theta))


def rotation_3d(axis, angle):
    """Rotation matrix (3×3) by ``angle`` (rad, right-hand rule) about ``axis`` (any length).

    Rodrigues: Q = I + sin φ K + (1 − cos φ) K², K the cross-product matrix of the unit axis.
    """
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


# --------------------------------------------------------------------------------------------
# 4. Heavy elastica (cantilever under its own weight, docs/verification.md)
# --------------------------------------------------------------------------------------------

#: κ = qL³/EI → tip deflection δ/L (docs/verification.md)
ELASTICA_TABLE = {1.0: 0.12347, 2.0: 0.23851, 4.0: 0.42516, 8.0: 0.64063,
                  10.0: 0.70020, 20.0: 0.82988}


def _elastica_solve(kappa, tol=1e-10, nodes=201):
    """Dimensionless heavy elastica, t = s/L ∈ [0, 1], state y = (θ, θ', ξ, ζ):

        θ'' = −κ (1 − t) cos θ,   ξ' = cos θ,   ζ' = −sin θ,
        θ(0) = 0, θ'(1) = 0, ξ(0) = 0, ζ(0) = 0.

    Continuation in κ from the small-load (linear) solution θ = κ(1 − (1−t)³)/6.
    """
    def rhs(t, y, k):
        return np.vstack([y[1], -k * (1.0 - t) * np.cos(y[0]), np.cos(y[0]), -np.sin(y[0])])

    def bc(ya, yb):
        return np.array([ya[0], yb[1], ya[2], ya[3]])

    t = np.linspace(0.0, 1.0, nodes)
    k0 = min(kappa, 1.0)
    th = k0 * (1.0 - (1.0 - t) ** 3) / 6.0
    y = np.vstack([th, k0 * (1.0 - t) ** 2 / 2.0,
                   integrate.cumulative_trapezoid(np.cos(th), t, initial=0.0),
                   -integrate.cumulative_trapezoid(np.sin(th), t, initial=0.0)])
    # continuation steps: geometric in κ beyond 1
    n_steps = max(1, int(math.ceil(math.log2(max(kappa, 1.0)) * 2)))
    ks = [k0] + list(np.geomspace(max(k0, 1e-12), kappa, n_steps + 1)[1:]) if kappa > k0 \
        else [kappa]
    sol = None
    for k in ks:
        sol = integrate.solve_bvp(lambda tt, yy, kk=k: rhs(tt, yy, kk), bc, t, y,
                                  tol=tol, max_nodes=100000)
        if not sol.success:
            raise RuntimeError(f"heavy elastica: solve_bvp failed at κ={k}: {sol.message}")
        t, y = sol.x, sol.y
    return sol


def heavy_elastica(L, q_over_EI, n=201, tol=1e-10):
    """Inextensible cantilever hanging under its own weight (heavy elastica).

    Clamped horizontally at s = 0, free at s = L, distributed weight q per unit length
    (per unit width: q/EI = ρ_A g / D). θ(s) is the slope angle measured **downward** from
    the horizontal (gravity bends the strip down, θ ≥ 0):

        EI θ'' = −q (L − s) cos θ,   θ(0) = 0,   θ'(L) = 0,
        x' = cos θ,  z' = −sin θ,    x(0) = z(0) = 0,

    solved with ``scipy.integrate.solve_bvp`` (continuation in κ = qL³/EI). The axes: x along
    the undeformed strip, z **up** (so the hanging strip has z ≤ 0; gravity along −z, as in the
    scene's ``acceleration = [0, 0, −9810]``).

    Returns dict with ``s``, ``theta``, ``x``, ``z`` (arrays of length n), ``kappa``,
    ``delta_over_L`` = −z(L)/L (vertical tip deflection, positive downward),
    ``x_tip_over_L`` = x(L)/L and ``chord_angle_deg`` (chord clamp→tip below horizontal).
    """
    kappa = float(q_over_EI) * L ** 3
    if kappa == 0.0:
        s = np.linspace(0.0, L, n)
        zero = np.zeros_like(s)
        return dict(s=s, theta=zero, x=s.copy(), z=zero.copy(), kappa=0.0,
                    delta_over_L=0.0, x_tip_over_L=1.0, chord_angle_deg=0.0)
    sol = _elastica_solve(kappa, tol=tol)
    t = np.linspace(0.0, 1.0, n)
    y = sol.sol(t)
    d = -float(sol.sol(1.0)[3])
    xt = float(sol.sol(1.0)[2])
    return dict(s=t * L, theta=y[0], x=y[2] * L, z=y[3] * L, kappa=kappa,
                delta_over_L=d, x_tip_over_L=xt,
                chord_angle_deg=math.degrees(math.atan2(d, xt)))


def elastica_tip_deflection(kappa):
    """Vertical tip deflection δ/L of the heavy elastica for κ = qL³/EI (see ``heavy_elastica``).

    Small-load limit δ/L → κ/8 (linear cantilever under uniform load).
    """
    return heavy_elastica(1.0, kappa)["delta_over_L"]


def peirce_chord_angle(kappa):
    """Angle (degrees) below the horizontal of the chord from the clamp to the tip,
    tan φ = δ / x_tip, of the heavy elastica with κ = qL³/EI.

    Peirce's cantilever test (overhang l bent down to the 41.5° chord) reads the bending
    length c = l/2, D = q c³; the exact elastica gives φ = 41.5° at κ = q l³/D ≈ 8.00,
    consistent with (l/c)³ = 8.
    """
    return heavy_elastica(1.0, kappa)["chord_angle_deg"]


def peirce_kappa(angle_deg=41.5):
    """κ at which the heavy-elastica chord angle equals ``angle_deg`` (root of
    ``peirce_chord_angle``, brentq)."""
    return optimize.brentq(lambda k: peirce_chord_angle(k) - angle_deg, 4.0, 16.0, xtol=1e-10)


# --------------------------------------------------------------------------------------------
# 5. End-moment roll-up (Sze et al. 2004)
# --------------------------------------------------------------------------------------------


def rollup_tip(L, D, m):
    """Tip position of a cantilever strip (length L, bending stiffness D per unit width,
    clamped at the origin along +x) under an end moment m per unit width: a circular arc of
    radius R = D/m,

        x_tip = R sin(L/R),   z_tip = R (1 − cos(L/R)),

    z towards the centre of curvature (the side the moment rolls it to). The arc closes a
    full circle, tip back at the origin, at m = 2π D / L. m = 0 gives (L, 0). Exact for any
    rotation, hence the objectivity test of the bending update. Returns (x_tip, z_tip).
    """
    m = float(m)
    if m == 0.0:
        return float(L), 0.0
    R = D / m
    # R (1 − cos φ) written as 2 R sin²(φ/2): no cancellation for small moments
    return R * math.sin(L / R), 2.0 * R * math.sin(L / (2.0 * R)) ** 2


# --------------------------------------------------------------------------------------------
# 6. Clamped square plate under uniform load
# --------------------------------------------------------------------------------------------

_CLAMPED_PLATE_LITERATURE = 0.00126532


def _legendre_clamped_basis(n_even, x):
    """Even trial functions φ_i(x) = (1 − x²)² P_{2i}(x) on [−1, 1] (clamped: φ = φ' = 0),
    with first and second derivatives."""
    from numpy.polynomial import legendre as Leg
    bub = Leg.poly2leg([1.0, 0.0, -2.0, 0.0, 1.0])  # (1 − x²)² in the Legendre basis
    phi, d1, d2 = [], [], []
    for i in range(n_even):
        c = np.zeros(2 * i + 1)
        c[-1] = 1.0
        p = Leg.legmul(bub, c)
        phi.append(Leg.legval(x, p))
        d1.append(Leg.legval(x, Leg.legder(p)))
        d2.append(Leg.legval(x, Leg.legder(p, 2)))
    return np.array(phi), np.array(d1), np.array(d2)


def clamped_plate_centre_coefficient(n_even=14):
    """Centre deflection coefficient α of a clamped square plate under uniform load:
    w_c = α q a⁴ / D  (side a, flexural rigidity D).

    Literature: α = 0.00126 (Timoshenko & Woinowsky-Krieger, *Theory of Plates and Shells*,
    2nd ed., 1959, Table 35; more digits 0.00126532 from the series/collocation solutions,
    e.g. Taylor & Govindjee 2004, Int. J. Numer. Meth. Eng. 60, "Solution of clamped
    rectangular plate problems").

    Computed here independently by a Ritz (Galerkin) solution of D Δ²w = q on [−1, 1]²
    (a = 2) with the clamped, symmetric basis w = Σ c_ij φ_i(x) φ_j(y),
    φ_i = (1 − x²)² P_{2i}(x): minimise ½ ∫ D (Δw)² − ∫ q w (the Gaussian-curvature term
    integrates to zero under clamping), exact Gauss–Legendre quadrature. The basis is
    complete for the even-even smooth part and converges spectrally; n_even = 14 (196
    unknowns) gives α to ~1e-8, in agreement with 0.00126532. α = w(0, 0) / 16.
    """
    ng = 4 * n_even + 8
    xg, wg = np.polynomial.legendre.leggauss(ng)
    phi, _, d2 = _legendre_clamped_basis(n_even, xg)
    M0 = (phi * wg) @ phi.T       # ∫ φ_i φ_k
    M2 = (d2 * wg) @ d2.T          # ∫ φ_i'' φ_k''
    M02 = (phi * wg) @ d2.T        # ∫ φ_i φ_k''
    # (Δw)² with w = Σ c_ij φ_i(x) φ_j(y): K = M2⊗M0 + M0⊗M2 + M02ᵀ⊗M02 + M02⊗M02ᵀ
    K = np.kron(M2, M0) + np.kron(M0, M2) + np.kron(M02.T, M02) + np.kron(M02, M02.T)
    b1 = phi @ wg                  # ∫ φ_i
    f = np.kron(b1, b1)
    c = np.linalg.solve(K, f)      # D = q = 1
    phi0, _, _ = _legendre_clamped_basis(n_even, np.array([0.0]))
    p0 = phi0[:, 0]
    w0 = float(np.kron(p0, p0) @ c)
    return w0 / 16.0
