"""Post-processing (fenicsx_drape/post/) against closed-form references on synthetic data.

No solver run: structured triangulations of known surfaces and fields, plus a hand-written
result directory in a run's layout (XDMF + HDF5 + results.json) for the reader, the PNGs and
the ``fenicsx-drape post`` command. Each check states its reference and tolerance.
"""

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from fenicsx_drape import cli
from fenicsx_drape.post import metrics, plots, reading, report


def grid(n, h, center=True):
    """(n+1)² nodes with step h and 2n² right triangles (each square cut along a diagonal)."""
    g = np.arange(n + 1) * h - (0.5 * n * h if center else 0.0)
    X, Y = np.meshgrid(g, g, indexing="xy")
    pts = np.column_stack([X.ravel(), Y.ravel()])
    k = np.arange(n * (n + 1)).reshape(n, n + 1)[:, :n].ravel()
    cells = np.concatenate([np.column_stack([k, k + 1, k + n + 2]), np.column_stack([k, k + n + 2, k + n + 1])])
    return pts, cells


def rotation(a=0.4, b=-0.7, c=1.1):
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    Rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Rx = np.array([[1, 0, 0], [0, cc, -sc], [0, sc, cc]])
    return Rz @ Ry @ Rx


def interior(pts2, margin):
    lo, hi = pts2.min(axis=0) + margin, pts2.max(axis=0) - margin
    return np.all((pts2 >= lo) & (pts2 <= hi), axis=1)


# --- wrinkle indicator ----------------------------------------------------------------------

def test_wrinkle_sphere_cap_is_smooth():
    # sphere R = 75 mm (the punch), nodes every 2.5 mm, fit radius ρ = 4 h = 10 mm: the quadratic
    # misses only the quartic term r⁴/(8R³), so |δ| ≤ ρ⁴/(8 R³) = 3.0e-3 mm everywhere (edges
    # included) and ≈ ρ⁴/(48 R³) = 4.9e-4 mm inside; the cap is tilted off the axes.
    R, h = 75.0, 2.5
    p2, cells = grid(40, h)
    z = np.sqrt(R**2 - (p2**2).sum(axis=1))
    x = np.column_stack([p2, z]) @ rotation().T
    w = metrics.wrinkle_indicator(x, cells)
    rho = w["radius"]
    assert rho == pytest.approx(4 * h, rel=0.05)     # nearest-node distance on the cap ≥ h
    assert w["max_amplitude"] < rho**4 / (8 * R**3)
    inside = interior(p2, rho)
    assert np.abs(w["deviation"][inside]).max() < 1.5 * rho**4 / (48 * R**3)


def test_wrinkle_pure_quadratic_is_zero():
    # z = q(x, y), curvatures ~1/100 mm⁻¹, saddle part included: a quadratic graph over the
    # local tangent plane is fitted exactly up to terms of order slope² × curvature; at the
    # centre of a flat-lying patch the deviation is < 1e-3 mm (vs wrinkles of 0.5 mm and up).
    p2, cells = grid(40, 2.5)
    x2, y2 = p2.T
    z = 0.004 * x2**2 - 0.006 * x2 * y2 + 0.002 * y2**2
    w = metrics.wrinkle_indicator(np.column_stack([p2, z]), cells)
    inside = interior(p2, w["radius"]) & (np.hypot(x2, y2) < 20.0)
    assert np.abs(w["deviation"][inside]).max() < 1e-3
    # an exactly planar sheet, rotated: zero to round-off
    w = metrics.wrinkle_indicator(np.column_stack([p2, 0 * z]) @ rotation().T, cells)
    assert w["max_amplitude"] < 1e-9


@pytest.mark.parametrize("lam_over_rho, gain", [(1.0, (0.9, 1.35)), (0.75, (0.9, 1.35))])
def test_wrinkle_short_sinusoid_reports_its_amplitude(lam_over_rho, gain):
    # flat sheet + A cos(2πx/λ), A = 1 mm, h = 2.5 mm, ρ = 4h = 10 mm. λ ≥ 3h (resolved by the
    # mesh, 4 nodes per wave at λ = ρ) and λ ≤ ρ: the fit over the window averages the wave
    # out, the indicator reports A within the gain of the filter (0.9–1.3, see the docstring;
    # the overshoot is the unweighted disc window). Sheet tilted off the axes.
    A, h = 1.0, 2.5
    rho = 4 * h
    lam = lam_over_rho * rho
    p2, cells = grid(48, h)
    z = A * np.cos(2 * np.pi * p2[:, 0] / lam)
    w = metrics.wrinkle_indicator(np.column_stack([p2, z]) @ rotation().T, cells, radius=rho)
    inside = interior(p2, rho)
    amp = np.abs(w["deviation"][inside]).max()
    assert gain[0] * A <= amp <= gain[1] * A
    # area above threshold A/2: |cos| > ½ on 2/3 of a continuous sheet; on the lattice (3–4
    # nodes per wave) more nodes sit near crests, so only the lower bound is stated
    assert w["area_above_threshold"] > 0.3 * w["area"]


def test_wrinkle_long_sinusoid_is_shape():
    # λ = 5ρ: the undulation is part of the smooth shape (gain < 0.05), documented length scale
    A, h = 1.0, 2.5
    rho = 4 * h
    p2, cells = grid(48, h)
    z = A * np.cos(2 * np.pi * p2[:, 0] / (5 * rho))
    w = metrics.wrinkle_indicator(np.column_stack([p2, z]), cells, radius=rho)
    assert np.abs(w["deviation"][interior(p2, rho)]).max() < 0.05 * A


def test_wrinkle_tool_reference():
    # sheet on a plane tool z = 0, pressed 0.05 mm into it, with a narrow lift-off bump of
    # 0.8 mm (σ = 2.5 mm, shorter than ρ = 10 mm); tool distance d = z. Far from the bump every
    # node is on the tool with δ = max(d, 0) = 0 (the compression is not a wrinkle); the crest
    # reports the closer of the two references, 0.3–0.75 mm.
    p2, cells = grid(40, 2.5)
    r2 = (p2**2).sum(axis=1)
    z = 0.8 * np.exp(-r2 / (2 * 2.5**2)) - 0.05
    x = np.column_stack([p2, z])
    w = metrics.wrinkle_indicator(x, cells, tool_distance=lambda q: q[:, 2])
    far = r2 > 30.0**2
    assert np.all(w["on_tool"][far]) and np.abs(w["deviation"][far]).max() == 0.0
    assert 0.3 < w["max_amplitude"] <= 0.75 + 1e-9
    assert np.hypot(*w["max_position"][:2]) < 3.0
    plain = metrics.wrinkle_indicator(x, cells)
    assert w["max_amplitude"] <= plain["max_amplitude"] + 1e-12


# --- draw-in ------------------------------------------------------------------------------

@pytest.mark.parametrize("n_waves, lift", [(12, 0.0), (20, 1.5)])
def test_flange_waves_of_a_cosine_flange(n_waves, lift):
    """w = lift + a(1 + cos nθ) on a polar grid: amplitude a, n crests, mean lift + a; a
    uniformly lifted flange (a = 0) has no waves."""
    r, th = np.meshgrid(np.linspace(90.0, 150.0, 61), np.linspace(-np.pi, np.pi, 721)[:-1])
    x = np.column_stack([r.ravel() * np.cos(th.ravel()), r.ravel() * np.sin(th.ravel()),
                         np.zeros(r.size)])
    a = 0.8
    w = lift + a * (1.0 + np.cos(n_waves * th.ravel() + 0.3))
    out = metrics.flange_waves(x, w, [100.0, 120.0], width=2.0, n_bins=144)
    for ring in out["rings"]:
        assert ring["crests"] == n_waves
        # sector means of a cosine: a·sinc(n/N) at a crest centred in its sector, down to
        # a·sinc(n/N)·cos(πn/N) when the crest sits on a sector edge (1 %: 5 samples per sector)
        top = a * np.sinc(n_waves / 144)
        assert 0.99 * top * np.cos(np.pi * n_waves / 144) <= ring["amplitude"] <= 1.01 * top
        assert ring["mean"] == pytest.approx(lift + a, abs=0.01 * a)
    flat = metrics.flange_waves(x, np.full(r.size, lift), [100.0, 120.0], width=2.0)
    assert flat["max_amplitude"] == pytest.approx(0.0, abs=1e-12) and flat["max_crests"] == 0


@pytest.mark.parametrize("s", [0.9, 0.97])
def test_draw_in_uniform_shrink(s):
    # x = c + s (X − c): draw-in (1 − s)|P − c| at every point: 150(1 − s) at the edge middles,
    # 150√2 (1 − s) at the corners, no tangential slip; exact (linear along the boundary).
    p2, cells = grid(30, 10.0)
    X = np.column_stack([p2, np.zeros(len(p2))])
    u = np.zeros_like(X)
    u[:, :2] = (s - 1.0) * p2
    u[:, 2] = -20.0                                  # vertical motion does not count
    d = metrics.draw_in(X, u, cells, center=(0.0, 0.0))
    for name, v in d["points"].items():
        ref = 150.0 * (1 - s) * (math.sqrt(2) if name.startswith("corner") else 1.0)
        assert v["draw_in"] == pytest.approx(ref, rel=1e-12), name
        assert abs(v["tangential"]) < 1e-9
    assert len(d["points"]) == 8
    assert np.allclose(d["outline_final"], s * d["outline_reference"])


def test_boundary_loop_of_p2_cells():
    # 6-node triangles (mid-side nodes appended): the boundary loop of a 2 × 2 square is the
    # 8 outer nodes plus 8 mid-side nodes
    p2, cells = grid(2, 1.0)
    edges = {}
    pts = list(map(tuple, p2))
    c6 = []
    for c in cells:
        mids = []
        for a, b in ((c[1], c[2]), (c[0], c[2]), (c[0], c[1])):
            key = tuple(sorted((a, b)))
            if key not in edges:
                edges[key] = len(pts)
                pts.append(tuple(0.5 * (p2[a] + p2[b])))
            mids.append(edges[key])
        c6.append([*c, *mids])
    c6 = np.array(c6)
    loop = metrics.boundary_loop(c6)
    assert len(loop) == 16
    tri, parent = metrics.linear_triangles(c6)
    assert tri.shape == (4 * len(cells), 3) and np.all(np.bincount(parent) == 4)
    P = np.array(pts)
    assert metrics.nodal_areas(np.column_stack([P, 0 * P[:, 0]]), c6).sum() == pytest.approx(4.0)


# --- meridians ------------------------------------------------------------------------------

def test_meridian_sampling_closed_form():
    # current configuration: the reference grid rotated by 20° and scaled 0.8 in the plane,
    # lifted onto the paraboloid z = r²/(2k); a nodal field f = 3 + 0.2 x − 0.1 y (current
    # coordinates) is linear, so sampling is exact; the arc length along the ray is
    # s(r) = (r/2)√(1 + (r/k)²) + (k/2) asinh(r/k) (up to the piecewise-linear z, O(h²/k)).
    k = 60.0
    p2, cells = grid(40, 5.0)
    c, sn = math.cos(math.radians(20)), math.sin(math.radians(20))
    q = 0.8 * p2 @ np.array([[c, -sn], [sn, c]]).T
    x = np.column_stack([q, (q**2).sum(axis=1) / (2 * k)])
    f = 3 + 0.2 * x[:, 0] - 0.1 * x[:, 1]
    for phi in (0.0, 45.0):
        m = metrics.sample_ray(x, cells, f, phi, r_max=70.0, n=141)
        r = m["r"]
        assert r[-1] == pytest.approx(70.0)        # the ray stays inside the ply
        e = np.array([math.cos(math.radians(phi)), math.sin(math.radians(phi))])
        assert np.allclose(m["value"], 3 + r * (0.2 * e[0] - 0.1 * e[1]), atol=1e-9)
        assert np.allclose(m["z"], r**2 / (2 * k), atol=5.0**2 / (4 * k))
        s_ref = 0.5 * r * np.sqrt(1 + (r / k) ** 2) + 0.5 * k * np.arcsinh(r / k)
        assert np.allclose(m["s"], s_ref, rtol=2e-3, atol=1e-9)
    # a cell field (DG0): the value of the containing cell, within |∇f| × cell size
    tri = x[cells][:, :, :2].mean(axis=1)
    fc = 3 + 0.2 * tri[:, 0] - 0.1 * tri[:, 1]
    m = metrics.sample_ray(x, cells, fc, 0.0, r_max=70.0)
    assert np.allclose(m["value"], 3 + 0.2 * m["r"], atol=0.23 * 4.0)
    # beyond the ply the ray is cut
    m = metrics.sample_ray(x, cells, f, 0.0, r_max=400.0)
    edge = 0.8 * 100 / math.cos(math.radians(20))      # the rotated square's side on the x axis
    assert edge - 2.0 < m["r"][-1] <= edge


# --- files: PNGs, result directory, CLI -----------------------------------------------------

def synthetic_ply(name, s=0.9, n=12, h=25.0):
    p2, cells = grid(n, h)
    X = np.column_stack([p2, np.zeros(len(p2))])
    u = np.zeros_like(X)
    u[:, :2] = (s - 1) * p2
    u[:, 2] = -10.0 * np.exp(-(p2**2).sum(axis=1) / 80.0**2)
    cen = p2[cells].mean(axis=1)
    gamma = 30.0 * np.sin(2 * np.arctan2(cen[:, 1], cen[:, 0])) * np.hypot(*cen.T) / 150.0
    return {"name": name, "X": X, "u": u, "x": X + u, "cells": cells, "cell": {"shear_angle": gamma},
            "node": {"displacement": u}, "time": 1.0, "thickness": 1.0}


def is_png(path):
    return Path(path).is_file() and Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_png_writers(tmp_path):
    plies = [synthetic_ply("a"), synthetic_ply("b", 0.95)]
    assert is_png(plots.plot_shear_maps(plies, tmp_path / "shear.png"))
    d = [metrics.draw_in(p["X"], p["u"], p["cells"]) for p in plies]
    assert is_png(plots.plot_draw_in(plies, d, tmp_path / "draw_in.png"))
    w = [metrics.wrinkle_indicator(p["x"], p["cells"]) for p in plies]
    assert is_png(plots.plot_wrinkles(plies, w, tmp_path / "wrinkles.png"))
    results = {"scene": "t", "tool_forces": {"punch": {"displacement": [[0, 0, -z] for z in range(5)],
                                                       "force": [[0, 0, 10.0 * z] for z in range(5)]}}}
    assert is_png(plots.plot_punch_force(results, tmp_path / "punch.png"))
    mer = {p["name"]: {f"{a:g}": metrics.sample_ray(p["x"], p["cells"], p["cell"]["shear_angle"], a)
                       for a in metrics.MERIDIAN_ANGLES} for p in plies}
    assert is_png(plots.plot_meridians(mer, tmp_path / "meridians.png"))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        plots.plot_shear_maps(plies, tmp_path / "missing" / "shear.png")
    with pytest.raises(reading.ResultError, match="tool_forces"):
        plots.plot_punch_force({}, tmp_path / "none.png")


def write_result(directory, plies, results_extra=None):
    """A result directory in a run's layout: ply XDMF (mesh XY, temporal collections of
    displacement (Node) and shear_angle (Cell)) + HDF5, and results.json."""
    directory.mkdir(parents=True, exist_ok=True)
    times = [0.0, 1.0]
    for p in plies:
        with h5py.File(directory / f"{p['name']}.h5", "w") as f:
            f["Mesh/mesh/geometry"] = p["X"][:, :2]
            f["Mesh/mesh/topology"] = p["cells"]
            for t in times:
                f[f"Function/displacement/{t:g}".replace(".", "_")] = p["u"] * t
                f[f"Function/shear_angle/{t:g}".replace(".", "_")] = p["cell"]["shear_angle"][:, None] * t
        grids = []
        for field, center, dim in (("displacement", "Node", f"{len(p['X'])} 3"),
                                   ("shear_angle", "Cell", f"{len(p['cells'])} 1")):
            steps = "".join(
                f'<Grid Name="{field}" GridType="Uniform"><Time Value="{t:g}" />'
                f'<Attribute Name="{field}" AttributeType="Vector" Center="{center}">'
                f'<DataItem Dimensions="{dim}" Format="HDF">{p["name"]}.h5:/Function/{field}/'
                f'{f"{t:g}".replace(".", "_")}</DataItem></Attribute></Grid>' for t in times)
            grids.append(f'<Grid Name="{field}" GridType="Collection" CollectionType="Temporal">{steps}</Grid>')
        (directory / f"{p['name']}.xdmf").write_text(
            '<?xml version="1.0"?><Xdmf Version="3.0"><Domain><Grid Name="mesh" GridType="Uniform">'
            f'<Topology TopologyType="Triangle" NumberOfElements="{len(p["cells"])}" NodesPerElement="3">'
            f'<DataItem Format="HDF">{p["name"]}.h5:/Mesh/mesh/topology</DataItem></Topology>'
            f'<Geometry GeometryType="XY"><DataItem Format="HDF">{p["name"]}.h5:/Mesh/mesh/geometry</DataItem>'
            f'</Geometry></Grid>{"".join(grids)}</Domain></Xdmf>')
    results = {"scene": "synthetic", "outputs": [f"{p['name']}.xdmf" for p in plies],
               "energies": {"external": 1.0, "internal": 1.0, "kinetic": 0.0, "friction": 0.0,
                            "damping": 0.0, "balance_error": 0.0},
               "tool_forces": {"punch": {"time": times, "displacement": [[0, 0, 0], [0, 0, -10.0]],
                                         "force": [[0, 0, 0], [0, 0, 50.0]]}}}
    results.update(results_extra or {})
    (directory / "results.json").write_text(json.dumps(results))
    return directory


def test_result_directory_and_cli(tmp_path, capsys):
    plies = [synthetic_ply("ply0"), synthetic_ply("ply1", 0.95)]
    d = write_result(tmp_path / "res", plies)
    res = reading.load_result(d)
    assert [p["name"] for p in res["plies"]] == ["ply0", "ply1"] and res["plies"][0]["time"] == 1.0
    assert np.allclose(res["plies"][0]["x"], plies[0]["x"])
    assert np.allclose(res["plies"][1]["cell"]["shear_angle"], plies[1]["cell"]["shear_angle"])
    assert cli.main(["post", str(d), "-q"]) == 0
    out = d / "post"
    for name in ("shear_maps.png", "draw_in.png", "punch_force.png", "meridians.png", "wrinkles.png"):
        assert is_png(out / name), name
    summary = json.loads((out / "postprocess.json").read_text())
    assert summary["plies"]["ply0"]["draw_in_mm"]["mid_N"]["draw_in"] == pytest.approx(15.0)
    assert summary["plies"]["ply1"]["draw_in_mm"]["corner_SW"]["draw_in"] == pytest.approx(7.5 * math.sqrt(2))
    assert summary["punch"]["max_force_N"] == 50.0
    assert summary["plies"]["ply0"]["shear_angle_deg"]["max_abs"] == pytest.approx(
        np.abs(plies[0]["cell"]["shear_angle"]).max())
    assert set(summary["meridians"]["ply0"]) == {"0", "45"}
    assert not list(out.glob(".*.tmp"))


def test_cli_post_missing_or_partial(tmp_path, capsys):
    assert cli.main(["post", str(tmp_path / "nothing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "partial" / ".partial-123").mkdir(parents=True)
    assert cli.main(["post", str(tmp_path / "partial")]) == 2
    err = capsys.readouterr().err
    assert "no results.json" in err and ".partial-123" in err
    d = write_result(tmp_path / "res", [synthetic_ply("ply0")])
    (d / "ply0.h5").unlink()
    assert cli.main(["post", str(d)]) == 2
    assert "ply0.h5 is missing" in capsys.readouterr().err
    (d / "ply0.xdmf").unlink()
    assert cli.main(["post", str(d)]) == 2
    assert "ply0.xdmf listed in results.json is missing" in capsys.readouterr().err
    (d / "results.json").write_text("{not json")
    assert cli.main(["post", str(d)]) == 2
    assert "malformed" in capsys.readouterr().err


def test_hemisphere_demo_post_only(tmp_path):
    # demos/hemisphere.py --post-only on an existing result: no run, plots + summary, table
    import subprocess
    import sys
    d = write_result(tmp_path / "res", [synthetic_ply("ply0"), synthetic_ply("ply1", 0.95)])
    demo = Path(__file__).resolve().parents[1] / "demos" / "hemisphere.py"
    p = subprocess.run([sys.executable, str(demo), "--post-only", str(d), "--post-dir", str(tmp_path / "p")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "ply1" in p.stdout and is_png(tmp_path / "p" / "shear_maps.png")
    assert json.loads((tmp_path / "p" / "postprocess.json").read_text())["plies"]["ply1"]["draw_in_mm"]["mid_E"]["draw_in"] == pytest.approx(7.5)


def test_run_checks():
    # the hemisphere runs' quality targets, read from results.json keys
    r = {"energies": {"balance_error": -0.011},
         "contact": {"kinetic_internal_ratio_max": 0.01, "max_penetration": 0.05,
                     "max_penetration_tool": 0.05, "max_penetration_ply": 0.01},
         "history": {"time": [0.1, 0.15, 0.3, 0.4], "energies": [
             {"kinetic": 1.0, "internal": 0.0}, {"kinetic": 1.0, "internal": 1.0},
             {"kinetic": 1.0, "internal": 10.0}, {"kinetic": 0.1, "internal": 10.0}]}}
    c = report.run_checks(r, thickness=1.3)
    assert not c["energy_balance_error"]["ok"] and c["kinetic_over_internal_max"]["ok"]
    assert c["penetration_over_thickness"]["value"] == pytest.approx(0.05 / 1.3)
    k = c["kinetic_over_internal_history"]
    assert (k["value"], k["at_time"], k["final"], k["ok"]) == (0.1, 0.3, 0.01, False)


def test_mirror_symmetry():
    # γ = k x y is reversed by the mirrors about both axes (a symmetric forming of a 0/90 ply):
    # e_sym only carries the nodal averaging of the one-diagonal lattice, O(k h²); a uniform
    # γ₀ (a shear mode that breaks the symmetry) gives e_sym = 2 γ₀ exactly
    p2, cells = grid(30, 10.0)
    x = np.column_stack([p2, np.zeros(len(p2))])
    cen = p2[cells].mean(axis=1)
    k = 30.0 / 150.0**2
    for axis in (0.0, 90.0):
        s = metrics.mirror_symmetry(x, cells, k * cen[:, 0] * cen[:, 1], axis, r_max=100.0)
        assert s["nodes"] > 250 and s["max"] < 2 * k * 10.0**2
        s = metrics.mirror_symmetry(x, cells, np.full(len(cells), 3.0), axis, r_max=100.0)
        assert s["max"] == pytest.approx(6.0) and s["mean"] == pytest.approx(6.0)
