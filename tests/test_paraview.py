"""The result files in the real ParaView (demos/paraview_shear_maps.py under pvpython).

A short 4-ply hemisphere on P2 plies (demos/hemisphere_penalty.toml in the quick mode of
demos/hemisphere.py: 30 mm lattices, a 20 mm stroke, two frames; P2 results hold every field a
P1 result has and the midside positions) is run; the pvpython script reads every ply's last frame, warps it by ``displacement`` and colours
it by ``shear_angle``. Checked against the files read here independently (XML + h5py): the
warped bounds ParaView reports are those of the ``position`` field of that frame (the formed
shape, the ply's height included), every probe's position in results.json lies inside its
ply's bounds, the shared colour range is the min/max of the shear angle over the plies, and the
PNGs are images with content.

Skipped without ParaView (Debian: ``apt-get install paraview xvfb``; 5.11 on Debian 12, 5.13 on
Debian 13). Debian's ParaView renders
through X only: without a display the script runs under ``xvfb-run -a``.
"""

import fcntl
import json
import os
import shutil
import subprocess
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest

from fenicsx_drape import cli
from fenicsx_drape.scene import load_scene

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "demos" / "hemisphere_penalty.toml"   # P2: midside positions too
SCRIPT = REPO / "demos" / "paraview_shear_maps.py"
PVPYTHON = shutil.which("pvpython")
XVFB_RUN = shutil.which("xvfb-run")
HOW = "apt-get install paraview xvfb (Debian 12: ParaView 5.11, 13: 5.13; README, ParaView)"

pytestmark = [
    pytest.mark.skipif(PVPYTHON is None, reason=f"ParaView's pvpython not found: {HOW}"),
    pytest.mark.skipif(PVPYTHON is not None and not os.environ.get("DISPLAY") and XVFB_RUN is None,
                       reason=f"no display and no xvfb-run for ParaView's X rendering: {HOW}"),
]


def quick_overrides():
    """The quick mode of demos/hemisphere.py on the P2 scene: 30 mm lattices, 20 mm of the
    stroke at the same speed, two frames, positions written too."""
    scene = load_scene(SCENE)
    stroke = 20.0
    end = scene.solver.end_time * stroke / scene.tooling.punch_stroke
    sets = [f"ply.{k}.mesh.size=30.0" for k in range(len(scene.plies))]
    sets += [f"tooling.punch_stroke={stroke}", f"solver.end_time={float(end)!r}", "output.frames=2",
             'output.fields=["displacement", "position", "shear_angle", "N", "contact_pressure"]',
             "solver.progress_interval=0"]
    return [a for s in sets for a in ("--set", s)]


#: the lock that lets one pvpython at a time start its virtual X server on this machine
XVFB_LOCK = Path("/tmp") / "fenicsx-drape-xvfb.lock"


def pvpython(args, cwd):
    """Run pvpython (under xvfb-run without a display); the CompletedProcess.

    Two test processes (pytest-xdist workers share this module's tests) starting xvfb-run -a
    at the same moment both take the first free display, :99; the second X server fails and
    its pvpython meets the first's, without its authority: "bad X server connection", SIGABRT
    (a CI run, three tries in a row). So the runs take a lock file in turn, and each searches
    for a free display from a number of its own process."""
    cmd = [PVPYTHON, *map(str, args)]
    if not os.environ.get("DISPLAY"):
        server = str(100 + os.getpid() % 400)
        # a 24-bit screen (xvfb-run's default: 8 bit)
        cmd = [XVFB_RUN, "-a", "-n", server, "-s", "-screen 0 1920x1080x24"] + cmd
    with open(XVFB_LOCK, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        for attempt in range(3):
            # xvfb-run keeps the X server's authority file in a temporary directory: in the
            # test's own one (TMPDIR), where nothing else running on the machine can remove it
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=cwd,
                                  env=dict(os.environ, TMPDIR=str(cwd)))
            # pvpython aborted (SIGABRT, in its rendering start-up: "bad X server connection"
            # when the virtual X server was not up yet) once in a dozen runs on a loaded
            # machine, twice in a row once, before writing anything: two more tries then, each
            # failure printed
            if proc.returncode == 0 or proc.returncode < 128:
                break
            print(f"pvpython died (exit {proc.returncode}), trying again:\n{proc.stderr[:2000]}")
            time.sleep(2.0 * (attempt + 1))
    assert proc.returncode == 0, (f"exit {proc.returncode}\n{proc.stdout[-3000:]}\n"
                                  f"{proc.stderr[:3000]}\n...\n{proc.stderr[-2000:]}")
    return proc


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    base = tmp_path_factory.mktemp("paraview")
    result = base / "hemisphere"
    assert cli.main(["run", str(SCENE), "-o", str(result), "-q", *quick_overrides()]) == 0
    out = base / "images"
    proc = pvpython([SCRIPT, result, "--output", out, "--size", 400], base)
    summary = json.loads((out / "paraview_shear_maps.json").read_text())
    return {"result": result, "out": out, "base": base, "summary": summary, "stdout": proc.stdout,
            "results": json.loads((result / "results.json").read_text())}


def last_frame(xdmf: Path):
    """{field: array} of the last time step of a ply's XDMF, read with h5py."""
    root = ET.parse(xdmf).getroot()
    steps = [g for c in root.iter("Grid") if c.get("GridType") == "Collection" for g in c.findall("Grid")]
    last = max(steps, key=lambda g: float(g.find("Time").get("Value")))
    out = {"time": float(last.find("Time").get("Value"))}
    with h5py.File(xdmf.with_suffix(".h5"), "r") as h5:
        for att in last.findall("Attribute"):
            h5file, dataset = att.find("DataItem").text.strip().split(":", 1)
            assert h5file == xdmf.with_suffix(".h5").name
            out[att.get("Name")] = h5[dataset][...]
    return out


def test_warped_bounds_are_the_formed_positions(rendered):
    plies = rendered["summary"]["plies"]
    assert sorted(plies) == sorted(Path(f).stem for f in rendered["results"]["outputs"])
    assert len(plies) == 4
    for name, p in plies.items():
        frame = last_frame(rendered["result"] / f"{name}.xdmf")
        assert p["time"] == pytest.approx(frame["time"], rel=1e-12)
        x = frame["position"]
        expected = np.ravel(np.column_stack([x.min(axis=0), x.max(axis=0)]))
        scale = np.abs(expected).max()
        np.testing.assert_allclose(p["bounds"], expected, rtol=0, atol=1e-6 * scale)
        assert p["points"] == len(x)
        # formed: the punch pushed the stack down by more than its thickness
        assert expected[4] < -10.0


def test_probes_lie_on_their_warped_plies(rendered):
    """The probes of results.json (positions computed by the run, not from the XDMF) lie in the
    bounds of their ply as ParaView warped it."""
    scene = load_scene(SCENE)
    probes = rendered["results"]["probes"]
    for spec in scene.probes:
        b = rendered["summary"]["plies"][spec.ply]["bounds"]
        x = probes[spec.name]["position"]
        for k in range(3):
            assert b[2 * k] - 1e-9 <= x[k] <= b[2 * k + 1] + 1e-9, (spec.name, x, b)


def test_one_colour_range_is_the_shear_range(rendered):
    frames = {n: last_frame(rendered["result"] / f"{n}.xdmf") for n in rendered["summary"]["plies"]}
    for name, p in rendered["summary"]["plies"].items():
        gamma = frames[name]["shear_angle"]
        assert p["shear_range"] == pytest.approx([gamma.min(), gamma.max()], rel=1e-12, abs=1e-12)
    every = np.concatenate([f["shear_angle"].ravel() for f in frames.values()])
    assert rendered["summary"]["colour_range"] == pytest.approx([every.min(), every.max()],
                                                                rel=1e-12, abs=1e-12)
    assert every.max() - every.min() > 1.0          # degrees: the plies did shear
    assert "colour range (all plies)" in rendered["stdout"]


def test_images_have_content(rendered):
    from matplotlib.image import imread

    names = ["shear_maps.png"] + [p["image"] for p in rendered["summary"]["plies"].values()]
    for name in names:
        path = rendered["out"] / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        img = imread(path)[..., :3]
        colours = np.unique((img.reshape(-1, 3) * 255).round().astype(int), axis=0)
        assert len(colours) > 50, (name, len(colours))         # not blank
    assert imread(rendered["out"] / "shear_maps.png").shape[:2] == (800, 800)    # 2 x 2 views


READERS = """
import json, sys
from paraview import simple as pv
out = {}
for name in ("XDMFReader", "Xdmf3ReaderS", "Xdmf3ReaderT"):
    key = "FileNames" if name == "XDMFReader" else "FileName"
    r = getattr(pv, name)(**{key: [sys.argv[1]]})
    r.UpdatePipelineInformation()
    r.UpdatePipeline(r.TimestepValues[-1])
    info = r.GetDataInformation()
    out[name] = {"type": info.GetDataSetTypeAsString(), "points": info.GetNumberOfPoints(),
                 "cells": info.GetNumberOfCells(), "times": len(r.TimestepValues),
                 "point": sorted(r.PointData.keys()), "cell": sorted(r.CellData.keys())}
print(json.dumps(out))
"""


def test_every_xdmf_reader_sees_one_grid(rendered):
    """ParaView's three XDMF readers (the GUI asks which) open a ply as one grid with every
    field, the mesh's points and cells once, and the three frames; the DG0 3-vector ``N`` is
    cell data, as the scalars (dolfinx 0.5.2 alone would write it at the nodes)."""
    script = rendered["base"] / "readers.py"
    script.write_text(READERS)
    name = "ply0"
    proc = pvpython([script, rendered["result"] / f"{name}.xdmf"], rendered["base"])
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    plies = rendered["results"]["plies"]
    frame = last_frame(rendered["result"] / f"{name}.xdmf")
    for reader, r in seen.items():
        assert r["type"] == "vtkUnstructuredGrid", reader
        assert r["points"] == len(frame["position"]) and r["cells"] == plies[name]["cells"], reader
        assert r["times"] == 3, reader
        assert r["point"] == ["displacement", "position"], reader
        assert r["cell"] == ["N", "contact_pressure", "midside_position", "shear_angle"], reader
