r"""C12(|γ|) from bias-extension or picture-frame test data by the energy method.

The shear law of docs/method.md §3 under pure shear with inextensible yarns gives the shear
torque per reference area (the work conjugate of γ)

    T(γ) = cos γ ∫₀^γ C12(|g|) dg,                                          (1)

linear in the parameters of C12 (:mod:`fenicsx_drape.fit.c12basis`): T(γ) = cos γ I(γ)·c with
I(γ) the row of basis integrals. Every test force below is therefore Φ(x)·c, and C12 follows
from a linear least-squares fit of the measured forces, min_c |Φ c − F|².

**Bias extension** (three-zone kinematics, Cao et al., Composites A 39 (2008) 1037; Harrison
et al.). An H×W specimen with yarns at ±45°, L₀ = H − W, pulled by d:

    γ_A = π/2 − 2 acos((L₀ + d)/(√2 L₀)),   dγ_A/dd = 2 / (√2 L₀ √(1 − u²)),  u = (L₀ + d)/(√2 L₀),

zone A (area A_A = (2HW − 3W²)/2) shears by γ_A, zone B (area A_B = W²) by γ_A/2, zone C not
at all. The stored energy is E(d) = A_A W(γ_A) + A_B W(γ_A/2) with W' = T, so F = dE/dd:

    F = [A_A T(γ_A) + ½ A_B T(γ_A/2)] dγ_A/dd
      = dγ_A/dd [A_A cos γ_A I(γ_A) + ½ A_B cos(γ_A/2) I(γ_A/2)] · c  =  Φ_BE(d) · c.   (2)

**Picture frame** (pin-jointed square frame of side L, the fabric an L×L square, pulled by d
along a diagonal): cos θ = (√2 L + d)/(2L), γ = π/2 − 2θ, so dd = L sin θ dγ. The energy
L² W(γ) gives F dd = L² T(γ) dγ, F = L T(γ)/sin θ, and the normalised shear force

    F_s = F / (2 cos θ) = L T(γ) / sin 2θ = L T(γ) / cos γ = L ∫₀^γ C12 = L I(γ) · c.   (3)

The scene requires C12 > 0 for |γ| ≤ 60°; when the unconstrained fit breaks that (an
extrapolated polynomial), the fit is redone with C12 ≥ 10⁻³ max C12 on [0, 60°] (SLSQP; a
table: bounds on its values), and :attr:`ShearFit.constrained` says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from fenicsx_drape.fit.c12basis import C12Basis

#: |γ| range on which the scene checks C12 > 0 (docs/scene-format.md)
POSITIVE_RANGE = math.pi / 3
#: shear angle up to which the three-zone kinematics follow experiments (≈ 30–35°)
THREE_ZONE_LIMIT_DEG = 35.0


def shear_torque(gamma, basis: C12Basis, params) -> np.ndarray:
    """T(γ) = cos γ ∫₀^γ C12, equation (1) [N/mm]."""
    g = np.atleast_1d(np.asarray(gamma, dtype=float))
    return np.cos(g) * (basis.integrals(g) @ np.asarray(params, dtype=float))


@dataclass
class BiasExtension:
    """Three-zone kinematics of an H×W bias-extension specimen (mm), yarns at ±45°."""

    H: float
    W: float
    name = "bias extension"
    x_label = "clamp displacement d [mm]"
    y_label = "force F [N]"

    def __post_init__(self):
        if not (self.H > 0.0 and self.W > 0.0):
            raise ValueError(f"specimen length and width must be > 0, got {self.H:g}, {self.W:g}")
        if self.H < 2.0 * self.W:
            raise ValueError(f"the three-zone kinematics need length >= 2 × width, got "
                             f"{self.H:g} × {self.W:g} mm")

    @property
    def L0(self) -> float:
        return self.H - self.W

    @property
    def areas(self):
        """(A_A, A_B) = ((2HW − 3W²)/2, W²) [mm²]."""
        return (2.0 * self.H * self.W - 3.0 * self.W ** 2) / 2.0, self.W ** 2

    @property
    def max_displacement(self) -> float:
        """d at which γ_A reaches 90° (the kinematics end there): (√2 − 1) L₀."""
        return (math.sqrt(2.0) - 1.0) * self.L0

    def gamma(self, d) -> np.ndarray:
        """γ_A(d) [rad]."""
        u = (self.L0 + np.asarray(d, dtype=float)) / (math.sqrt(2.0) * self.L0)
        return np.pi / 2 - 2.0 * np.arccos(u)

    def dgamma(self, d) -> np.ndarray:
        """dγ_A/dd [rad/mm]."""
        u = (self.L0 + np.asarray(d, dtype=float)) / (math.sqrt(2.0) * self.L0)
        return 2.0 / (math.sqrt(2.0) * self.L0 * np.sqrt(1.0 - u * u))

    def design(self, d, basis: C12Basis) -> np.ndarray:
        """Φ_BE(d) of equation (2): F = Φ_BE(d) @ params."""
        gA = np.atleast_1d(self.gamma(d))
        A_A, A_B = self.areas
        return np.atleast_1d(self.dgamma(d))[:, None] * (
            A_A * np.cos(gA)[:, None] * basis.integrals(gA)
            + 0.5 * A_B * np.cos(gA / 2)[:, None] * basis.integrals(gA / 2))

    def check(self, d):
        """Displacements must lie in [0, (√2 − 1) L₀)."""
        d = np.asarray(d, dtype=float)
        if np.any(d < 0.0) or np.any(d >= self.max_displacement):
            bad = d[(d < 0.0) | (d >= self.max_displacement)][0]
            raise ValueError(f"displacement {bad:g} mm outside [0, {self.max_displacement:.4g}) "
                             f"mm, the range of the three-zone kinematics of a "
                             f"{self.H:g} × {self.W:g} mm specimen")


@dataclass
class PictureFrame:
    """Picture frame of side L (mm), the fabric the L×L square inside it."""

    L: float
    name = "picture frame"
    x_label = "frame shear angle γ [°]"
    y_label = "normalised shear force F_s [N]"

    def __post_init__(self):
        if not self.L > 0.0:
            raise ValueError(f"frame side must be > 0, got {self.L:g}")

    def angles(self, d):
        """(θ, γ) with cos θ = (√2 L + d)/(2L), γ = π/2 − 2θ [rad]."""
        c = (math.sqrt(2.0) * self.L + np.asarray(d, dtype=float)) / (2.0 * self.L)
        if np.any(np.abs(c) >= 1.0):
            raise ValueError(f"displacement beyond the frame's range (cos θ >= 1) for side "
                             f"{self.L:g} mm")
        theta = np.arccos(c)
        return theta, np.pi / 2 - 2.0 * theta

    def shear_force(self, d, force):
        """(γ, F_s) from the diagonal displacement d and the frame force F: F_s = F/(2 cos θ)."""
        theta, gamma = self.angles(d)
        return gamma, np.asarray(force, dtype=float) / (2.0 * np.cos(theta))

    def design(self, gamma, basis: C12Basis) -> np.ndarray:
        """Φ_PF(γ) = L I(γ) of equation (3): F_s = Φ_PF(γ) @ params."""
        return self.L * basis.integrals(gamma)


@dataclass
class ShearFit:
    """A fitted C12: ``x`` the abscissa of the data (d [mm] for bias extension, γ [rad] for
    the picture frame), ``y`` the measured and ``y_fit`` the fitted force [N], ``gamma`` the
    shear angle of each data point (zone A, or the frame's) [rad]."""

    test: object
    basis: C12Basis
    params: np.ndarray
    x: np.ndarray
    y: np.ndarray
    y_fit: np.ndarray
    gamma: np.ndarray
    constrained: bool = False

    @property
    def rms(self) -> float:
        """Root-mean-square residual of the force [N]."""
        return float(np.sqrt(np.mean((self.y - self.y_fit) ** 2)))

    @property
    def relative_rms(self) -> float:
        """rms / max |F| of the data."""
        return self.rms / float(np.max(np.abs(self.y)))

    @property
    def max_error(self) -> float:
        return float(np.max(np.abs(self.y - self.y_fit)))

    def c12(self, gamma) -> np.ndarray:
        """The fitted C12(|γ|) [N/mm]."""
        return self.basis.values(gamma) @ self.params

    def predict(self, x) -> np.ndarray:
        """The fitted force at abscissae ``x`` (as :attr:`x`)."""
        return self.test.design(x, self.basis) @ self.params

    def toml_lines(self, source="") -> str:
        """The ``[material]`` line of the fit with a comment on its origin and residual."""
        gmax = math.degrees(float(np.max(np.abs(self.gamma))))
        head = f"# C12 fitted to {self.test.name} data{' ' + source if source else ''}"
        note = (f"# shear 0 to {gmax:.1f}°, {self.y.size} points, rms residual "
                f"{self.rms:.4g} N ({100 * self.relative_rms:.2f} % of the largest force)")
        if self.constrained:
            note += "\n# fit constrained to C12 > 0 for |γ| <= 60°"
        return f"{head}\n{note}\nC12 = {self.basis.toml_value(self.params)}\n"


def fit_c12(design, y, basis: C12Basis):
    """Least squares min |design @ c − y|², with C12 > 0 on [0, 60°] enforced when the plain
    fit breaks it. Returns (params, constrained)."""
    if design.shape[0] < basis.size:
        raise ValueError(f"{design.shape[0]} data point(s) for {basis.size} parameters of C12")
    scale = np.linalg.norm(design, axis=0)
    if np.any(scale == 0.0):
        raise ValueError("the data do not determine every C12 parameter (a basis function "
                         "has no effect at the measured shear angles)")
    A = design / scale
    z, *_ = np.linalg.lstsq(A, y, rcond=None)
    params = z / scale
    grid = np.linspace(0.0, POSITIVE_RANGE, 601)
    V = basis.values(grid)
    if np.min(V @ params) > 0.0:
        return params, False
    floor = 1e-3 * max(float(np.max(V @ params)), 1e-12)
    if basis.kind == "table":
        sol = optimize.lsq_linear(A, y, bounds=(floor * scale, np.inf), method="bvls")
        return sol.x / scale, True
    Vs = basis.values(np.linspace(0.0, POSITIVE_RANGE, 121)) / scale
    res = optimize.minimize(lambda c: 0.5 * np.sum((A @ c - y) ** 2), z, method="SLSQP",
                            jac=lambda c: A.T @ (A @ c - y),
                            constraints=[{"type": "ineq", "fun": lambda c: Vs @ c - floor,
                                          "jac": lambda c: Vs}],
                            options={"maxiter": 500, "ftol": 1e-14})
    if not res.success:
        raise ValueError(f"the fit with C12 > 0 on [0, 60°] failed: {res.message}; try a "
                         f"lower degree or a table")
    return res.x / scale, True


def default_table_nodes(gamma_max, n_nodes) -> np.ndarray:
    """``n_nodes`` equally spaced table nodes from 0 to the largest measured shear."""
    if n_nodes < 2:
        raise ValueError(f"a C12 table needs >= 2 nodes, got {n_nodes}")
    return np.linspace(0.0, float(gamma_max), n_nodes)


def fit_bias_extension(d, force, H, W, basis: C12Basis, max_shear_deg=None) -> ShearFit:
    """C12 from a bias-extension curve (d [mm], F [N]) of an H×W specimen, equation (2).
    ``max_shear_deg``: only the points with γ_A up to this angle."""
    test = BiasExtension(float(H), float(W))
    d, force = np.asarray(d, dtype=float), np.asarray(force, dtype=float)
    test.check(d)
    gamma = test.gamma(d)
    keep = _window(gamma, max_shear_deg)
    d, force, gamma = d[keep], force[keep], gamma[keep]
    M = test.design(d, basis)
    params, constrained = fit_c12(M, force, basis)
    return ShearFit(test, basis, params, d, force, M @ params, gamma, constrained)


def fit_picture_frame(gamma, shear_force, L, basis: C12Basis, max_shear_deg=None) -> ShearFit:
    """C12 from picture-frame data (γ [rad], F_s [N]) of a frame of side L, equation (3)."""
    test = PictureFrame(float(L))
    gamma, shear_force = np.asarray(gamma, dtype=float), np.asarray(shear_force, dtype=float)
    if np.any(gamma < 0.0) or np.any(gamma >= np.pi / 2):
        raise ValueError("picture-frame shear angles must lie in [0, 90°)")
    keep = _window(gamma, max_shear_deg)
    gamma, shear_force = gamma[keep], shear_force[keep]
    M = test.design(gamma, basis)
    params, constrained = fit_c12(M, shear_force, basis)
    return ShearFit(test, basis, params, gamma, shear_force, M @ params, gamma, constrained)


def _window(gamma, max_shear_deg):
    if max_shear_deg is None:
        return np.ones(gamma.shape, dtype=bool)
    keep = gamma <= math.radians(max_shear_deg)
    if not keep.any():
        raise ValueError(f"no data point with a shear angle <= {max_shear_deg:g}°")
    return keep
