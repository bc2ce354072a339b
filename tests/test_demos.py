"""Every scene shipped in demos/ is valid and can be set up (meshes, tools, time step): a
renamed key, a moved mesh file or a tool that starts inside a ply fails here, not in front of
a user."""

from pathlib import Path

import pytest

from fenicsx_drape.run import prepare
from fenicsx_drape.scene import load_scene

SCENES = sorted(Path("demos").glob("*.toml"))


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
