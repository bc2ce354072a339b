"""Every scene shipped in demos/ is valid and can be set up (meshes, tools, time step): a
renamed key, a moved mesh file or a tool that starts inside a ply fails here, not in front of
a user. Every demo script runs to its end in its quick mode (coarser lattices, shorter
strokes) and writes its figures, so none can rot."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fenicsx_drape.run import prepare
from fenicsx_drape.scene import load_scene

SCENES = sorted(Path("demos").glob("*.toml"))
SCRIPTS = sorted(p for p in Path("demos").glob("*.py")   # paraview_*: pvpython, test_paraview.py
                 if not p.name.startswith("paraview_"))
#: the figures each demo script writes into its output directory
FIGURES = {
    "bias_extension": ["bias_extension.png"],
    "cantilever": ["cantilever.png"],
    "hemisphere": ["post/shear_maps.png", "post/draw_in.png", "post/punch_force.png",
                   "post/meridians.png", "post/wrinkles.png"],
    "picture_frame": ["picture_frame.png"],
}


def test_there_are_demo_scenes():
    assert len(SCENES) >= 9


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_demo_scene_sets_up(path):
    scene = load_scene(path)
    solver = prepare(scene, log=lambda *a, **k: None)
    assert len(solver.plies) == len(scene.plies)
    assert 0.0 < solver.dt <= solver.dt_info["critical"]
    n_tools = len(scene.tools) + (3 if scene.tooling is not None else 0)
    assert (len(solver.contact.tools) if solver.contact else 0) == n_tools


def test_every_demo_script_has_its_figures_listed():
    assert sorted(p.stem for p in SCRIPTS) == sorted(FIGURES)


def test_demos_are_self_contained():
    """A demo imports the package only, never the test-suite's helpers."""
    for path in SCRIPTS:
        text = path.read_text()
        assert "sys.path" not in text, path
        assert "from references" not in text and "import references" not in text, path


@pytest.mark.parametrize("path", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_demo_script_runs_quick(path, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg", DRAPE_DEMO_QUICK="1")
    proc = subprocess.run([sys.executable, str(path.resolve()), "--quick", "--output", str(tmp_path)],
                          env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{path} --quick failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    for figure in FIGURES[path.stem]:
        png = tmp_path / figure
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", figure
