"""Ply meshes read from files (mesh = {kind = "file", path = ...}): valid, missing, inverted."""

import meshio
import numpy as np

from fenicsx_drape.cli import main
from fenicsx_drape.model.plies import aligned_lattice, read_mesh_file, triangle_areas

SCENE = """
[material.m]
areal_density = 6.3e-10
thickness = 1.3
C11 = 1000.0
C22 = 1000.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]

[[ply]]
name = "p"
material = "m"
size = [20.0, 10.0]
mesh = {{ kind = "file", path = "{path}" }}

[[clamp]]
name = "left"
box = {{ xmax = 0.01 }}

[solver]
end_time = 1e-5

[output]
frames = 1
"""


def write(tmp_path, cells, points, name="ply.msh"):
    pts3 = np.c_[points, np.zeros(len(points))]
    meshio.write(tmp_path / name, meshio.Mesh(pts3, [("triangle", cells)]), file_format="gmsh22")
    (tmp_path / "scene.toml").write_text(SCENE.format(path=name))
    return tmp_path / "scene.toml"


def test_mesh_file_runs_and_matches_the_lattice(tmp_path):
    points, cells = aligned_lattice((20.0, 10.0), (0.0, 0.0), 0.0, 2.5)
    p, c = read_mesh_file(write(tmp_path, cells, points).parent / "ply.msh")
    assert np.allclose(p, points) and np.array_equal(c, cells)
    assert main(["run", str(tmp_path / "scene.toml"), "-o", str(tmp_path / "out"), "-q"]) == 0
    assert (tmp_path / "out" / "results.json").exists()


def test_clockwise_mesh_is_reoriented(tmp_path):
    points, cells = aligned_lattice((20.0, 10.0), (0.0, 0.0), 0.0, 2.5)
    write(tmp_path, cells[:, ::-1], points)
    p, c = read_mesh_file(tmp_path / "ply.msh")
    assert np.all(triangle_areas(p, c) > 0)


def test_inverted_and_missing_meshes_are_refused(tmp_path, capsys):
    points, cells = aligned_lattice((20.0, 10.0), (0.0, 0.0), 0.0, 2.5)
    cells = cells.copy()
    cells[:3] = cells[:3, ::-1]                  # three inverted triangles among good ones
    scene = write(tmp_path, cells, points)
    assert main(["run", str(scene), "-o", str(tmp_path / "out"), "-q"]) == 2
    assert "3 inverted" in capsys.readouterr().err
    assert not (tmp_path / "out" / "results.json").exists()
    # a degenerate (zero-area) triangle: three collinear nodes
    points2, cells2 = aligned_lattice((20.0, 10.0), (0.0, 0.0), 0.0, 2.5)
    points2 = np.vstack([points2, [[1.0, 0.5], [2.0, 1.0], [3.0, 1.5]]])
    n0 = len(points2) - 3
    cells2 = np.vstack([cells2, [[n0, n0 + 1, n0 + 2]]])
    scene = write(tmp_path, cells2, points2)
    assert main(["check", str(scene)]) == 2
    assert "1 degenerate triangle" in capsys.readouterr().err
    scene.write_text(SCENE.format(path="nowhere.msh"))
    assert main(["check", str(scene)]) == 2
    err = capsys.readouterr().err
    assert "mesh file not found" in err and "nowhere.msh" in err
