r"""``fenicsx-drape fit bending``: D11 and D22 from cantilever tests.

References: tests/references.py's heavy elastica (scipy solve_bvp with continuation in κ),
independent of the fit's own elastica (shooting from the free end). Asserted:

- the fit's elastica equals the reference shape to 1e-9 and the tabulated tip deflections;
- κ* of the 41.5° chord equals the reference root (≈ 8.0042, not Peirce's 8);
- Peirce overhangs synthesised for known D11, D22 (the chord of the reference elastica at
  41.5°) give them back to 1e-8, and D = ρ_A g c³ with c = l/κ*^{1/3};
- measured profiles synthesised from the reference elastica give D back to 1e-5 (exact
  points) and to 3 % with 0.2 mm of measurement noise;
- the CLI writes the D11 / D22 lines, readable as TOML.
"""

import functools
import math
import tomllib

import numpy as np
import pytest

import references as ref
from fenicsx_drape.cli import main
from fenicsx_drape.fit.bending import fit_peirce, fit_profile
from fenicsx_drape.fit.elastica import heavy_elastica, kappa_at_chord_angle

RHO, G = 6.3e-10, 9810.0           # G1151: t/mm², mm/s²
D_TRUE = {"warp": 10.5, "weft": 4.3}


@functools.cache
def kappa_ref(angle=41.5):
    """The reference κ of the chord angle (solve_bvp and brentq: seconds, so once per angle)."""
    return ref.peirce_kappa(angle)


@pytest.mark.parametrize("kappa", [1.0, 8.0, 20.0])
def test_elastica_matches_reference(kappa):
    mine = heavy_elastica(kappa, n=201)
    theirs = ref.heavy_elastica(1.0, kappa, n=201)
    np.testing.assert_allclose(mine.x, theirs["x"], atol=1e-9)
    np.testing.assert_allclose(mine.z, theirs["z"], atol=1e-9)
    np.testing.assert_allclose(mine.theta, theirs["theta"], atol=1e-9)
    assert -mine.z[-1] == pytest.approx(ref.ELASTICA_TABLE[kappa], abs=1e-5)


def test_kappa_at_peirce_chord():
    k = kappa_at_chord_angle(41.5)
    assert k == pytest.approx(kappa_ref(41.5), rel=1e-8)
    assert k == pytest.approx(8.0042, abs=1e-4)


def peirce_overhang(D, angle=41.5):
    """Overhang whose reference elastica has its chord at ``angle``: l³ = κ* D / (ρ_A g)."""
    l = (kappa_ref(angle) * D / (RHO * G)) ** (1.0 / 3.0)
    assert ref.heavy_elastica(l, RHO * G / D)["chord_angle_deg"] == pytest.approx(angle, abs=1e-7)
    return l


def test_peirce_recovers_D11_D22():
    dirs = ["warp", "weft"]
    ls = [peirce_overhang(D_TRUE[d]) for d in dirs]
    fits = fit_peirce(dirs, ls, RHO, G)
    for d, l in zip(dirs, ls):
        assert fits[d].D == pytest.approx(D_TRUE[d], rel=1e-8)
        c = fits[d].specimens[0]["bending_length"]
        assert RHO * G * c ** 3 == pytest.approx(D_TRUE[d], rel=1e-8)
        # Peirce's c = l/2 alone would overestimate D by 8.0042/8
        assert RHO * G * (l / 2) ** 3 / D_TRUE[d] == pytest.approx(kappa_ref() / 8, rel=1e-8)
    assert fits["warp"].key == "D11" and fits["weft"].key == "D22"


def test_peirce_specimens_mean_and_spread():
    Ds = [10.0, 11.0, 10.5]
    fits = fit_peirce(["warp"] * 3, [peirce_overhang(D) for D in Ds], RHO, G)
    assert fits["warp"].D == pytest.approx(np.mean(Ds), rel=1e-8)
    assert fits["warp"].residual == pytest.approx(np.std(Ds, ddof=1) / np.mean(Ds), rel=1e-6)


def test_peirce_other_chord_angle():
    l = peirce_overhang(4.3, angle=30.0)
    assert fit_peirce(["weft"], [l], RHO, G, angle_deg=30.0)["weft"].D == pytest.approx(4.3, rel=1e-8)


def profile_points(D, L, n=25, noise=0.0, seed=0):
    h = ref.heavy_elastica(L, RHO * G / D, n=n + 1)
    rng = np.random.default_rng(seed)
    return h["x"][1:] + noise * rng.standard_normal(n), h["z"][1:] + noise * rng.standard_normal(n)


def profile_data(noise=0.0):
    rows = []
    for d, L in (("warp", 150.0), ("weft", 120.0)):
        x, z = profile_points(D_TRUE[d], L, noise=noise, seed=len(d))
        rows += [(d, L, a, b) for a, b in zip(x, z)]
    dirs, Ls, x, z = zip(*rows)
    return list(dirs), np.array(Ls), np.array(x), np.array(z)


def test_profile_recovers_D11_D22():
    fits = fit_profile(*profile_data(), RHO, G)
    for d in ("warp", "weft"):
        assert fits[d].D == pytest.approx(D_TRUE[d], rel=1e-5)
        assert fits[d].residual < 1e-3           # mm


def test_profile_with_noise():
    fits = fit_profile(*profile_data(noise=0.2), RHO, G)
    for d in ("warp", "weft"):
        assert fits[d].D == pytest.approx(D_TRUE[d], rel=0.03)
        assert 0.1 < fits[d].residual < 0.4       # the noise, 0.2 mm per coordinate


def test_profile_two_specimens_of_a_direction():
    dirs, Ls, xs, zs = [], [], [], []
    for L in (100.0, 150.0):
        x, z = profile_points(D_TRUE["warp"], L)
        dirs += ["warp"] * x.size
        Ls += [L] * x.size
        xs.append(x)
        zs.append(z)
    fits = fit_profile(dirs, Ls, np.concatenate(xs), np.concatenate(zs), RHO, G)
    assert len(fits["warp"].specimens) == 2
    for s in fits["warp"].specimens:
        assert s["D"] == pytest.approx(D_TRUE["warp"], rel=1e-5)
        assert s["kappa"] == pytest.approx(RHO * G * s["overhang"] ** 3 / D_TRUE["warp"], rel=1e-5)


def test_cli_peirce_and_profile(tmp_path):
    csv = tmp_path / "peirce.csv"
    csv.write_text("direction,overhang [mm]\n" + "".join(
        f"{d},{peirce_overhang(D_TRUE[d]):.9f}\n" for d in ("warp", "weft")))
    assert main(["fit", "bending", "--peirce", str(csv), "--areal-density", str(RHO),
                 "--quiet"]) == 0
    lines = tomllib.loads((tmp_path / "peirce_fit.toml").read_text())
    assert lines["D11"] == pytest.approx(10.5, rel=1e-5)
    assert lines["D22"] == pytest.approx(4.3, rel=1e-5)

    dirs, Ls, x, z = profile_data()
    prof = tmp_path / "profile.csv"
    prof.write_text("direction,overhang,x,z\n" + "".join(
        f"{d},{L:g},{a:.9f},{b:.9f}\n" for d, L, a, b in zip(dirs, Ls, x, z)))
    assert main(["fit", "bending", "--profile", str(prof), "--areal-density", str(RHO),
                 "--output", str(tmp_path / "out"), "--quiet"]) == 0
    lines = tomllib.loads((tmp_path / "out" / "profile_fit.toml").read_text())
    assert lines["D11"] == pytest.approx(10.5, rel=1e-5)
    assert lines["D22"] == pytest.approx(4.3, rel=1e-5)
    assert (tmp_path / "out" / "profile_fit.png").stat().st_size > 0
    assert math.isfinite(lines["D11"])
