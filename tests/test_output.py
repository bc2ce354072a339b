"""Results of a run (fenicsx_drape/output.py, run.py, cli.py): results.json, XDMF/HDF5, progress.

One tiny bias-extension run (~430 steps, 2 frames, 0.05 mm pull) is shared by the module; the
checks read its results.json (every key of docs/scene-format.md), its XDMF (XML, time steps, fields) and
the HDF5 arrays behind it (h5py; meshio too if it is installed).
"""

import contextlib
import io
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest
from mpi4py import MPI
from scipy.integrate import trapezoid

from fenicsx_drape import cli

REPO = Path(__file__).resolve().parents[1]
BIAS = REPO / "demos" / "bias_extension.toml"
END_TIME = 2e-4
PULL = 0.05                     # mm: small enough for a 2e-4 s ramp to stay well-behaved
FRAMES = 2
TINY = ["--set", f"solver.end_time={END_TIME}", "--set", f"clamp.moving.displacement=[{PULL}, 0, 0]"]
FIELDS = ("displacement", "shear_angle", "warp_direction", "weft_direction", "N")


def run_cli(args):
    """cli.main in-process; returns (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def bias_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bias") / "out"
    rc, stdout, stderr = run_cli(["run", BIAS, "-o", out, *TINY, "--set", f"output.frames={FRAMES}",
                                  "--set", "solver.progress_interval=1e-9"])
    assert rc == 0, stderr
    return {"dir": out, "stdout": stdout, "results": json.loads((out / "results.json").read_text())}


# --- results.json ----------------------------------------------------------------------------

def finite(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def vec3(v):
    return isinstance(v, list) and len(v) == 3 and all(finite(c) for c in v)


def test_results_json_keys(bias_run):
    r = bias_run["results"]
    for key in ("scene", "dolfinx", "ranks", "steps", "time_step", "wall_time_s", "probes",
                "reactions", "energies", "history", "performance"):
        assert key in r, key
    assert r["scene"] == "bias_extension"
    assert isinstance(r["dolfinx"], str) and r["dolfinx"][0].isdigit()
    assert r["ranks"] == MPI.COMM_WORLD.size
    assert isinstance(r["steps"], int) and r["steps"] > 100
    assert finite(r["time_step"]) and r["time_step"] > 0
    assert r["steps"] * r["time_step"] == pytest.approx(END_TIME, rel=1e-9)
    assert finite(r["wall_time_s"]) and r["wall_time_s"] > 0

    assert set(r["probes"]) == {"centre", "zone_B"}
    reference = {"centre": [75.0, 25.0, 0.0], "zone_B": [37.5, 25.0, 0.0]}
    for name, p in r["probes"].items():
        assert {"shear_angle_deg", "position", "displacement"} <= set(p)
        assert finite(p["shear_angle_deg"]) and vec3(p["position"]) and vec3(p["displacement"])
        X = np.subtract(p["position"], p["displacement"])
        assert X == pytest.approx(reference[name], abs=1e-9)

    assert set(r["reactions"]) == {"fixed", "moving"}
    assert all(vec3(v) for v in r["reactions"].values())

    e = r["energies"]
    assert set(e) >= {"external", "internal", "kinetic", "damping", "friction", "balance_error"}
    assert all(finite(v) for v in e.values())
    assert e["external"] > 0 and e["kinetic"] >= 0
    assert abs(e["balance_error"]) < 1e-6

    h = r["history"]
    assert {"time", "reactions", "probes"} <= set(h)
    n = len(h["time"])
    assert n > 10 and h["time"] == sorted(h["time"])
    assert h["time"][-1] == pytest.approx(END_TIME, rel=1e-9)
    assert set(h["reactions"]) == {"fixed", "moving"}
    assert all(len(v) == n and all(vec3(f) for f in v) for v in h["reactions"].values())
    assert set(h["probes"]) == {"centre", "zone_B"}
    for v in h["probes"].values():
        assert len(v) == n and {"shear_angle_deg", "position", "displacement"} <= set(v[-1])
    assert h["reactions"]["moving"][-1] == r["reactions"]["moving"]

    perf = r["performance"]
    assert {"ns_per_element_step", "elements", "breakdown_ns"} <= set(perf)
    assert finite(perf["ns_per_element_step"]) and perf["ns_per_element_step"] > 0
    assert perf["elements"] == 2352            # 150 x 50 mm at 2.5 mm, ±45° aligned lattice
    b = perf["breakdown_ns"]
    # docs/scene-format.md names kernel, assembly, contact_search, contact, output; the fused fast path
    # reports kernel and assembly together as kernel_and_assembly
    assert {"contact_search", "contact", "output"} <= set(b)
    assert "kernel" in b or "kernel_and_assembly" in b
    assert all(finite(v) and v >= 0 for v in b.values())
    # the parts of the step add up to the whole (law, bending and forces are the parts of
    # kernel_and_assembly), and the samples' checks are a part of their own
    whole = ("kernel_and_assembly", "contact_search", "contact", "monitoring", "yarn_tension",
             "update", "output")
    assert sum(b[k] for k in whole) == pytest.approx(perf["ns_per_element_step"], rel=1e-9)
    assert b["law"] + b["bending"] + b["forces"] == pytest.approx(b["kernel_and_assembly"],
                                                                  rel=1e-9)
    assert b["monitoring"] > 0.0


def test_no_leftovers(bias_run):
    names = sorted(p.name for p in bias_run["dir"].iterdir())
    assert names == ["results.json", "specimen.h5", "specimen.xdmf"], names
    assert bias_run["results"]["outputs"] == ["specimen.xdmf"]


def test_progress_line(bias_run):
    lines = [ln for ln in bias_run["stdout"].splitlines() if ln.startswith("step ")]
    assert lines, bias_run["stdout"]
    assert all("ETA" in ln and "K/U" in ln for ln in lines), lines
    assert "time step" in bias_run["stdout"] and "done:" in bias_run["stdout"]


def test_quiet_and_no_progress(tmp_path):
    rc, stdout, stderr = run_cli(["run", BIAS, "-o", tmp_path, *TINY, "--set", "output.frames=0",
                                  "--set", "solver.progress_interval=0.0"])
    assert rc == 0, stderr
    assert "ETA" not in stdout and "done:" in stdout
    rc, stdout, stderr = run_cli(["run", BIAS, "-o", tmp_path, "-q", *TINY, "--set", "output.frames=0",
                                  "--set", "solver.progress_interval=1e-9"])
    assert rc == 0 and stdout == "", stdout


# --- XDMF + HDF5 -------------------------------------------------------------------------------

XI = "{http://www.w3.org/2001/XInclude}"


def xdmf_series(path: Path):
    """{field: [(time, h5 file, h5 dataset, dimensions, centre)]} from an XDMF file."""
    root = ET.parse(path).getroot()
    assert root.tag == "Xdmf"
    series = {}
    for grid in root.iter("Grid"):
        if grid.get("GridType") != "Collection" or grid.get("CollectionType") != "Temporal":
            continue
        for step in grid.findall("Grid"):
            t = float(step.find("Time").get("Value"))
            for att in step.findall("Attribute"):
                item = att.find("DataItem")
                assert item.get("Format") == "HDF"
                h5file, dataset = item.text.strip().split(":", 1)
                dims = tuple(int(d) for d in item.get("Dimensions").split())
                series.setdefault(att.get("Name"), []).append((t, h5file, dataset, dims,
                                                              att.get("Center")))
    return root, series


def mesh_sizes(root):
    topo = next(root.iter("Topology"))
    geom = next(root.iter("Geometry"))
    n_cells = int(topo.get("NumberOfElements"))
    n_vertices = int(geom.find("DataItem").get("Dimensions").split()[0])
    return n_cells, n_vertices


def test_xdmf_time_series(bias_run):
    d = bias_run["dir"]
    root, series = xdmf_series(d / "specimen.xdmf")
    n_cells, n_vertices = mesh_sizes(root)
    assert n_cells == bias_run["results"]["performance"]["elements"]
    for name in FIELDS + ("fibre_strain",):   # the demo asks for fibre_strain too
        assert name in series, (name, list(series))
        steps = series[name]
        assert len(steps) == FRAMES + 1, (name, len(steps))
        times = [s[0] for s in steps]
        assert times[0] == 0.0 and times == sorted(times)
        assert times[-1] == pytest.approx(END_TIME, rel=1e-9)
    assert "position" not in series                    # not in the demo's fields
    with h5py.File(d / "specimen.h5", "r") as h5:
        for name, steps in series.items():
            for t, h5file, dataset, dims, centre in steps:
                assert (d / h5file).is_file(), h5file
                assert h5file == "specimen.h5"
                a = h5[dataset]
                assert a.shape == dims, (name, a.shape, dims)
                assert np.all(np.isfinite(a[...])), name
                if name == "displacement":
                    assert a.shape == (n_vertices, 3)
                elif name == "shear_angle":
                    assert a.shape in ((n_cells, 1), (n_cells,))
                    assert centre == "Cell"
                else:      # DG0 3-vectors: cell data (dolfinx 0.5.2 joined from components)
                    assert a.shape == (n_cells, 3) and centre == "Cell", (name, a.shape, centre)
        (t0, _, u0, _, _), *_, (t1, _, u1, _, _) = series["displacement"]
        assert np.abs(h5[u0][...]).max() == 0.0                 # t = 0: the reference state
        u = h5[u1][...]
        geometry = next(root.iter("Geometry")).find("DataItem").text.strip().split(":", 1)[1]
        X = h5[geometry][...]
        assert X.shape == (n_vertices, 2) or X.shape == (n_vertices, 3)
        moving, fixed = X[:, 0] >= 149.99 - 1e-9, X[:, 0] <= 0.01
        assert moving.sum() > 5 and fixed.sum() > 5
        assert u[moving] == pytest.approx(np.tile([PULL, 0, 0], (moving.sum(), 1)), abs=1e-12)
        assert np.abs(u[fixed]).max() < 1e-12
        gamma0 = h5[series["shear_angle"][0][2]][...]
        assert np.abs(gamma0).max() < 1e-9
        w = h5[series["warp_direction"][0][2]][...]
        assert np.linalg.norm(w, axis=1) == pytest.approx(1.0)
        assert w[0] == pytest.approx([math.sqrt(0.5), math.sqrt(0.5), 0.0])    # warp at 45°


def test_one_collection_with_every_field_per_step(bias_run):
    """The ply's XDMF as ParaView should see it: ONE temporal collection (no other grid) whose
    every step is a grid with the mesh (the first step's topology and geometry, included by the
    later ones) and all the fields of that time; float data items say float64 (the HDF5 data's
    type; XDMF's default would be float32); the domain's Information says what displacement is
    measured from and the ply's height."""
    path = bias_run["dir"] / "specimen.xdmf"
    root = ET.parse(path).getroot()
    domain = root.find("Domain")
    grids = domain.findall("Grid")
    assert [g.get("GridType") for g in grids] == ["Collection"]
    series = grids[0]
    assert series.get("CollectionType") == "Temporal"
    assert float(domain.find("Information[@Name='reference_height']").get("Value")) == 0.0
    info = domain.find("Information[@Name='displacement_reference']")
    assert info is not None and "position - (X, Y, 0)" in info.get("Value")
    steps = series.findall("Grid")
    assert len(steps) == FRAMES + 1
    names = set(FIELDS) | {"fibre_strain"}
    times = []
    first = steps[0]
    assert first.find("Topology") is not None and first.find("Geometry") is not None
    assert first.find(XI + "include") is None
    for step in steps[1:]:
        inc = step.find(XI + "include")
        assert inc is not None
        assert inc.get("xpointer") == ("xpointer(/Xdmf/Domain/Grid[@CollectionType='Temporal'][1]"
                                       "/Grid[1]/*[self::Topology or self::Geometry])")
        assert step.find("Topology") is None          # the mesh is written once
    for step in steps:
        times.append(float(step.find("Time").get("Value")))
        assert {a.get("Name") for a in step.findall("Attribute")} == names
    assert times == sorted(times) and times[-1] == pytest.approx(END_TIME, rel=1e-9)
    with h5py.File(bias_run["dir"] / "specimen.h5", "r") as h5:
        for item in root.iter("DataItem"):
            dset = h5[item.text.strip().split(":", 1)[1]]
            if dset.dtype.kind == "f":
                assert (item.get("NumberType"), item.get("Precision")) == ("Float", "8")
                assert dset.dtype == np.float64


def cell_kinematics(directory: Path, name: str, frame: int):
    """From the XDMF of ``name`` in a result directory, with h5py: the written cell vectors
    ``warp_direction``, ``weft_direction``, ``fibre_strain`` of time step ``frame`` and each
    cell's deformation gradient F = [x1 − x0, x2 − x0] [X1 − X0, X2 − X0]⁻¹ (3 x 2, constant on
    a P1 triangle) from the written flat mesh X and x = (X, Y, 0) + displacement."""
    root, series = xdmf_series(directory / f"{name}.xdmf")
    out = {}
    with h5py.File(directory / f"{name}.h5", "r") as h5:
        data = lambda el: h5[el.find("DataItem").text.strip().split(":", 1)[1]][...]
        cells = data(next(root.iter("Topology"))).astype(np.int64)
        X = data(next(root.iter("Geometry")))
        for field in ("displacement", "warp_direction", "weft_direction", "fibre_strain"):
            _, _, dataset, _, centre = series[field][frame]
            out[field] = h5[dataset][...]
            assert centre == ("Node" if field == "displacement" else "Cell"), (field, centre)
    flat = np.column_stack([X, np.zeros(len(X))])
    x = flat + out["displacement"]
    dx = np.stack([x[cells[:, 1]] - x[cells[:, 0]], x[cells[:, 2]] - x[cells[:, 0]]], axis=2)
    dX = np.stack([X[cells[:, 1]] - X[cells[:, 0]], X[cells[:, 2]] - X[cells[:, 0]]], axis=2)
    out["F"] = dx @ np.linalg.inv(dX)
    out["cells"] = len(cells)
    return out


def assert_cell_vectors_follow_the_positions(directory: Path, name: str = "specimen"):
    """Every cell's written fibre directions and strains are those of its own deformation
    gradient from the written positions: at t = 0 (F = I) the lattice's ±45° unit vectors a₁,
    a₂ in every cell; at the end d_α = F a_α / |F a_α| and fibre_strain = (|F a₁| − 1,
    |F a₂| − 1, 0) per cell (values at the mesh nodes, or cells in another order, fail: the
    pull makes them differ from cell to cell by ~1e-4)."""
    first, last = cell_kinematics(directory, name, 0), cell_kinematics(directory, name, -1)
    r = math.sqrt(0.5)
    np.testing.assert_allclose(first["warp_direction"], np.tile([r, r, 0.0], (first["cells"], 1)),
                               rtol=0, atol=1e-12)
    a2 = first["weft_direction"]
    assert np.allclose(np.abs(a2[:, :2]), r, rtol=0, atol=1e-12) and not a2[:, 2].any()
    assert np.allclose(a2 @ [r, r, 0.0], 0.0, rtol=0, atol=1e-12)
    for field, a, k in (("warp_direction", np.array([r, r]), 0), ("weft_direction", a2[:, :2], 1)):
        Fa = np.einsum("cij,cj->ci", last["F"], np.broadcast_to(a, (last["cells"], 2)))
        stretch = np.linalg.norm(Fa, axis=1)
        np.testing.assert_allclose(last[field], Fa / stretch[:, None], rtol=0, atol=1e-11)
        np.testing.assert_allclose(last["fibre_strain"][:, k], stretch - 1.0, rtol=0, atol=1e-11)
        assert np.ptp(last[field], axis=0).max() > 1e-5          # the cells differ
    assert not last["fibre_strain"][:, 2].any()


def test_cell_vectors_are_per_cell(bias_run):
    assert_cell_vectors_follow_the_positions(bias_run["dir"])


@pytest.mark.mpi
def test_cell_vectors_are_per_cell_on_two_ranks(tmp_path):
    """The same on 2 ranks (where dolfinx 0.5.2's vertex values of a DG0 vector depend on the
    partition)."""
    import subprocess
    import sys

    from mpi_launch import mpi_launcher

    exe, env = mpi_launcher()
    out = tmp_path / "out"
    p = subprocess.run([exe, "-n", "2", sys.executable, "-m", "fenicsx_drape.cli", "run", str(BIAS),
                        "-o", str(out), "-q", *TINY, "--set", "output.frames=1"],
                       env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert json.loads((out / "results.json").read_text())["ranks"] == 2
    assert_cell_vectors_follow_the_positions(out)


def test_merge_is_done_once(bias_run, tmp_path):
    """A merged file is left as it is (a second close, or an older file already merged)."""
    from fenicsx_drape.output.frames import merge_time_series

    copy = tmp_path / "specimen.xdmf"
    copy.write_text((bias_run["dir"] / "specimen.xdmf").read_text())
    assert merge_time_series(copy, "specimen") is False
    assert copy.read_text() == (bias_run["dir"] / "specimen.xdmf").read_text()


def test_displacement_warps_the_flat_mesh_to_the_ply(tmp_path):
    """A ply at height z₀ = 5 mm: the XDMF mesh is flat (X, Y), and displacement is
    x − (X, Y, 0), so at t = 0 it is (0, 0, z₀) at every node and the flat mesh plus it is the
    ply; post.reading gives x (z = z₀ at t = 0) and u = x − X = 0 at t = 0, and at the end the
    pulled edge moved by PULL along x."""
    from fenicsx_drape.post.reading import load_result

    z0 = 5.0
    out = tmp_path / "out"
    rc, _, stderr = run_cli(["run", BIAS, "-o", out, *TINY, "--set", "output.frames=1",
                             "--set", f"ply.0.z={z0}",
                             "--set", 'output.fields=["displacement", "position", "shear_angle"]'])
    assert rc == 0, stderr
    root, series = xdmf_series(out / "specimen.xdmf")
    with h5py.File(out / "specimen.h5", "r") as h5:
        geometry = next(root.iter("Geometry")).find("DataItem").text.strip().split(":", 1)[1]
        X2 = h5[geometry][...]
        assert X2.shape[1] == 2
        flat = np.column_stack([X2, np.zeros(len(X2))])
        u0 = h5[series["displacement"][0][2]][...]
        assert u0 == pytest.approx(np.tile([0.0, 0.0, z0], (len(X2), 1)), abs=1e-12)
        for (_, _, du, _, _), (_, _, dx, _, _) in zip(series["displacement"], series["position"]):
            np.testing.assert_allclose(flat + h5[du][...], h5[dx][...], rtol=0, atol=1e-12)
    first, last = load_result(out, frame=0)["plies"][0], load_result(out)["plies"][0]
    assert first["X"][:, 2] == pytest.approx(np.full(len(X2), z0))
    assert np.abs(first["u"]).max() < 1e-12 and first["x"] == pytest.approx(first["X"])
    moving = last["X"][:, 0] >= 149.99 - 1e-9
    assert last["u"][moving] == pytest.approx(np.tile([PULL, 0, 0], (moving.sum(), 1)), abs=1e-12)
    assert last["x"][:, 2] == pytest.approx(np.full(len(X2), z0), abs=1e-9)


def test_meshio_reads_series(bias_run):
    meshio = pytest.importorskip("meshio")
    path = bias_run["dir"] / "specimen.xdmf"
    with meshio.xdmf.TimeSeriesReader(str(path)) as reader:
        points, cells = reader.read_points_cells()
        assert points.shape[0] == mesh_sizes(ET.parse(path).getroot())[1]
        assert sum(len(c.data) for c in cells) == bias_run["results"]["performance"]["elements"]
        assert reader.num_steps == FRAMES + 1
        times = []
        for k in range(reader.num_steps):
            t, point_data, cell_data = reader.read_data(k)
            times.append(t)
            arrays = list(point_data.values()) + [a for v in cell_data.values() for a in v]
            assert arrays and all(np.all(np.isfinite(a)) for a in arrays)
        assert times[0] == 0.0 and times[-1] == pytest.approx(END_TIME, rel=1e-9)


# --- check, frames = 0 -------------------------------------------------------------------------

def test_check_prints_time_step():
    rc, stdout, stderr = run_cli(["check", BIAS])
    assert rc == 0, stderr
    assert "ok" in stdout and "time step" in stdout, stdout
    dt = float(stdout.split("time step ")[1].split()[0])
    assert 1e-8 < dt < 1e-5
    assert "2352 cells" in stdout


def test_frames_zero_writes_only_results(tmp_path):
    out = tmp_path / "out"
    rc, stdout, stderr = run_cli(["run", BIAS, "-o", out, *TINY, "--set", "output.frames=0"])
    assert rc == 0, stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["results.json"], names
    r = json.loads((out / "results.json").read_text())
    assert r["outputs"] == [] and r["steps"] > 0
    assert r["performance"]["breakdown_ns"]["output"] == 0.0


def test_rerun_replaces_results(tmp_path):
    """A second run into the same directory replaces results.json and the XDMF files."""
    out = tmp_path / "out"
    for end in (1e-4, 5e-5):
        rc, _, stderr = run_cli(["run", BIAS, "-o", out, "--set", f"solver.end_time={end}",
                                 "--set", f"clamp.moving.displacement=[{PULL}, 0, 0]",
                                 "--set", "output.frames=1", "--set", "output.fields=[\"displacement\"]"])
        assert rc == 0, stderr
        r = json.loads((out / "results.json").read_text())
        assert r["end_time"] == end
        _, series = xdmf_series(out / "specimen.xdmf")
        assert list(series) == ["displacement"]
        assert series["displacement"][-1][0] == pytest.approx(end, rel=1e-9)
    assert sorted(p.name for p in out.iterdir()) == ["results.json", "specimen.h5", "specimen.xdmf"]


def test_post_reads_a_real_run(bias_run, tmp_path):
    # fenicsx-drape post on files written by dolfinx (fenicsx_drape/post/ reads them with h5py):
    # the final shear field and displacement agree with the HDF5 arrays, the PNGs appear, no
    # punch curve for a run without tools
    out = tmp_path / "post"
    rc, _, stderr = run_cli(["post", bias_run["dir"], "-o", out])
    assert rc == 0, stderr
    summary = json.loads((out / "postprocess.json").read_text())
    assert "punch" not in summary and (out / "shear_maps.png").is_file() and (out / "draw_in.png").is_file()
    with h5py.File(bias_run["dir"] / "specimen.h5", "r") as f:
        last = max(f["Function/shear_angle"].keys(), key=lambda k: float(k.replace("_", ".")))
        gamma = f[f"Function/shear_angle/{last}"][:, 0]
    ply = summary["plies"]["specimen"]
    assert ply["shear_angle_deg"]["max_abs"] == pytest.approx(np.abs(gamma).max())
    # the moving clamp pulled the right edge by PULL, the left one is fixed: draw-in (radial from
    # the specimen's centre without tools) is −PULL in the middle of the east edge, 0 on the west
    assert ply["draw_in_mm"]["mid_E"]["draw_in"] == pytest.approx(-PULL, rel=1e-6)
    assert abs(ply["draw_in_mm"]["mid_W"]["draw_in"]) < 1e-9


def test_in_plane_stability_margin_field_of_a_compressed_strip(tmp_path):
    """The ``in_plane_stability_margin`` field of a strip compressed along its warp to λ = 0.9995
    (quasi-static: smooth ramp over 40 wave transits, damped) is C12(0) + C11 ln λ in every cell:
    the hypoelastic N = C11 ln λ, no shear, the weft unloaded; here 0.088 − 0.0500 = 0.0380 N/mm,
    positive (a compression of 0.09 % would make it negative, tests/test_stability.py)."""
    from fenicsx_drape.run import run_scene
    from fenicsx_drape.scene import validate

    lam = 0.9995
    data = {"scene": {"name": "strip"},
            "material": {"m": {"areal_density": 6.3e-10, "thickness": 1.3, "C11": 100.0,
                               "C22": 100.0, "C12": [0.088, -0.83, 2.92, -4.01, 2.03]}},
            "ply": [{"name": "strip", "material": "m", "size": [60.0, 20.0], "warp_angle": 0.0,
                     "mesh": {"kind": "aligned", "size": 5.0, "degree": 1}}],
            "clamp": [{"name": "fixed", "box": {"xmax": 0.01}},
                      {"name": "pushed", "box": {"xmin": 59.99},
                       "displacement": [60.0 * (lam - 1.0), 0.0, 0.0], "ramp_time": 6e-3}],
            "solver": {"end_time": 8e-3, "damping": 3000.0, "progress_interval": 0.0},
            "output": {"frames": 1, "fields": ["in_plane_stability_margin"]}}
    run_scene(validate(data, "strip.toml"), output=tmp_path, log=lambda *a, **k: None)
    with h5py.File(tmp_path / "strip.h5", "r") as f:
        g = f["Function/in_plane_stability_margin"]
        last = sorted(g.keys(), key=lambda k: float(k.replace("_", ".")))[-1]
        margin = g[last][()].ravel()
    expected = 0.088 + 100.0 * math.log(lam)
    assert expected == pytest.approx(0.0380, abs=1e-4)
    print(f"margin {margin.min():.6f} … {margin.max():.6f}, expected {expected:.6f}")
    np.testing.assert_allclose(margin, expected, rtol=1e-4)


def test_p1_yarn_bending_curvature_and_moment_fields(tmp_path):
    """The ``curvature`` and ``M`` fields of a P1 ply with yarn bending (the G1151 warp
    cantilever of demos/cantilever_warp.toml, 150 x 40 mm on a 20 mm lattice, real C11, damped to
    rest under its own weight): κ11 of each cell is the mean of the warp hinges' φ/ℓ at its
    vertices (output/frames.py). Reference: the heavy elastica's slope θ(s) (tests/references.py,
    θ downwards), whose turning over a hinge's Voronoi segment [s − ℓ/2, s + ℓ/2] (the clamp
    hinge: [0, ℓ/2]) divided by its length is what the hinge's turning angle between the two
    chords measures, negative here (the yarn turns away from +n = +z): equal within 6 % in the
    cells at the clamp (4.6 % at 20 mm, 2.4 % at 10 mm: it converges). M = D11 κ (elastic from
    rest), M11 there within 6 % of the beam's clamp moment q ∫ x ds averaged the same way, κ22
    (the weft hinges across the strip) below 1 % of κ11, κ12 = 0."""
    from mpi4py import MPI

    from references import heavy_elastica
    from fenicsx_drape.output.frames import FrameWriter
    from fenicsx_drape.run import prepare
    from fenicsx_drape.scene import load_scene

    L, W, h = 150.0, 40.0, 20.0
    scene = load_scene(REPO / "demos" / "cantilever_warp.toml", [
        "output.frames=0", "solver.progress_interval=0", "solver.tension_stiffness_scaling=1.0",
        f'ply.0.mesh={{kind = "aligned", size = {h}, degree = 1, diagonals = "centre"}}',
        f"ply.0.size=[{L}, {W}]", "solver.damping=40.0", "solver.end_time=0.5"])
    solver = prepare(scene, log=lambda *a, **k: None)
    solver.run()
    writer = FrameWriter(MPI.COMM_WORLD, solver, tmp_path, ["curvature", "M"])
    writer(solver, solver.time)
    out = writer.files[0]
    kappa = out["fn"]["curvature"].x.array.reshape(-1, 3)[out["dg0"]].copy()
    M = out["fn"]["M"].x.array.reshape(-1, 3)[out["dg0"]].copy()
    writer.close()

    m = scene.materials["G1151"]
    g = -scene.gravity[2]                     # mm/s², along −z
    e = heavy_elastica(L, m.areal_density * g / m.D11, n=4001)
    ply = solver.plies[0].ply
    X = ply.X.reshape(-1, 3)
    hinges = solver.plies[0].term("bending").hinges
    # the elastica's mean curvature over each warp hinge's segment, at its centre node
    warp = hinges.sign < 0
    centre, ell = hinges.nodes[warp, 1], 1.0 / hinges.inv_ell[warp]
    s = X[centre, 0]
    a = np.where(s < 1e-9, 0.0, s - 0.5 * ell)
    b = np.where(s < 1e-9, ell, s + 0.5 * ell)
    theta = lambda q: np.interp(q, e["s"], e["theta"])
    kappa_node = np.zeros(len(X))
    kappa_node[centre] = -(theta(b) - theta(a)) / (b - a)
    has = np.zeros(len(X))
    has[centre] = 1.0
    cells = ply.cell_dofs
    reference = kappa_node[cells].sum(axis=1) / has[cells].sum(axis=1)
    at_clamp = X[cells, 0].min(axis=1) < 1e-9
    assert at_clamp.sum() >= 2
    print("κ11 at the clamp", kappa[at_clamp, 0], "elastica", reference[at_clamp])
    np.testing.assert_allclose(kappa[at_clamp, 0], reference[at_clamp], rtol=0.06)
    # the beam: M(s) = q ∫_s^L (x(s') − x(s)) ds', the weight outboard of s about s
    q = m.areal_density * g
    x_s = e["x"]
    tail = np.array([trapezoid(x_s[k:] - x_s[k], e["s"][k:]) for k in range(len(x_s))])
    M_beam = lambda q_s: np.interp(q_s, e["s"], q * tail)
    M_clamp = -np.array([M_beam(np.linspace(lo, hi, 201)).mean() for lo, hi in zip(a, b)])
    M_node = np.zeros(len(X))
    M_node[centre] = M_clamp
    np.testing.assert_allclose(M[at_clamp, 0], (M_node[cells].sum(axis=1) / has[cells].sum(axis=1))[at_clamp],
                               rtol=0.06)
    np.testing.assert_allclose(M[:, 0], m.D11 * kappa[:, 0], rtol=1e-12, atol=1e-18)
    assert np.abs(kappa[:, 1]).max() < 0.01 * np.abs(kappa[:, 0]).max()
    assert np.all(kappa[:, 2] == 0.0) and np.all(M[:, 2] == 0.0)


# --- degree-2 plies: the mid-side positions ------------------------------------------------------

# the P2 warp cantilever (demos/cantilever_warp.toml, 10 mm cells) sagging under its weight for
# 1100 steps, its yarns at 30°
SAG = ["--set", "solver.end_time=0.004", "--set", "ply.0.warp_angle=30.0",
       "--set", "output.frames=2", "--set", "solver.progress_interval=0.0"]


def assert_midside_positions_are_the_p2_nodes(out: Path, name: str = "strip"):
    """The ``midside_position`` of a degree-2 ply in its XDMF as written, read with h5py: one
    ``Tensor`` attribute of cell data per step, (cells, 9), no component left over (neither an
    attribute nor a dataset ``midside_position.k``). At t = 0 the values of each cell are the
    mid-points of its edges (1, 2), (0, 2), (0, 1) of the written topology on the flat mesh at
    the ply's height z₀; at every step the two cells of an interior edge give its node the same
    position (one P2 node: values of another cell, or of the edges in another order, differ),
    and at the end the sagged strip's mid-side nodes are off the chords of their edges, by
    less than 1 % of the edge's length."""
    root, series = xdmf_series(out / f"{name}.xdmf")
    assert not [n for n in series if n.startswith("midside_position.")]
    steps = series["midside_position"]
    assert len(steps) == len(series["displacement"]) == 3
    for step in root.iter("Grid"):
        for att in step.findall("Attribute[@Name='midside_position']"):
            assert (att.get("AttributeType"), att.get("Center")) == ("Tensor", "Cell")
    z0 = float(root.find("Domain/Information[@Name='reference_height']").get("Value"))
    with h5py.File(out / f"{name}.h5", "r") as h5:
        assert not [n for n in h5["Function"] if n.startswith("midside_position.")]
        data = lambda el: h5[el.find("DataItem").text.strip().split(":", 1)[1]][...]
        cells = data(next(root.iter("Topology"))).astype(np.int64)
        G = data(next(root.iter("Geometry")))
        X = np.column_stack([G[:, :2], np.full(len(G), z0)])               # the ply as laid
        edges = cells[:, [1, 2, 0, 2, 0, 1]].reshape(-1, 3, 2)              # (cells, 3 edges, 2)
        for k, (t, _, dataset, dims, centre) in enumerate(steps):
            assert dims == (len(cells), 9) and centre == "Cell"
            mid = h5[dataset][...].reshape(-1, 3, 3)                        # (cells, edge, xyz)
            if k == 0:
                np.testing.assert_allclose(mid, X[edges].mean(axis=2), rtol=0, atol=1e-12)
            key = np.sort(edges, axis=2).reshape(-1, 2)
            _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
            shared = mid.reshape(-1, 3)[first][inverse.ravel()]
            assert np.array_equal(shared, mid.reshape(-1, 3))
            assert len(first) < len(key)                                   # edges are shared
        x = X.copy()
        x[:, 2] = 0.0
        x += h5[series["displacement"][-1][2]][...]
        chord = x[edges].mean(axis=2)
        length = np.linalg.norm(x[edges[:, :, 1]] - x[edges[:, :, 0]], axis=2)
        off = np.linalg.norm(mid - chord, axis=2) / length
        assert off.max() > 1e-6 and off.max() < 1e-2, off.max()


def test_p2_ply_writes_its_midside_positions(tmp_path):
    """A degree-2 ply's result holds all its P2 positions: the vertices (``displacement``) and
    the mid-side nodes (``midside_position``, cell data on both dolfinx versions); post.reading
    gives them as an (m, 9) cell field. A degree-1 ply writes none (the bias run's fields are
    the requested ones, test_one_collection_with_every_field_per_step)."""
    from fenicsx_drape.post.reading import load_result

    out = tmp_path / "out"
    rc, _, stderr = run_cli(["run", REPO / "demos" / "cantilever_warp.toml", "-o", out, "-q", *SAG])
    assert rc == 0, stderr
    assert_midside_positions_are_the_p2_nodes(out)
    ply = load_result(out)["plies"][0]
    assert ply["cell"]["midside_position"].shape == (ply["cells"].shape[0], 9)


@pytest.mark.mpi
def test_p2_ply_writes_its_midside_positions_on_two_ranks(tmp_path):
    """The same on 2 ranks (each cell's values from its own rank, ghost cells included)."""
    import subprocess
    import sys

    from mpi_launch import mpi_launcher

    exe, env = mpi_launcher()
    out = tmp_path / "out"
    p = subprocess.run([exe, "-n", "2", sys.executable, "-m", "fenicsx_drape.cli", "run",
                        str(REPO / "demos" / "cantilever_warp.toml"), "-o", str(out), "-q", *SAG],
                       env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert json.loads((out / "results.json").read_text())["ranks"] == 2
    assert_midside_positions_are_the_p2_nodes(out)
