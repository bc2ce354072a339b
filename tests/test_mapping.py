"""Draped orientations mapped onto a structural mesh (fenicsx_drape/export/mapping.py) and
written as one composite section per element (composite.py, composite_decks.py).

References: the draped data of the triangle that holds each target centroid (found here by
construction of the target meshes, not by a search), analytic yarn fields on flat plies, a
rigid motion applied to both meshes, the angles read back from written decks by readers made
here from the formats' layouts, and classical laminate theory for a CalculiX run.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess

import meshio
import numpy as np
import pytest

from fenicsx_drape.cli import main
from fenicsx_drape.export.composite import composite_layup
from fenicsx_drape.export.formats import export_result, write_composite, write_format
from fenicsx_drape.export.mapping import (UnmappedElements, UnmappedWarning,
                                          closest_on_surface, closest_points_on_triangles,
                                          map_orientations, stack_offsets)
from fenicsx_drape.export.orientations import (DrapeOrientations, PlyOrientation, edge_angles,
                                               load_orientations)
from fenicsx_drape.export.structural_mesh import StructuralMesh, read_structural_mesh
from fenicsx_drape.run import run_scene

EXACT = 1e-9          # degrees: the same data, only moved
WRITTEN = 1e-6        # degrees: through a file

SCENE = """
[scene]
name = "map_one_ply"

[material.fabric]
areal_density = 6.3e-10
thickness = 1.2
C11 = 10000.0
C22 = 10000.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]

[[ply]]
name = "bias"
material = "fabric"
size = [40.0, 20.0]
warp_angle = 40.0
mesh = { kind = "aligned", size = 5.0, degree = 1 }

[[clamp]]
name = "fixed"
ply = "bias"
box = { xmin = -1.0, xmax = 0.01 }
displacement = [0.0, 0.0, 0.0]

[[clamp]]
name = "moving"
ply = "bias"
box = { xmin = 39.99, xmax = 41.0 }
displacement = [6.0, 0.0, 4.0]
ramp = "smooth"

[solver]
end_time = 0.01
time_step_safety = 0.9
tension_stiffness_scaling = 0.001

[output]
directory = "unused"
frames = 1
fields = ["displacement", "shear_angle"]
"""


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("mapping_run")
    (d / "scene.toml").write_text(SCENE)
    run_scene(str(d / "scene.toml"), output=d / "result", log=lambda *a, **k: None)
    return d / "result"


@pytest.fixture(scope="module")
def draped(result_dir):
    ply = load_orientations(result_dir).plies[0]
    assert ply.points[:, 2].max() > 1.0 and np.ptp(ply.shear_angle) > 5.0   # curved, sheared
    return ply


# ------------------------------------------------------------------ independent geometry

def unit(v):
    return v / np.linalg.norm(v, axis=1)[:, None]


def frame(points, tri):
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    e1 = unit(b - a)
    n = unit(np.cross(b - a, c - a))
    return e1, np.cross(n, e1), n


def angles(d, points, tri):
    """Angle of d from the first edge about the normal, degrees, modulo 180°."""
    e1, e2, _ = frame(points, tri)
    return np.degrees(np.arctan2(np.einsum("ij,ij->i", d, e2), np.einsum("ij,ij->i", d, e1)))


def line_diff(a, b):
    return np.abs(np.mod(np.asarray(a) - np.asarray(b) + 90.0, 180.0) - 90.0)


def refine(points, tri):
    """Every triangle split into 4 at its edge mid-points (same orientation); the parent of each."""
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
    sub = [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
    m = tri.shape[0]
    pts = np.concatenate([np.stack(s, axis=1) for s in sub]).reshape(-1, 3)
    return pts, np.arange(4 * m * 3).reshape(-1, 3), np.tile(np.arange(m), 4)


def grid(nx, ny, length, width, quads=False, x0=0.0, y0=0.0):
    """Structured mesh of [x0, x0 + length] × [y0, y0 + width] at z = 0, counter-clockwise."""
    x, y = np.meshgrid(np.linspace(x0, x0 + length, nx + 1), np.linspace(y0, y0 + width, ny + 1),
                       indexing="ij")
    pts = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    n00 = (i * (ny + 1) + j).ravel()
    n10, n11, n01 = n00 + ny + 1, n00 + ny + 2, n00 + 1
    if quads:
        return pts, np.column_stack([n00, n10, n11, n01])
    return pts, np.concatenate([np.column_stack([n00, n10, n11]), np.column_stack([n00, n11, n01])])


def flat_ply(name, z=0.0, t0=1.0, nx=12, ny=6, length=60.0, width=30.0):
    """A flat draped ply with analytic per-triangle yarns: warp at θ = 20° + 0.5°·x, weft at
    θ + 90° − γ, γ = 0.3°·x + 0.2°·y (x, y of the triangle's centroid); t = t₀/cos γ."""
    pts, tri = grid(nx, ny, length, width)
    pts[:, 2] = z
    cen = pts[tri].mean(axis=1)
    th, gam = np.radians(20.0 + 0.5 * cen[:, 0]), np.radians(0.3 * cen[:, 0] + 0.2 * cen[:, 1])
    zero = np.zeros_like(th)
    warp = np.column_stack([np.cos(th), np.sin(th), zero])
    weft = np.column_stack([np.cos(th + math.pi / 2 - gam), np.sin(th + math.pi / 2 - gam), zero])
    m = tri.shape[0]
    return PlyOrientation(name=name, points=pts, triangles=tri, parent=np.arange(m), warp=warp,
                          weft=weft, normal=np.tile([0.0, 0.0, 1.0], (m, 1)),
                          shear_angle=np.degrees(gam), thinning=1 / np.cos(gam),
                          thickness=t0 / np.cos(gam), nominal_thickness=t0, warp_angle=20.0)


def containing(ply, xy):
    """Index of the flat ply's triangle holding each point (barycentric test)."""
    p = ply.points[ply.triangles][:, :, :2]
    out = np.full(len(xy), -1)
    for k, q in enumerate(xy):
        v0, v1, v2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], q - p[:, 0]
        det = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
        s = (v2[:, 0] * v1[:, 1] - v2[:, 1] * v1[:, 0]) / det
        t = (v0[:, 0] * v2[:, 1] - v0[:, 1] * v2[:, 0]) / det
        inside = np.flatnonzero((s > 1e-9) & (t > 1e-9) & (s + t < 1 - 1e-9))
        assert inside.size == 1
        out[k] = inside[0]
    return out


def drape_of(*plies):
    return DrapeOrientations(scene="synthetic", time=0.0, source="", plies=list(plies))


def mesh_of(name, points, cells):
    corners = np.full((cells.shape[0], 4), -1)
    corners[:, :cells.shape[1]] = cells
    return StructuralMesh(name=name, points=points, corners=corners,
                          element_ids=np.arange(1, cells.shape[0] + 1))


# ------------------------------------------------------------------ the closest point

def test_closest_point_against_brute_force(draped):
    """Point-to-triangle: never farther than the best of 5000 points sampled on the triangle
    and within a tenth of its distance; the surface search: the minimum over all triangles
    (where it is within max_distance when that is the tighter bound)."""
    rng = np.random.default_rng(1)
    a, b, c = rng.normal(size=(3, 50, 3))
    p = 2.0 * rng.normal(size=(50, 3))
    _, d = closest_points_on_triangles(p, a, b, c)
    u, v = rng.random((2, 5000))
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    samples = a[:, None] + u[:, None] * (b - a)[:, None] + v[:, None] * (c - a)[:, None]
    sampled = np.linalg.norm(samples - p[:, None], axis=2).min(axis=1)
    assert np.all(d <= sampled + 1e-12) and np.all(sampled - d < 1e-1 * np.maximum(d, 1e-2))
    x, tri = draped.points, draped.triangles
    q = x[tri].mean(axis=1) + rng.normal(scale=3.0, size=(tri.shape[0], 3))
    k, _, dist = closest_on_surface(x, tri, q, max_distance=1e9)
    m = tri.shape[0]
    _, every = closest_points_on_triangles(np.repeat(q, m, axis=0), *(np.tile(x[tri[:, i]], (m, 1))
                                                                        for i in range(3)))
    every = every.reshape(m, m)
    assert np.allclose(dist, every.min(axis=1), rtol=0, atol=1e-12)
    assert np.allclose(every[np.arange(m), k], dist, rtol=0, atol=1e-12)
    _, _, near = closest_on_surface(x, tri, q, max_distance=2.0)
    close = dist <= 2.0
    assert 0 < close.sum() < m and np.allclose(near[close], dist[close], rtol=0, atol=1e-12)
    assert np.all(near[~close] > 2.0)


# ------------------------------------------------------------------ (a), (b): a draped result

def test_own_mesh_gives_the_same_angles(draped, result_dir, tmp_path):
    """The draped ply's own mesh (written to .vtu, read back) maps onto itself exactly."""
    path = tmp_path / "own.vtu"
    meshio.write(path, meshio.Mesh(draped.points, [("triangle", draped.triangles)]))
    mesh = read_structural_mesh(path)
    mapped = map_orientations(load_orientations(result_dir), mesh)
    p = mapped.plies[0]
    assert mapped.n_unmapped == 0 and np.array_equal(p.source, np.arange(draped.n_elements))
    assert p.distance.max() < 1e-9
    o = p.orientation
    for d, ref in ((o.warp, draped.warp), (o.weft, draped.weft)):
        assert line_diff(angles(d, o.points, o.triangles),
                         angles(ref, draped.points, draped.triangles)).max() < EXACT
    assert np.allclose(o.thickness, draped.thickness, rtol=1e-14)
    assert np.abs(o.shear_angle - draped.shear_angle).max() < EXACT


def test_finer_mesh_takes_the_containing_element(draped, result_dir, tmp_path):
    """Each triangle of the draped ply split in 4 (the same surface; a .msh file): every small
    triangle gets the angles of the draped triangle it lies in (piecewise constant)."""
    pts, tri, parent = refine(draped.points, draped.triangles)
    path = tmp_path / "fine.msh"
    meshio.write(path, meshio.Mesh(pts, [("triangle", tri)]), file_format="gmsh22", binary=False)
    mesh = read_structural_mesh(path)
    assert mesh.n_elements == 4 * draped.n_elements
    o = map_orientations(load_orientations(result_dir), mesh).orientations().plies[0]
    for d, ref in ((o.warp, draped.warp), (o.weft, draped.weft)):
        # a small triangle is coplanar with its parent: angles in its own frame
        assert line_diff(angles(d, o.points, o.triangles),
                         angles(ref[parent], o.points, o.triangles)).max() < EXACT
    assert np.array_equal(o.parent, draped.parent[parent])


# ------------------------------------------------------------------ (c) rigid motion

def rotation(axis, angle_deg):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = math.radians(angle_deg)
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def test_rigid_motion_rotates_the_directions():
    """A flat ply and a structural quad mesh of its region, both moved by x → R x + T: the
    mapped directions are R times the analytic yarns of the triangle holding each centroid."""
    ply = flat_ply("flat")
    pts, quads = grid(7, 5, 56.0, 27.0, quads=True, x0=1.5, y0=1.3)
    R, T = rotation([1.0, 2.0, 0.5], 50.0), np.array([100.0, -20.0, 35.0])
    moved = PlyOrientation(**{**ply.__dict__, "points": ply.points @ R.T + T,
                              "warp": ply.warp @ R.T, "weft": ply.weft @ R.T,
                              "normal": ply.normal @ R.T})
    mesh = mesh_of("quads", pts @ R.T + T, quads)
    mapped = map_orientations(drape_of(moved), mesh)
    o = mapped.orientations().plies[0]
    src = containing(ply, pts[quads].mean(axis=1)[:, :2])
    owner = mapped.element
    assert np.array_equal(mapped.plies[0].source, src)
    for d, ref in ((o.warp, ply.warp), (o.weft, ply.weft)):
        assert np.abs(d - ref[src[owner]] @ R.T).max() < 1e-12
        assert line_diff(angles(d, o.points, o.triangles),
                         angles(ref[src[owner]], pts, o.triangles)).max() < EXACT
    assert np.allclose(o.thickness, ply.thickness[src[owner]], rtol=1e-14)


# ------------------------------------------------------------------ ply offsets

def test_stack_offsets_find_each_ply():
    """Two flat plies of t = 1.5 at z = ±0.75 (warp 20°+ and a copy turned by 90°), the
    mid-surface mesh at z = 0 with half its elements' node order reversed: each ply's data
    come from its own layer, at distance 0."""
    t = 1.5
    low, high = flat_ply("low", z=-t / 2, t0=t), flat_ply("high", z=t / 2, t0=t)
    turn = rotation([0, 0, 1], 90.0)
    high.warp, high.weft = high.warp @ turn.T, high.weft @ turn.T
    pts, tri = grid(9, 4, 54.0, 24.0, x0=3.2, y0=3.7)
    tri[::2] = tri[::2][:, [0, 2, 1]]
    mapped = map_orientations(drape_of(low, high), mesh_of("mid", pts, tri), tolerance=0.01 * t)
    assert mapped.n_unmapped == 0
    src = containing(low, pts[tri].mean(axis=1)[:, :2])
    for p, ply in zip(mapped.plies, (low, high)):
        assert np.array_equal(p.source, src) and p.distance.max() < 1e-12
        assert np.allclose(p.closest[:, 2], ply.points[0, 2], atol=1e-12)
        o = p.orientation
        assert line_diff(angles(o.warp, pts, tri), angles(ply.warp[src], pts, tri)).max() < EXACT
    assert np.allclose(stack_offsets([low] * 3), [-t, 0.0, t])     # (k − (n − 1)/2) t


# ------------------------------------------------------------------ (d) outside the drape

def test_elements_outside_are_reported(tmp_path):
    """A mesh 10 mm wider than the ply on each side: the elements whose centroid is farther
    than δ from the ply's rectangle are unmapped, counted and left out on request."""
    ply = flat_ply("flat")
    pts, tri = grid(16, 10, 80.0, 50.0, x0=-10.0, y0=-10.0)
    cen = pts[tri].mean(axis=1)
    dx = np.maximum(np.maximum(-cen[:, 0], cen[:, 0] - 60.0), 0.0)
    dy = np.maximum(np.maximum(-cen[:, 1], cen[:, 1] - 30.0), 0.0)
    delta = 2.0
    outside = np.hypot(dx, dy) > delta                  # distance to the rectangle
    mapped = map_orientations(drape_of(ply), mesh_of("wide", pts, tri), tolerance=delta)
    assert np.array_equal(~mapped.plies[0].mapped, outside) and mapped.n_unmapped == outside.sum()
    with pytest.raises(UnmappedElements, match=f"{outside.sum()} of {tri.shape[0]} elements"):
        mapped.orientations()
    with pytest.warns(UnmappedWarning):
        kept = mapped.orientations(allow_unmapped=True)
    assert kept.plies[0].n_elements == tri.shape[0] - outside.sum()
    assert len(write_format(kept, "lsdyna", tmp_path)) == 1


# ------------------------------------------------------------------ (e) through a file

def read_abaqus_axes(path):
    """Per element (ids of the deck) the local 1 axis of the warp and weft layers, from the
    element *DISTRIBUTION data lines."""
    axes, name = {}, None
    for line in path.read_text().splitlines():
        if line.startswith("*"):
            name = None
            if line.upper().startswith("*DISTRIBUTION,") and "LOCATION=ELEMENT" in line.upper():
                name = line.split("NAME=")[1].split(",")[0].strip()
            continue
        if name and not line.startswith(",") and name.endswith(("_WARP_AXES", "_WEFT_AXES")):
            f = line.split(",")
            axes.setdefault(name[-9:-5], {})[int(f[0])] = np.array([float(v) for v in f[1:4]])
    return axes


def test_abaqus_round_trip(tmp_path):
    """A quad mesh (an .inp read by meshio) mapped, written by the Abaqus writer and read back
    (meshio for the mesh, the distributions here): the analytic yarns of the containing
    triangles within 1e-6°."""
    ply = flat_ply("flat")
    pts, quads = grid(5, 3, 50.0, 24.0, quads=True, x0=4.0, y0=2.5)
    meshio.write(tmp_path / "part.inp", meshio.Mesh(pts, [("quad", quads)]))
    mesh = read_structural_mesh(tmp_path / "part.inp")
    mapped = map_orientations(drape_of(ply), mesh)
    path, = write_format(mapped.orientations(), "abaqus", tmp_path)
    assert path.name == "synthetic_on_part.inp"
    deck = meshio.read(path, file_format="abaqus")
    tri = np.concatenate([c.data for c in deck.cells])
    axes = read_abaqus_axes(path)
    src = containing(ply, pts[quads].mean(axis=1)[:, :2])[mapped.element]
    for layer, ref in (("WARP", ply.warp), ("WEFT", ply.weft)):
        read = np.array([axes[layer][e] for e in sorted(axes[layer])])
        assert line_diff(angles(read, deck.points, tri), angles(ref[src], pts, tri)).max() < WRITTEN


# ------------------------------------------------------------------ NASTRAN reader

BULK = f"""$ a plate in three field formats
BEGIN BULK
GRID           1              0.      0.      0.
GRID,2,,10.,0.,0.
GRID*   {3:>16}{"":16}{"10.0":>16}{"5.0":>16}
*       {"0.0":>16}
GRID           4       0      0.     5.0      0.
GRID           5             20.      0.  .25-1
CQUAD4        11       1       1       2       3       4
CTRIA3* {12:>16}{1:>16}{2:>16}{5:>16}
*       {3:>16}
ENDDATA
"""


def test_nastran_bulk_mesh(tmp_path):
    (tmp_path / "plate.bdf").write_text(BULK)
    mesh = read_structural_mesh(tmp_path / "plate.bdf")
    assert np.allclose(mesh.points, [[0, 0, 0], [10, 0, 0], [10, 5, 0], [0, 5, 0], [20, 0, 0.025]])
    assert mesh.element_ids.tolist() == [11, 12]
    assert mesh.corners.tolist() == [[0, 1, 2, 3], [1, 4, 2, -1]]
    tri, owner = mesh.triangles()
    assert tri.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2]] and owner.tolist() == [0, 0, 1]


# ------------------------------------------------------------------ CLI

def test_cli_onto(draped, result_dir, tmp_path, capsys):
    own = tmp_path / "own.vtu"
    meshio.write(own, meshio.Mesh(draped.points, [("triangle", draped.triangles)]))
    m = draped.n_elements
    partly = tmp_path / "partly.vtu"            # the ply's mesh and a copy 100 mm above it
    meshio.write(partly, meshio.Mesh(np.concatenate([draped.points, draped.points + [0.0, 0.0, 100.0]]),
                                     [("triangle", np.concatenate([draped.triangles,
                                                                   draped.triangles + len(draped.points)]))]))
    out = tmp_path / "out"
    assert main(["export", str(result_dir), "-f", "nastran", "--onto", str(own), "-o", str(out), "-q"]) == 0
    assert (out / "map_one_ply_on_own.bdf").is_file()
    assert main(["export", str(result_dir), "-f", "vtu", "--onto", str(partly), "-o", str(out), "-q"]) == 2
    assert f"{m} of {2 * m} elements of partly unmapped" in capsys.readouterr().err
    assert not (out / "map_one_ply_on_partly_bias.vtu").exists()
    assert main(["export", str(result_dir), "-f", "vtu", "--onto", str(partly), "--tolerance", "0.5",
                 "--allow-unmapped", "-o", str(out), "-q"]) == 0
    assert f"warning: ply bias: {m} of {2 * m}" in capsys.readouterr().err
    assert meshio.read(out / "map_one_ply_on_partly_bias.vtu").cells[0].data.shape[0] == m
    paths = export_result(result_dir, "calculix", output=out, onto=own)
    assert paths == [out / "map_one_ply_on_own_ccx.inp"]


# ------------------------------------------------------------------ one composite section per element

def two_ply_drape(draped):
    """The draped ply and a second one on the same surface with its yarns turned by 90°
    (warp along the first's weft): a stack of two different plies."""
    cross = PlyOrientation(**{**draped.__dict__, "name": "cross", "warp": draped.weft,
                              "weft": -draped.warp, "nominal_thickness": 0.8,
                              "thickness": 0.8 * draped.thinning})
    return drape_of(draped, cross)


def own_bulk_mesh(draped, path):
    """The draped ply's own mesh as NASTRAN small-field bulk data with scattered numbers:
    node k is 101 + 3k, element j is 5000 + 7j."""
    nid, eid = 101 + 3 * np.arange(len(draped.points)), 5000 + 7 * np.arange(draped.n_elements)
    lines = ["BEGIN BULK"]
    lines += [f"GRID,{i},,{x:.17g},{y:.17g},{z:.17g}" for i, (x, y, z) in zip(nid, draped.points)]
    lines += [f"CTRIA3,{e},1,{a},{b},{c}" for e, (a, b, c) in zip(eid, nid[draped.triangles])]
    path.write_text("\n".join(lines + ["ENDDATA"]) + "\n")
    return nid, eid


def read_composite_inp(path):
    """Nodes {id: x}, elements {id: node ids} and per element the section's lines
    [(thickness, orientation name)], orientations {name: a} of a composite .inp deck."""
    nodes, elems, sections, orient = {}, {}, {}, {}
    block, name = None, None
    for line in path.read_text().splitlines():
        if line.startswith("**"):
            continue
        if line.startswith("*"):
            kw = line.split(",")[0].strip().upper()
            opts = dict(p.strip().split("=") for p in line.split(",")[1:] if "=" in p)
            block, name = kw, opts.get("NAME", opts.get("ELSET"))
            if kw == "*SHELL SECTION":
                sections[int(name[1:])] = []
            continue
        f = [v.strip() for v in line.split(",")]
        if block == "*NODE":
            nodes[int(f[0])] = np.array([float(v) for v in f[1:4]])
        elif block == "*ELEMENT":
            elems[int(f[0])] = [int(v) for v in f[1:4]]          # the corners of S3 / S6
        elif block == "*ORIENTATION" and name not in orient:
            orient[name] = np.array([float(v) for v in f[:3]])
        elif block == "*SHELL SECTION":
            sections[int(name[1:])].append((float(f[0]), f[3]))
    return nodes, elems, sections, orient


def large_cards(path):
    """Cards of large-field bulk data: a name ending in '*' in columns 1-8, four fields of 16
    columns a line, continuation lines starting with '*' (the NASTRAN card format)."""
    cards = []
    for line in path.read_text().splitlines():
        if line.startswith("$") or not line.strip() or line.startswith(("BEGIN", "ENDDATA")):
            continue
        fields = [line[8 + 16 * k:24 + 16 * k].strip() for k in range(4)]
        if line.startswith("*"):
            cards[-1][1].extend(fields)
        else:
            cards.append((line[:8].strip().rstrip("*"), fields))
    return cards


def test_composite_decks_give_the_per_ply_angles(draped, tmp_path):
    """Two plies mapped onto the first's own mesh (a NASTRAN file with scattered numbers):
    every composite deck read back has, per element, the user's element and node numbers and
    the sub-plies warp₀, weft₀, warp₁, weft₁ at the angles of the per-ply export (1e-6°),
    each half its ply's draped thickness."""
    nid, eid = own_bulk_mesh(draped, tmp_path / "part.bdf")
    mapped = map_orientations(two_ply_drape(draped), read_structural_mesh(tmp_path / "part.bdf"))
    assert mapped.n_unmapped == 0
    per_ply = mapped.orientations().plies
    ref = np.column_stack([a for p in per_ply for a in edge_angles(p)])          # (m, 4)
    half = np.column_stack([0.5 * p.thickness for p in per_ply for _ in (0, 1)])
    conn = nid[draped.triangles]
    layup = composite_layup(mapped)
    assert layup.layers == ["BIAS_WARP", "BIAS_WEFT", "CROSS_WARP", "CROSS_WEFT"]
    for dialect in ("abaqus", "calculix"):
        path, = write_composite(layup, dialect, tmp_path, "part", "test")
        nodes, elems, sections, orient = read_composite_inp(path)
        assert sorted(elems) == eid.tolist() and sorted(sections) == eid.tolist()
        assert np.array_equal([elems[e] for e in eid], conn)
        for j, e in enumerate(eid):
            x = np.array([nodes[i] for i in elems[e]])
            e1, e2, _ = frame(x, np.array([[0, 1, 2]]))
            a = np.array([orient[name] for _, name in sections[e]])
            psi = np.degrees(np.arctan2(a @ e2[0], a @ e1[0]))
            assert line_diff(psi, ref[j]).max() < WRITTEN
            assert np.allclose([t for t, _ in sections[e]], half[j], rtol=1e-12)
    cards = large_cards(write_composite(layup, "nastran", tmp_path, "part", "test")[0])
    grids = {int(f[0]): [float(v.replace("E", "e")) for v in f[2:5]] for k, f in cards if k == "GRID"}
    assert sorted(grids) == nid.tolist() and np.allclose([grids[i] for i in nid], draped.points)
    tria = {int(f[0]): f for k, f in cards if k == "CTRIA3"}
    pcomp = {int(f[0]): f for k, f in cards if k == "PCOMP"}
    assert sorted(tria) == sorted(pcomp) == eid.tolist()
    for j, e in enumerate(eid):
        assert [int(v) for v in tria[e][2:5]] == conn[j].tolist() and float(tria[e][5]) == 0.0
        layers = np.array(pcomp[e][8:]).reshape(-1, 4)          # MID, T, THETA, SOUT
        assert line_diff(layers[:, 2].astype(float), ref[j]).max() < WRITTEN
        assert np.allclose(layers[:, 1].astype(float), half[j], rtol=1e-9)
        assert float(pcomp[e][1]) == pytest.approx(-0.5 * half[j].sum(), rel=1e-9)   # Z0 = −T/2
    lines = write_composite(layup, "lsdyna", tmp_path, "part", "test")[0].read_text().splitlines()
    start = lines.index("*ELEMENT_SHELL_COMPOSITE") + 2
    for j, e in enumerate(eid):
        head, *layer_cards = lines[start + 3 * j:start + 3 * j + 3]
        f = [int(head[k:k + 8]) for k in range(0, 48, 8)]
        assert f[0] == e and f[2:5] == conn[j].tolist() and f[5] == f[4]
        b = [float(card[k + 20:k + 30]) for card in layer_cards for k in (0, 40)]
        t = [float(card[k + 10:k + 20]) for card in layer_cards for k in (0, 40)]
        assert line_diff(b, ref[j]).max() < WRITTEN and np.allclose(t, half[j], rtol=1e-6)


def test_composite_needs_every_ply(tmp_path):
    """An element outside a ply: an error, or with allow_unmapped its section without that ply."""
    low, high = flat_ply("low", z=-0.5), flat_ply("high", z=0.5, length=30.0)
    pts, tri = grid(6, 3, 60.0, 30.0)
    mapped = map_orientations(drape_of(low, high), mesh_of("mid", pts, tri), tolerance=0.5)
    outside = ~mapped.plies[1].mapped
    assert 0 < outside.sum() < tri.shape[0] and mapped.plies[0].mapped.all()
    with pytest.raises(UnmappedElements):
        composite_layup(mapped)
    with pytest.warns(UnmappedWarning):
        layup = composite_layup(mapped, allow_unmapped=True)
    path, = write_composite(layup, "calculix", tmp_path, "mid", "test")
    _, _, sections, _ = read_composite_inp(path)
    assert [len(sections[e]) for e in range(1, tri.shape[0] + 1)] == list(np.where(outside, 2, 4))


def test_cli_composite(draped, result_dir, tmp_path):
    own = tmp_path / "own.vtu"
    meshio.write(own, meshio.Mesh(draped.points, [("triangle", draped.triangles)]))
    out = tmp_path / "out"
    assert main(["export", str(result_dir), "-f", "lsdyna", "--onto", str(own), "--composite",
                 "-o", str(out), "-q"]) == 0
    assert (out / "map_one_ply_on_own_composite.k").is_file()
    assert main(["export", str(result_dir), "-f", "vtu", "--onto", str(own), "--composite",
                 "-o", str(out), "-q"]) == 2


# ------------------------------------------------------------------ CalculiX: a laminate's A11

E1, E2, NU12, G12 = 40000.0, 4000.0, 0.25, 1500.0      # MPa, a unidirectional yarn material


def reduced_q11(theta_deg):
    """Q̄11(θ) = Q11 c⁴ + 2 (Q12 + 2 Q66) s² c² + Q22 s⁴ of a lamina turned by θ (plane stress,
    Q11 = E1/(1 − ν12 ν21), Q22 = E2/(…), Q12 = ν12 E2/(…), Q66 = G12, ν21 = ν12 E2/E1)."""
    c, s = math.cos(math.radians(theta_deg)), math.sin(math.radians(theta_deg))
    d = 1.0 - NU12 * NU12 * E2 / E1
    return E1 / d * c**4 + 2.0 * (NU12 * E2 / d + 2.0 * G12) * s**2 * c**2 + E2 / d * s**4


def uniform_ply(name, z, angle, t, length, width):
    """A flat ply at height z, warp at `angle` from x, weft at angle + 90°, unsheared."""
    pts, tri = grid(6, 3, length + 20.0, width + 20.0, x0=-10.0, y0=-10.0)
    pts[:, 2] = z
    m, a = tri.shape[0], math.radians(angle)
    return PlyOrientation(name=name, points=pts, triangles=tri, parent=np.arange(m),
                          warp=np.tile([math.cos(a), math.sin(a), 0.0], (m, 1)),
                          weft=np.tile([-math.sin(a), math.cos(a), 0.0], (m, 1)),
                          normal=np.tile([0.0, 0.0, 1.0], (m, 1)), shear_angle=np.zeros(m),
                          thinning=np.ones(m), thickness=np.full(m, t), nominal_thickness=t,
                          warp_angle=angle)


def test_calculix_laminate_stiffness(tmp_path):
    """Two woven plies, warp at 30° and at 120° (sub-plies 30/120/120/30: symmetric, B = 0),
    mapped onto a flat mid-surface mesh of quadrilaterals and triangles; the composite
    CalculiX deck run with every node at u = (ε x, 0, 0): the stored energy is
    U = ½ A11 ε² L W with A11 = Σ Q̄11(θ_k) t_k (classical laminate theory), to 1e-4."""
    if shutil.which("ccx") is None:
        pytest.skip("CalculiX (Debian package calculix-ccx) is not installed")
    t, length, width, eps = 0.5, 40.0, 10.0, 0.01
    drape = drape_of(uniform_ply("low", -t / 2, 30.0, t, length, width),
                     uniform_ply("high", t / 2, 120.0, t, length, width))
    pts, quads = grid(8, 2, length, width, quads=True)
    half = quads[:8]                                   # the first 8 quadrilaterals as triangles
    cells = np.full((quads.shape[0] + half.shape[0], 4), -1)
    cells[:quads.shape[0] - 8] = quads[8:]
    cells[quads.shape[0] - 8:, :3] = np.concatenate([half[:, [0, 1, 2]], half[:, [0, 2, 3]]])
    mesh = StructuralMesh(name="plate", points=pts, corners=cells,
                          element_ids=np.arange(1, cells.shape[0] + 1))
    layup = composite_layup(map_orientations(drape, mesh, tolerance=0.01 * t))
    path, = write_composite(layup, "calculix", tmp_path, "plate", "test")
    nodes, _, sections, _ = read_composite_inp(path)
    assert all(len(s) == 4 for s in sections.values())
    g = 10.0 * E1                                      # G13 = G23: no part of the membrane state
    deck = path.read_text() + "\n".join(
        ["*MATERIAL, NAME=YARN", "*ELASTIC, TYPE=ENGINEERING CONSTANTS",
         f"{E1}, {E2}, {E2}, {NU12}, 0., 0., {G12}, {g},", f"{g}, 0.", "*STEP", "*STATIC",
         "*BOUNDARY"] + [f"{i}, 1, 1, {eps * x[0]:.15g}\n{i}, 2, 3, 0." for i, x in nodes.items()]
        + ["*EL PRINT, ELSET=LAMINATE, TOTALS=ONLY", "ELSE", "*END STEP"]) + "\n"
    (tmp_path / "laminate.inp").write_text(deck)
    proc = subprocess.run(["ccx", "laminate"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0 and "*ERROR" not in proc.stdout, proc.stdout[-3000:]
    dat = (tmp_path / "laminate.dat").read_text()
    energy = float(re.search(r"total internal energy for set LAMINATE.*\n\s*\n\s*(\S+)", dat).group(1))
    a11 = sum(reduced_q11(th) * t / 2 for th in (30.0, 120.0, 120.0, 30.0))
    assert energy == pytest.approx(0.5 * a11 * eps**2 * length * width, rel=1e-4)
    assert abs(a11 / (t * reduced_q11(0.0) + t * reduced_q11(90.0)) - 1.0) > 0.05   # the angles matter
