r"""D11 and D22 from cantilever tests: Peirce overhang lengths or measured profiles.

Both read the heavy elastica (:mod:`fenicsx_drape.fit.elastica`) with κ = ρ_A g L³ / D per
unit width (ρ_A the areal density [t/mm²], g [mm/s²], L the overhang [mm], D [N·mm]).
The warp direction gives D11 (warp along the strip), the weft D22.

- Peirce (41.5° chord): each overhang l gives D = ρ_A g c³ with the bending length
  c = l / κ*^{1/3}, κ* the exact κ of the elastica at the chord angle (≈ 8.004 at 41.5°).
  Several specimens of a direction: D the mean, the residual their relative standard
  deviation.
- Profile: points (x, z) of a hanging strip of overhang L, x from the clamp edge, z upward
  (≤ 0); κ minimises the sum of squared distances from the points to the elastica curve
  (a scan of log κ, then a bounded refinement), D = ρ_A g L³ / κ. The residual is the rms
  distance [mm].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from fenicsx_drape.fit.elastica import heavy_elastica, kappa_at_chord_angle

#: standard gravity [mm/s²]
GRAVITY = 9810.0
#: direction → scene key
STIFFNESS_KEY = {"warp": "D11", "weft": "D22"}
#: κ range of the profile fit (very stiff to very limp strips)
KAPPA_RANGE = (1e-2, 300.0)


@dataclass
class BendingFit:
    """The bending stiffness of one direction: ``D`` [N·mm], ``residual`` (Peirce: relative
    standard deviation of the specimens' D; profile: rms distance [mm]), ``specimens`` one
    dict per specimen (overhang, κ, D, and for Peirce the bending length c)."""

    direction: str
    method: str
    D: float
    residual: float
    specimens: list = field(default_factory=list)

    @property
    def key(self) -> str:
        return STIFFNESS_KEY[self.direction]


def check_areal_density(rho):
    if not (rho > 0.0 and math.isfinite(rho)):
        raise ValueError(f"areal density must be > 0, got {rho:g}")
    if rho > 1e-6:
        raise ValueError(f"areal density {rho:g} t/mm² is {rho * 1e9:g} kg/m²: units are t/mm² "
                         f"(divide kg/m² by 1e9)")


def fit_peirce(directions, overhangs, areal_density, gravity=GRAVITY, angle_deg=41.5) -> dict:
    """{direction: BendingFit} from overhangs l [mm] read at the chord angle ``angle_deg``."""
    check_areal_density(areal_density)
    kappa = kappa_at_chord_angle(angle_deg)
    q = areal_density * gravity
    out = {}
    for direction in sorted(set(directions)):
        ls = np.array([l for dd, l in zip(directions, overhangs) if dd == direction], dtype=float)
        c = ls / kappa ** (1.0 / 3.0)
        D = q * c ** 3
        spread = float(np.std(D, ddof=1) / np.mean(D)) if D.size > 1 else 0.0
        out[direction] = BendingFit(direction, "peirce", float(np.mean(D)), spread,
                                    [dict(overhang=float(li), kappa=kappa, bending_length=float(ci),
                                          D=float(Di)) for li, ci, Di in zip(ls, c, D)])
    return out


def distances_to_curve(px, pz, cx, cz) -> np.ndarray:
    """Distance of each point (px, pz) to the polyline (cx, cz)."""
    ax, az = cx[:-1], cz[:-1]
    ex, ez = np.diff(cx), np.diff(cz)
    len2 = ex * ex + ez * ez
    u = ((px[:, None] - ax) * ex + (pz[:, None] - az) * ez) / len2
    u = np.clip(u, 0.0, 1.0)
    dx = px[:, None] - (ax + u * ex)
    dz = pz[:, None] - (az + u * ez)
    return np.sqrt(np.min(dx * dx + dz * dz, axis=1))


def profile_kappa(x, z, L):
    """κ of the elastica of overhang L closest to the points (x, z) in least squares; returns
    (κ, rms distance [mm])."""
    def cost(logk):
        s = heavy_elastica(math.exp(logk), n=801)
        return float(np.mean(distances_to_curve(x, z, L * s.x, L * s.z) ** 2))
    lo, hi = math.log(KAPPA_RANGE[0]), math.log(KAPPA_RANGE[1])
    scan = np.linspace(lo, hi, 11)
    costs = [cost(v) for v in scan]
    i = int(np.argmin(costs))
    a, b = scan[max(i - 1, 0)], scan[min(i + 1, scan.size - 1)]
    res = optimize.minimize_scalar(cost, bounds=(a, b), method="bounded",
                                   options={"xatol": 1e-8})
    k = math.exp(res.x)
    if not KAPPA_RANGE[0] * 1.01 < k < KAPPA_RANGE[1] / 1.01:
        raise ValueError(f"the profile fits no elastica with κ in {KAPPA_RANGE} (best κ = "
                         f"{k:.3g}): check the units (mm) and that z is measured upward")
    return k, math.sqrt(res.fun)


def fit_profile(directions, overhangs, x, z, areal_density, gravity=GRAVITY) -> dict:
    """{direction: BendingFit} from measured profiles; rows with the same direction and
    overhang form one specimen. A direction's D is the mean over its specimens, its residual
    the rms distance over all its points."""
    check_areal_density(areal_density)
    q = areal_density * gravity
    directions = list(directions)
    overhangs, x, z = (np.asarray(a, dtype=float) for a in (overhangs, x, z))
    out = {}
    for direction in sorted(set(directions)):
        rows = np.array([dd == direction for dd in directions])
        specimens, sq, n = [], 0.0, 0
        for L in sorted(set(overhangs[rows])):
            sel = rows & (overhangs == L)
            if sel.sum() < 2:
                raise ValueError(f"{direction} specimen of overhang {L:g} mm: a profile needs "
                                 f">= 2 points, got {int(sel.sum())}")
            if np.max(np.hypot(x[sel], z[sel])) > L * (1 + 1e-6):
                raise ValueError(f"{direction} specimen of overhang {L:g} mm: a point lies "
                                 f"farther than the overhang from the clamp")
            if np.max(z[sel]) > 1e-3 * L:
                raise ValueError(f"{direction} specimen of overhang {L:g} mm: z must be "
                                 f"measured upward from the clamp (the strip hangs at z <= 0)")
            kappa, rms = profile_kappa(x[sel], z[sel], L)
            specimens.append(dict(overhang=float(L), kappa=kappa, D=q * L ** 3 / kappa,
                                  rms=rms, points=int(sel.sum())))
            sq += rms ** 2 * sel.sum()
            n += int(sel.sum())
        D = float(np.mean([s["D"] for s in specimens]))
        out[direction] = BendingFit(direction, "profile", D, math.sqrt(sq / n), specimens)
    return out


def toml_lines(fits: dict, source="") -> str:
    """``D11 = …`` / ``D22 = …`` with a comment on the method and residual of each."""
    lines = [f"# bending stiffness fitted to cantilever data{' ' + source if source else ''}"]
    for direction in ("warp", "weft"):
        if direction not in fits:
            continue
        f = fits[direction]
        how = (f"Peirce {len(f.specimens)} specimen(s), spread {100 * f.residual:.2f} %"
               if f.method == "peirce" else
               f"profile, {len(f.specimens)} specimen(s), rms distance {f.residual:.3g} mm")
        lines.append(f"{f.key} = {f.D:.6g}    # N·mm, {direction}: {how}")
    return "\n".join(lines) + "\n"
