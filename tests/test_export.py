"""Export of draped orientations (docs/export.md): the directions against the solver's own shear
angle, every written file read back (meshio where it reads the format, otherwise a reader written
here from the format's definition) to the same angles within 1e-6°, and the CLI verb.

The result is a short run of two plies pulled at 45° and 30° (one P1 ply, one P2 bending ply
lifted out of plane), made once per session.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest
from scipy.spatial import cKDTree

from fenicsx_drape.cli import main
from fenicsx_drape.export.formats import FORMATS, export_result, write_format
from fenicsx_drape.export.orientations import (MIDSIDE_FIELD, DrapeOrientations, load_orientations,
                                               ply_orientation)
from fenicsx_drape.post.reading import load_result
from fenicsx_drape.run import run_scene

ANGLE_TOL = 1e-6     # degrees

SCENE = """
[scene]
name = "export_two_ply"

[material.fabric]
areal_density = 6.3e-10
thickness = 1.3
C11 = 10000.0
C22 = 10000.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]

[material.stiff]
areal_density = 6.3e-10
thickness = 1.0
C11 = 10000.0
C22 = 10000.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]
D11 = 0.05
D22 = 0.02

[[ply]]
name = "bias45"
material = "fabric"
size = [60.0, 20.0]
warp_angle = 45.0
mesh = { kind = "aligned", size = 4.0, degree = 1 }

[[ply]]
name = "bias30"
material = "stiff"
size = [60.0, 20.0]
z = 1.3
warp_angle = 30.0
mesh = { kind = "aligned", size = 5.0, degree = 2 }

[[clamp]]
name = "fixed45"
ply = "bias45"
box = { xmin = -1.0, xmax = 0.01 }
displacement = [0.0, 0.0, 0.0]

[[clamp]]
name = "moving45"
ply = "bias45"
box = { xmin = 59.99, xmax = 61.0 }
displacement = [10.0, 0.0, 0.0]
ramp = "smooth"

[[clamp]]
name = "fixed30"
ply = "bias30"
box = { xmin = -1.0, xmax = 0.01 }
displacement = [0.0, 0.0, 0.0]

[[clamp]]
name = "moving30"
ply = "bias30"
box = { xmin = 59.99, xmax = 61.0 }
displacement = [10.0, 0.0, 5.0]
ramp = "smooth"

[solver]
end_time = 0.02
time_step_safety = 0.9
tension_stiffness_scaling = 0.001

[output]
directory = "unused"
frames = 2
fields = ["displacement", "shear_angle"]
"""


@pytest.fixture(scope="session")
def result_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("export_run")
    scene = d / "two_ply.toml"
    scene.write_text(SCENE)
    run_scene(str(scene), output=d / "result", log=lambda *a, **k: None)
    return d / "result"


@pytest.fixture(scope="session")
def drape(result_dir):
    return load_orientations(result_dir)


# ------------------------------------------------------------------ independent geometry

def frame(points, tri):
    """First-edge frame of triangles, computed here from the nodes read back."""
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    e1 = (b - a) / np.linalg.norm(b - a, axis=1)[:, None]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1)[:, None]
    return e1, np.cross(n, e1), n


def angle_of(d, e1, e2):
    return np.degrees(np.arctan2(np.einsum("ij,ij->i", d, e2), np.einsum("ij,ij->i", d, e1)))


def line_diff(a, b):
    """Difference of two line angles (degrees) modulo 180°, in [−90°, 90°)."""
    return np.mod(np.asarray(a) - np.asarray(b) + 90.0, 180.0) - 90.0


def all_points(drape):
    return np.concatenate([p.points for p in drape.plies])


def all_cells(drape):
    out, off = [], 0
    for p in drape.plies:
        out.append(p.triangles + off)
        off += p.points.shape[0]
    return np.concatenate(out)


def all_of(drape, name):
    return np.concatenate([getattr(p, name) for p in drape.plies])


# ------------------------------------------------------------------ the orientations

def test_directions_give_the_solvers_shear_angle(result_dir, drape):
    """On the P1 ply F is constant per cell: asin(f1·f2) from the exported directions is the
    solver's own cell shear angle, computed at its quadrature points."""
    res = load_result(result_dir)
    ply = drape.plies[0]
    solver_gamma = res["plies"][0]["cell"]["shear_angle"][ply.parent]
    assert np.abs(ply.shear_angle - solver_gamma).max() < 1e-8
    assert np.abs(ply.shear_angle).max() > 10.0          # a sheared state, not the flat one
    for p in drape.plies:
        assert np.allclose(np.linalg.norm(p.warp, axis=1), 1.0)
        assert np.abs(np.einsum("ij,ij->i", p.warp, p.normal)).max() < 1e-12   # tangent
        assert np.abs(np.einsum("ij,ij->i", p.weft, p.normal)).max() < 1e-12
        res_ply = next(q for q in res["plies"] if q["name"] == p.name)
        if p.n_elements != res_ply["cells"].shape[0]:
            continue        # a P2 ply's sub-triangles: t = t0/J at their centroids (sphere test)
        # volume of each element (a P1 cell, or the vertex triangle of a P2 cell): t A = t0 A0
        x = p.points[p.triangles]
        area = 0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1)
        X = res_ply["X"][p.triangles]
        area0 = 0.5 * np.linalg.norm(np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]), axis=1)
        assert np.allclose(p.thickness * area, p.nominal_thickness * area0, rtol=1e-12)
    assert drape.plies[1].points[:, 2].max() > 2.0       # the second ply left its plane


# ------------------------------------------------------------------ Abaqus / CalculiX

def inp_blocks(path):
    """Keyword blocks of an .inp file: [(keyword, {param: value}, [data lines])]."""
    blocks = []
    for line in path.read_text().splitlines():
        if line.startswith("**") or not line.strip():
            continue
        if line.startswith("*"):
            head = [s.strip() for s in line[1:].split(",")]
            params = {}
            for s in head[1:]:
                k, _, v = s.partition("=")
                params[k.strip().upper()] = v.strip()
            blocks.append((head[0].upper(), params, []))
        else:
            blocks[-1][2].append([s.strip() for s in line.split(",")])
    return blocks


def read_inp(path):
    """Nodes, elements and per element and layer the local 1 axis and the thickness."""
    nodes, elems, orient, dist, sections = {}, {}, {}, {}, []
    for kw, params, data in inp_blocks(path):
        if kw == "NODE":
            nodes.update({int(r[0]): np.array([float(v) for v in r[1:4]]) for r in data})
        elif kw == "ELEMENT":
            elems.update({int(r[0]): [int(v) for v in r[1:]] for r in data})
        elif kw == "DISTRIBUTION":
            dist[params["NAME"]] = {int(r[0]): np.array([float(v) for v in r[1:]])
                                    for r in data if r[0]}
        elif kw == "ORIENTATION":
            first = data[0]
            orient[params["NAME"]] = (first[0] if len(first) == 1
                                      else np.array([float(v) for v in first]))
        elif kw == "SHELL SECTION":
            sections.append((params, data))
    layers = {}         # element → [(a vector, layer thickness), ...]
    elsets = {}
    for kw, params, data in inp_blocks(path):
        if kw == "ELSET":
            elsets[params["ELSET"]] = [int(r[0]) for r in data]
        elif kw == "ELEMENT":
            elsets.setdefault(params["ELSET"], []).extend(int(r[0]) for r in data)
    for params, data in sections:
        thick = dist.get(params.get("SHELL THICKNESS"))
        for e in elsets[params["ELSET"]]:
            rows = []
            scale = 1.0
            if thick is not None:
                nominal = sum(float(r[0]) for r in data)
                scale = thick[e][0] / nominal
            for r in data:
                o = orient[r[3]]
                a = dist[o][e][:3] if isinstance(o, str) else o[:3]
                rows.append((a, float(r[0]) * scale))
            layers[e] = rows
    return nodes, elems, layers


@pytest.mark.parametrize("dialect", ["abaqus", "calculix"])
def test_inp_round_trip(drape, tmp_path, dialect):
    path, = write_format(drape, dialect, tmp_path)
    nodes, elems, layers = read_inp(path)
    ids = sorted(elems)
    pts = np.array([nodes[i] for i in sorted(nodes)])
    index = {i: k for k, i in enumerate(sorted(nodes))}
    conn = np.array([[index[n] for n in elems[e]] for e in ids])
    tri = conn[:, :3]
    assert np.allclose(pts[tri], all_points(drape)[all_cells(drape)], atol=1e-12)
    if dialect == "calculix":        # S6: mid-side nodes at the edge mid-points
        for k, (i, j) in zip((3, 4, 5), ((0, 1), (1, 2), (2, 0))):
            assert np.allclose(pts[conn[:, k]], 0.5 * (pts[tri[:, i]] + pts[tri[:, j]]), atol=1e-12)
    e1, e2, _ = frame(pts, tri)
    warp = np.array([layers[e][0][0] for e in ids])
    weft = np.array([layers[e][1][0] for e in ids])
    for read, true in ((warp, all_of(drape, "warp")), (weft, all_of(drape, "weft"))):
        err = line_diff(angle_of(read, e1, e2), angle_of(true, e1, e2))
        assert np.abs(err).max() < ANGLE_TOL
    half = np.array([[layers[e][0][1], layers[e][1][1]] for e in ids])
    assert np.allclose(half, 0.5 * all_of(drape, "thickness")[:, None], rtol=1e-12)
    if dialect == "abaqus":          # meshio reads the S3 deck
        m = meshio.read(path, file_format="abaqus")
        assert np.allclose(m.points, all_points(drape), atol=1e-12)
        assert np.array_equal(np.concatenate([c.data for c in m.cells]), all_cells(drape))


# ------------------------------------------------------------------ LS-DYNA

def fields(line, widths):
    out, pos = [], 0
    for w in widths:
        out.append(line[pos:pos + w].strip())
        pos += w
    return out


def read_keyword(path):
    """*NODE (I8, 3E16) and *ELEMENT_SHELL_COMPOSITE (10 I8; MID, THICK, B, _ ×2 in 10 columns)."""
    nodes, elems, block = {}, [], None
    lines = [l for l in path.read_text().splitlines() if not l.startswith("$")]
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("*"):
            block = line.strip().upper()
            i += 1
            continue
        if block == "*NODE":
            f = fields(line, [8, 16, 16, 16])
            nodes[int(f[0])] = np.array([float(v) for v in f[1:]])
        elif block == "*ELEMENT_SHELL_COMPOSITE":
            f = fields(line, [8] * 6)
            g = fields(lines[i + 1], [10] * 7)
            elems.append((int(f[0]), int(f[1]), [int(v) for v in f[2:6]],
                          float(g[1]), float(g[2]), float(g[5]), float(g[6])))
            i += 1
        i += 1
    return nodes, elems


def test_lsdyna_round_trip(drape, tmp_path):
    path, = write_format(drape, "lsdyna", tmp_path)
    nodes, elems = read_keyword(path)
    pts = np.array([nodes[i] for i in sorted(nodes)])
    assert np.allclose(pts, all_points(drape), rtol=1e-12, atol=1e-12)
    conn = np.array([e[2] for e in elems]) - 1
    assert np.array_equal(conn[:, 3], conn[:, 2])          # triangles: N4 = N3
    tri = conn[:, :3]
    assert np.array_equal(tri, all_cells(drape))
    e1, e2, _ = frame(pts, tri)
    b1 = np.array([e[4] for e in elems])
    b2 = np.array([e[6] for e in elems])
    assert np.abs(line_diff(b1, angle_of(all_of(drape, "warp"), e1, e2))).max() < ANGLE_TOL
    assert np.abs(line_diff(b2, angle_of(all_of(drape, "weft"), e1, e2))).max() < ANGLE_TOL
    t = np.array([[e[3], e[5]] for e in elems])
    assert np.allclose(t, 0.5 * all_of(drape, "thickness")[:, None], rtol=1e-6)


# ------------------------------------------------------------------ NASTRAN

def read_bulk(path):
    """Bulk data cards in small (8-column) or large (16-column, '*' continuation) fields."""
    cards, cur = [], None
    for line in path.read_text().splitlines():
        if line.startswith("$") or line.startswith(("BEGIN", "ENDDATA")) or not line.strip():
            continue
        if line.startswith("*"):
            cur[1].extend(fields(line[8:].ljust(64), [16] * 4))
            continue
        name = line[:8].strip()
        if name.endswith("*"):
            cur = (name[:-1], fields(line[8:].ljust(64), [16] * 4))
        else:
            cur = (name, fields(line[8:].ljust(64), [8] * 8))
        cards.append(cur)
    return cards


def test_nastran_round_trip(drape, tmp_path):
    path, = write_format(drape, "nastran", tmp_path)
    cards = read_bulk(path)
    grids = {int(f[0]): np.array([float(v) for v in f[2:5]]) for n, f in cards if n == "GRID"}
    tria = [f for n, f in cards if n == "CTRIA3"]
    pcomp = {int(f[0]): f for n, f in cards if n == "PCOMP"}
    pts = np.array([grids[i] for i in sorted(grids)])
    assert np.allclose(pts, all_points(drape), rtol=1e-12, atol=1e-12)
    tri = np.array([[int(v) for v in f[2:5]] for f in tria]) - 1
    assert np.array_equal(tri, all_cells(drape))
    theta = np.array([float(f[5]) for f in tria])
    assert all("." in f[5] for f in tria)                   # THETA, not an MCID
    layers = [pcomp[int(f[1])] for f in tria]
    t1 = np.array([float(p[8 + 1]) for p in layers])
    th1 = np.array([float(p[8 + 2]) for p in layers])
    th2 = np.array([float(p[12 + 2]) for p in layers])
    e1, e2, _ = frame(pts, tri)
    assert np.abs(line_diff(theta + th1, angle_of(all_of(drape, "warp"), e1, e2))).max() < ANGLE_TOL
    assert np.abs(line_diff(theta + th2, angle_of(all_of(drape, "weft"), e1, e2))).max() < ANGLE_TOL
    # the weft layer's angle from the warp is 90° − γ
    assert np.abs(th2 - (90.0 - all_of(drape, "shear_angle"))).max() < ANGLE_TOL
    assert np.allclose(t1, 0.5 * all_of(drape, "thickness"), rtol=1e-12)
    m = meshio.read(path, file_format="nastran")      # meshio reads the GRID* nodes
    assert np.allclose(m.points, all_points(drape), rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------ OpenRadioss

def read_radioss(path):
    """/NODE, /SH3N, /PLY (Δφ) and /DRAPE slices (thinning, θ) of the include file."""
    nodes, elems, plies, drapes = {}, {}, {}, {}
    block, lines = None, path.read_text().splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("#"):
            i += 1
            continue
        if line.startswith("/"):
            block = line.strip().split("/")[1:]
            if block[0] in ("PLY", "DRAPE", "PART", "GRSH3N"):
                i += 1                                      # title line
            data_row = 0
            i += 1
            continue
        if block[0] == "NODE":
            f = fields(line, [10, 20, 20, 20])
            nodes[int(f[0])] = np.array([float(v) for v in f[1:]])
        elif block[0] == "SH3N":
            f = fields(line, [10] * 4)
            elems[int(f[0])] = [int(v) for v in f[1:]]
        elif block[0] == "PLY":
            if data_row == 0:
                f = fields(line, [10, 20, 20, 10, 10, 10])
                plies[int(block[1])] = {"t": float(f[1]), "phi": float(f[2])}
            else:
                plies[int(block[1])]["drape"] = int(fields(line, [10])[0])
            data_row += 1
        elif block[0] == "DRAPE":
            f = fields(line, [10, 10, 20, 20, 10, 10])
            g = fields(lines[i + 1], [10, 10, 20, 20, 10, 10])
            assert f[0] == "SH3N" and g[0] == "" and g[1] == ""
            drapes.setdefault(int(block[1]), {})[int(f[1])] = (
                float(f[2]), float(f[3]), float(g[2]), float(g[3]))
            i += 1
        i += 1
    return nodes, elems, plies, drapes


def test_radioss_round_trip(drape, tmp_path):
    path, = write_format(drape, "radioss", tmp_path)
    nodes, elems, plies, drapes = read_radioss(path)
    pts = np.array([nodes[i] for i in sorted(nodes)])
    assert np.allclose(pts, all_points(drape), rtol=1e-12, atol=1e-12)
    for k, ply in enumerate(drape.plies, start=1):
        ids = sorted(drapes[plies[k]["drape"]])
        tri = np.array([elems[e] for e in ids]) - 1
        off = sum(p.points.shape[0] for p in drape.plies[:k - 1])
        assert np.array_equal(tri - off, ply.triangles)
        # the reference direction: V = x projected on each element, angle about its normal
        _, _, n = frame(pts, tri)
        p = np.array([1.0, 0.0, 0.0]) - n[:, [0]] * n
        p /= np.linalg.norm(p, axis=1)[:, None]
        q = np.cross(n, p)
        d = np.array([drapes[plies[k]["drape"]][e] for e in ids])
        phi = plies[k]["phi"]
        assert phi == pytest.approx(ply.warp_angle)
        assert plies[k]["t"] == pytest.approx(ply.nominal_thickness)
        assert np.abs(line_diff(phi + d[:, 1], angle_of(ply.warp, p, q))).max() < ANGLE_TOL
        assert np.abs(line_diff(phi + d[:, 3], angle_of(ply.weft, p, q))).max() < ANGLE_TOL
        assert np.allclose(d[:, 0], ply.thinning, rtol=1e-12) and np.allclose(d[:, 2], ply.thinning, rtol=1e-12)


# ------------------------------------------------------------------ VTU / XDMF (meshio)

@pytest.mark.parametrize("fmt", ["vtu", "xdmf"])
def test_meshio_round_trip(drape, tmp_path, fmt):
    paths = write_format(drape, fmt, tmp_path)
    assert len(paths) == len(drape.plies)
    for path, ply in zip(paths, drape.plies):
        m = meshio.read(path)
        assert np.allclose(m.points, ply.points, atol=0, rtol=1e-15)
        tri = m.cells_dict["triangle"]
        assert np.array_equal(tri, ply.triangles)
        c = {k: v[0] for k, v in m.cell_data.items()}
        e1, e2, _ = frame(m.points, tri)
        for name, d in (("warp", ply.warp), ("weft", ply.weft)):
            assert np.allclose(c[f"{name}_direction"], d, atol=1e-15)
            assert np.abs(line_diff(c[f"{name}_angle_edge"], angle_of(d, e1, e2))).max() < ANGLE_TOL
        assert np.allclose(c["shear_angle"], ply.shear_angle, atol=1e-12)
        assert np.allclose(c["thickness"], ply.thickness, rtol=1e-15)


# ------------------------------------------------------------------ CLI

def test_cli_export(result_dir, tmp_path):
    for fmt in FORMATS:
        assert main(["export", str(result_dir), "--format", fmt, "-o", str(tmp_path / fmt), "-q"]) == 0
        assert any((tmp_path / fmt).iterdir())
    assert main(["export", str(tmp_path / "missing"), "--format", "nastran", "-q"]) == 2
    with pytest.raises(SystemExit):
        main(["export", str(result_dir), "--format", "stl"])


def test_default_directory(result_dir):
    paths = export_result(result_dir, "lsdyna")
    assert paths == [result_dir / "export" / "export_two_ply.k"] and paths[0].is_file()


# ------------------------------------------------------------------ degree 2 on a sphere

SPHERE_R = 50.0       # mm
P2_WARP = 30.0        # degrees, the ply's warp angle
P2_T0 = 1.3           # mm
#: the reference centroids of the 4 sub-triangles of a 6-node cell, barycentric: symmetric in
#: the vertices, so the same set whatever the node order of an element read back
SUB_CENTROIDS = np.array([[4, 1, 1], [1, 4, 1], [1, 1, 4], [2, 2, 2]]) / 6.0


def sphere(P):
    """The azimuthal equidistant map of the plane onto the sphere of radius R about the
    origin: the point at distance r from the z axis goes to polar angle r/R, x = (R sin(r/R)
    X/r, R sin(r/R) Y/r, R cos(r/R)): radial lines keep their length, circles shrink by
    sin(r/R)/(r/R), so the yarns shear."""
    X, Y = P[:, 0], P[:, 1]
    r = np.hypot(X, Y)
    S = SPHERE_R * np.sin(r / SPHERE_R) / r
    return np.stack([S * X, S * Y, SPHERE_R * np.cos(r / SPHERE_R)], axis=1)


def sphere_gradient(P):
    """∂x/∂(X, Y) (m, 3, 2) of :func:`sphere` in closed form: with S(r) = R sin(r/R)/r,
    S' = (r cos(r/R) − R sin(r/R))/r², ∂(S X)/∂X = S + S' X²/r, ∂(S X)/∂Y = S' X Y/r, ...,
    ∂(R cos(r/R))/∂X = −sin(r/R) X/r."""
    X, Y = P[:, 0], P[:, 1]
    r = np.hypot(X, Y)
    S = SPHERE_R * np.sin(r / SPHERE_R) / r
    dS = (r * np.cos(r / SPHERE_R) - SPHERE_R * np.sin(r / SPHERE_R)) / r ** 2
    dX = np.stack([S + dS * X * X / r, dS * X * Y / r, -np.sin(r / SPHERE_R) * X / r], axis=1)
    dY = np.stack([dS * X * Y / r, S + dS * Y * Y / r, -np.sin(r / SPHERE_R) * Y / r], axis=1)
    return np.stack([dX, dY], axis=2)


def p2_grid(x0, x1, y0, y1, n):
    """6-node triangles (vertices, then the mid-side nodes of edges (1, 2), (0, 2), (0, 1)) on
    an n × n grid of squares, each cut along a diagonal; nodes on the (2n + 1)² half-step grid."""
    I, J = np.meshgrid(np.arange(2 * n + 1), np.arange(2 * n + 1), indexing="ij")
    X = np.stack([x0 + (x1 - x0) * I.ravel() / (2 * n), y0 + (y1 - y0) * J.ravel() / (2 * n),
                  np.zeros(I.size)], axis=1)
    cells = []
    for i in range(n):
        for j in range(n):
            for v in (((2 * i, 2 * j), (2 * i + 2, 2 * j), (2 * i, 2 * j + 2)),
                      ((2 * i + 2, 2 * j), (2 * i + 2, 2 * j + 2), (2 * i, 2 * j + 2))):
                mid = [((v[a][0] + v[b][0]) // 2, (v[a][1] + v[b][1]) // 2)
                       for a, b in ((1, 2), (0, 2), (0, 1))]
                cells.append([p * (2 * n + 1) + q for p, q in list(v) + mid])
    return X, np.array(cells)


@pytest.fixture(scope="module")
def sphere_ply():
    """A P2 ply formed onto the sphere: 4 × 4 squares of 10 mm (32 cells) at 5 to 64 mm from
    the pole, every node (vertices and mid-side nodes) placed on the sphere by the map."""
    X, cells = p2_grid(5.0, 45.0, -20.0, 20.0, 4)
    return {"name": "cap", "X": X, "x": sphere(X), "cells": cells}


def sphere_drape(ply):
    o = ply_orientation(ply, warp_angle=P2_WARP, thickness=P2_T0)
    return DrapeOrientations(scene="sphere", time=0.0, source="analytic", plies=[o])


def read_back(fmt, path):
    """Nodes, triangles, the warp and weft directions (unit 3-vectors in each element's plane)
    and the thickness of every element, from the file as written, in the format's own
    convention (the readers above)."""
    if fmt in ("abaqus", "calculix"):
        nodes, elems, layers = read_inp(path)
        index = {i: k for k, i in enumerate(sorted(nodes))}
        ids = sorted(elems)
        tri = np.array([[index[n] for n in elems[e][:3]] for e in ids])
        dirs = [np.array([layers[e][k][0] for e in ids]) for k in (0, 1)]
        t = np.array([layers[e][0][1] + layers[e][1][1] for e in ids])
        return np.array([nodes[i] for i in sorted(nodes)]), tri, dirs[0], dirs[1], t
    if fmt == "lsdyna":
        nodes, elems = read_keyword(path)
        pts = np.array([nodes[i] for i in sorted(nodes)])
        tri = np.array([e[2][:3] for e in elems]) - 1
        psi = [np.array([e[k] for e in elems]) for k in (4, 6)]
        t = np.array([e[3] + e[5] for e in elems])
    elif fmt == "nastran":
        cards = read_bulk(path)
        grids = {int(f[0]): np.array([float(v) for v in f[2:5]]) for n, f in cards if n == "GRID"}
        tria = [f for n, f in cards if n == "CTRIA3"]
        pcomp = {int(f[0]): f for n, f in cards if n == "PCOMP"}
        pts = np.array([grids[i] for i in sorted(grids)])
        tri = np.array([[int(v) for v in f[2:5]] for f in tria]) - 1
        theta = np.array([float(f[5]) for f in tria])
        layers = [pcomp[int(f[1])] for f in tria]
        psi = [theta + np.array([float(p[k]) for p in layers]) for k in (10, 14)]
        t = np.array([float(p[9]) + float(p[13]) for p in layers])
    elif fmt == "radioss":
        nodes, elems, plies, drapes = read_radioss(path)
        pts = np.array([nodes[i] for i in sorted(nodes)])
        ids = sorted(drapes[plies[1]["drape"]])
        tri = np.array([elems[e] for e in ids]) - 1
        d = np.array([drapes[plies[1]["drape"]][e] for e in ids])
        _, _, n = frame(pts, tri)
        p = np.array([1.0, 0.0, 0.0]) - n[:, [0]] * n           # V = x projected, about n
        p /= np.linalg.norm(p, axis=1)[:, None]
        q = np.cross(n, p)
        angles = [np.radians(plies[1]["phi"] + d[:, k]) for k in (1, 3)]
        dirs = [np.cos(a)[:, None] * p + np.sin(a)[:, None] * q for a in angles]
        return pts, tri, dirs[0], dirs[1], plies[1]["t"] * d[:, 0]
    else:                                                          # vtu, xdmf (meshio)
        m = meshio.read(path)
        pts, tri = m.points, m.cells_dict["triangle"]
        c = {k: v[0] for k, v in m.cell_data.items()}
        psi = [c["warp_angle_edge"], c["weft_angle_edge"]]
        t = c["thickness"]
    e1, e2, _ = frame(pts, tri)
    dirs = [np.cos(np.radians(a))[:, None] * e1 + np.sin(np.radians(a))[:, None] * e2 for a in psi]
    return pts, tri, dirs[0], dirs[1], t


def sphere_errors(fmt, ply, tmp_path):
    """Per element read back and per reference point of it (the centroids of the P2 cell's 4
    sub-triangles for a vertex triangle, its own centroid for a sub-triangle): the warp and
    weft angles read back less the closed-form ones, the image of the reference yarn by the
    sphere's gradient at that point projected onto the element's plane, both measured from the
    element's first edge (degrees, modulo 180°); and the thickness read back over the closed
    form t₀/√det(FᵀF) at the element's centroid."""
    path = write_format(sphere_drape(ply), fmt, tmp_path)[0]
    pts, tri, warp, weft, t = read_back(fmt, path)
    n_nodes = ply["x"].shape[0]          # (CalculiX's S6 mid-side nodes come after them)
    assert np.allclose(pts[:n_nodes], ply["x"], rtol=0, atol=1e-9)     # the nodes as given
    X = ply["X"][tri]                                               # (m, 3, 3) reference corners
    vertex_triangles = ply["cells"].shape[1] == 3
    centroids = SUB_CENTROIDS if vertex_triangles else np.full((1, 3), 1.0 / 3.0)
    e1, e2, n = frame(pts, tri)
    th = np.radians(P2_WARP)
    errors = []
    for lam in centroids:
        F = sphere_gradient(np.einsum("k,mki->mi", lam, X))
        for read, a in ((warp, (np.cos(th), np.sin(th))), (weft, (-np.sin(th), np.cos(th)))):
            exact = F @ np.array(a)
            exact -= np.einsum("ij,ij->i", exact, n)[:, None] * n
            errors.append(line_diff(angle_of(read, e1, e2), angle_of(exact, e1, e2)))
    F = sphere_gradient(X.mean(axis=1))
    thickness_ratio = t * np.sqrt(np.linalg.det(np.einsum("mki,mkj->mij", F, F))) / P2_T0
    return np.abs(np.array(errors)).max(), thickness_ratio


@pytest.mark.parametrize("fmt", ["abaqus", "calculix", "lsdyna", "nastran", "radioss", "vtu", "xdmf"])
def test_p2_ply_exports_the_fibre_angle_of_each_sub_triangle(sphere_ply, tmp_path, fmt):
    """A P2 ply formed onto a sphere (positions set by the map, no run) is exported as 4 linear
    triangles per cell whose warp and weft angles, read back in the format's convention, are the
    closed-form ones at each sub-triangle's centroid within 0.5° (measured: 0.124°, the P2
    interpolation's error of F there), and its thickness t₀/J there within 1% (measured 0.31%).
    The same positions exported on the vertex triangles (the chords of the cells, what a result
    holding vertex positions only gives) miss the closed-form angles at those points by up to
    2.85° (and the thickness at the cell's centroid by 2.9%)."""
    new_error, ratio = sphere_errors(fmt, sphere_ply, tmp_path / "p2")
    vertices = {**sphere_ply, "cells": sphere_ply["cells"][:, :3]}
    old_error, _ = sphere_errors(fmt, vertices, tmp_path / "vertex")
    assert new_error < 0.5
    assert old_error > 2.5
    assert np.abs(ratio - 1.0).max() < 1e-2


def test_p2_cells_from_the_midside_field(sphere_ply):
    """A result mesh of 3-node cells with the cell field of the mid-side positions (one (m, 9)
    field, as a result holds it, or nine scalar ones) is rebuilt as the 6-node mesh (one node per
    edge, shared by its cells: the exported mesh is conforming) and exports what the 6-node mesh
    does; without the field it is the vertex triangles."""
    cells = sphere_ply["cells"]
    X, x = sphere_ply["X"], sphere_ply["x"]
    vertices = np.unique(cells[:, :3])
    index = np.full(X.shape[0], -1)
    index[vertices] = np.arange(vertices.size)
    mid = x[cells[:, 3:]].reshape(-1, 9)
    result = {"name": "cap", "X": X[vertices], "x": x[vertices], "cells": index[cells[:, :3]]}
    full = ply_orientation(sphere_ply, warp_angle=P2_WARP, thickness=P2_T0)
    for fields in ({MIDSIDE_FIELD: mid}, {f"{MIDSIDE_FIELD}_{k}": mid[:, k] for k in range(9)}):
        rebuilt = ply_orientation({**result, "cell": fields}, warp_angle=P2_WARP, thickness=P2_T0)
        assert rebuilt.points.shape[0] == np.unique(cells).size          # vertices + edges
        assert rebuilt.n_elements == 4 * cells.shape[0]
        assert np.array_equal(rebuilt.points[rebuilt.triangles], full.points[full.triangles])
        for name in ("warp", "weft", "normal", "shear_angle", "thinning"):
            assert np.allclose(getattr(rebuilt, name), getattr(full, name), rtol=0, atol=1e-12)
        assert np.array_equal(rebuilt.parent, full.parent)
    assert ply_orientation(result, warp_angle=P2_WARP, thickness=P2_T0).n_elements == cells.shape[0]


# ------------------------------------------------------------------ degree 2: a formed ply's result

FORMED_WARP = 0.0     # degrees, the demo's
#: the 1-ply hemisphere on P2 (bending; 30 mm cells; the scene itself is P1) drawn 5 mm by the
#: punch
FORMED = ["demos/hemisphere_1ply.toml", "--set", "ply.0.mesh.size=30.0",
          "--set", "ply.0.mesh.degree=2",
          "--set", "solver.end_time=0.01", "--set",
          "tooling.punch_stroke=5.0", "--set", "tooling.punch_gap=0.0", "--set", "output.frames=1",
          "--set", 'output.fields=["displacement", "shear_angle"]',
          "--set", "solver.progress_interval=0.0", "-q"]
#: the 4 sub-triangles of a 6-node cell (nodes 3, 4, 5 on the edges (1, 2), (0, 2), (0, 1)) and
#: their centroids ξ on the reference cell
SUB_NODES = np.array([[0, 5, 4], [5, 1, 3], [4, 3, 2], [3, 4, 5]])
SUB_XI = np.array([[1.0, 1.0], [4.0, 1.0], [1.0, 4.0], [2.0, 2.0]]) / 6.0


@pytest.fixture(scope="module")
def formed_p2(tmp_path_factory):
    d = tmp_path_factory.mktemp("formed_p2") / "result"
    repo = Path(__file__).resolve().parents[1]
    assert main(["run", str(repo / FORMED[0]), *FORMED[1:], "--output", str(d)]) == 0
    return d


def written_p2_positions(result):
    """The ply's last frame as its XDMF file holds it, read here with h5py: the 3-node cells
    (m, 3), the reference (flat mesh at the ply's height z₀) and current positions of the
    vertices, and the cells' mid-side positions (m, 3 edges, 3)."""
    import h5py

    root = ET.parse(result / "ply0.xdmf").getroot()
    last = root.findall(".//Grid[@CollectionType='Temporal']/Grid")[-1]
    z0 = float(root.find("Domain/Information[@Name='reference_height']").get("Value"))
    with h5py.File(result / "ply0.h5", "r") as h5:
        data = lambda el: h5[el.find("DataItem").text.strip().split(":", 1)[1]][...]
        cells = data(next(root.iter("Topology"))).astype(np.int64)
        G = data(next(root.iter("Geometry")))[:, :2]
        u = data(last.find("Attribute[@Name='displacement']"))
        mid = data(last.find("Attribute[@Name='midside_position']")).reshape(-1, 3, 3)
    X = np.column_stack([G, np.full(len(G), z0)])
    return cells, X, np.column_stack([G, np.zeros(len(G))]) + u, mid


def p2_directions(cells, X, x, mid, theta):
    """Corners (m, 4, 3, 3) of every cell's 4 sub-triangles through its written positions, and
    the warp and weft directions F a_α (m, 4, 3) and J = √det(FᵀF) (m, 4) at their centroids
    from the P2 interpolation x(ξ) = Σ_k x_k N_k(ξ) of the cell's 6 positions (reference: the
    vertices and the edge mid-points), N_i = λ_i(2λ_i − 1), N₃ = 4λ₁λ₂, N₄ = 4λ₀λ₂, N₅ = 4λ₀λ₁."""
    edges = cells[:, [1, 2, 0, 2, 0, 1]].reshape(-1, 3, 2)
    X6 = np.concatenate([X[cells], X[edges].mean(axis=2)], axis=1)[:, :, :2]      # (m, 6, 2)
    x6 = np.concatenate([x[cells], mid], axis=1)                                  # (m, 6, 3)
    a = np.radians(theta)
    yarns = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    directions, J = [], []
    for xi, eta in SUB_XI:
        l0, l1, l2 = 1.0 - xi - eta, xi, eta
        # ∂N_k/∂ξ, ∂N_k/∂η
        dN = np.array([[1.0 - 4.0 * l0, 1.0 - 4.0 * l0], [4.0 * l1 - 1.0, 0.0],
                       [0.0, 4.0 * l2 - 1.0], [4.0 * l2, 4.0 * l1],
                       [-4.0 * l2, 4.0 * (l0 - l2)], [4.0 * (l0 - l1), -4.0 * l1]])
        F = np.einsum("mki,kj->mij", x6, dN) @ np.linalg.inv(np.einsum("mki,kj->mij", X6, dN))
        directions.append(np.einsum("mij,aj->mai", F, yarns))
        J.append(np.sqrt(np.linalg.det(np.einsum("mki,mkj->mij", F, F))))
    return x6[:, SUB_NODES], np.stack(directions, axis=1), np.stack(J, axis=1)


@pytest.mark.parametrize("fmt", ["abaqus", "calculix", "lsdyna", "nastran", "radioss", "vtu"])
def test_formed_p2_result_is_exported_on_its_sub_triangles(formed_p2, tmp_path, fmt):
    """A P2 ply's result (a short hemisphere draw) holds its mid-side positions, so the export
    writes the 4 sub-triangles of every cell: 4× the cells, through the written vertex and
    mid-side positions, one node per vertex and per edge (the two cells of an edge share its
    mid-side node); each element's warp and weft angles read back in the format's convention
    are, to 1e-6°, those of F a_α at its centroid from the P2 interpolation of the written
    positions (computed here) projected onto the element, and its thickness t₀/J there. The
    same result without the mid-side positions falls back to the vertex triangles, whose
    directions miss the P2 ones."""
    cells, X, x, mid = written_p2_positions(formed_p2)
    m, n = len(cells), len(X)
    corners, dirs, J = p2_directions(cells, X, x, mid, FORMED_WARP)
    drape = load_orientations(formed_p2)
    path = write_format(drape, fmt, tmp_path)[0]
    pts, tri, warp, weft, t = read_back(fmt, path)
    assert len(tri) == 4 * m
    # each element is one sub-triangle: the same three corners (in any order)
    _, match = cKDTree(corners.reshape(-1, 3, 3).mean(axis=1)).query(pts[tri].mean(axis=1))
    assert np.array_equal(np.sort(match), np.arange(4 * m))
    cell, sub = np.divmod(match, 4)
    gap = np.linalg.norm(pts[tri][:, :, None] - corners[cell, sub][:, None], axis=3)   # (4m, 3, 3)
    assert np.all((gap < 1e-9).sum(axis=2) == 1), gap.min(axis=2).max()
    local = SUB_NODES[sub][np.arange(4 * m)[:, None], gap.argmin(axis=2)]   # local node of each corner
    # one node per vertex and per edge: the node of (cell, local node) is the same in all of
    # its cell's sub-triangles and in every cell holding that vertex or edge
    node = np.full((m, 6), -1)
    for r in range(4 * m):
        for i in range(3):
            assert node[cell[r], local[r, i]] in (-1, tri[r, i])
            node[cell[r], local[r, i]] = tri[r, i]
    assert np.all(node >= 0)
    edges = np.sort(cells[:, [1, 2, 0, 2, 0, 1]].reshape(-1, 3, 2), axis=2)
    global_node = np.concatenate([cells, n + np.unique(edges.reshape(-1, 2), axis=0,
                                                       return_inverse=True)[1].reshape(m, 3)], axis=1)
    n_edges = global_node.max() + 1 - n
    assert len(np.unique(node)) == n + n_edges
    for g in range(n + n_edges):
        assert len(np.unique(node[global_node == g])) == 1             # shared, not duplicated
    # the angles of the P2 directions at each element's centroid, on the element as written
    e1, e2, normal = frame(pts, tri)
    for read, k in ((warp, 0), (weft, 1)):
        d = dirs[cell, sub, k]
        d = d - np.einsum("ij,ij->i", d, normal)[:, None] * normal
        assert np.abs(line_diff(angle_of(read, e1, e2), angle_of(d, e1, e2))).max() < ANGLE_TOL
    t0 = drape.plies[0].nominal_thickness
    np.testing.assert_allclose(t * J[cell, sub], t0, rtol=1e-6)
    # the result without its mid-side positions: the vertex triangles (the chords of the cells)
    ply = load_result(formed_p2)["plies"][0]
    chords = ply_orientation({**ply, "cell": {}}, warp_angle=FORMED_WARP, thickness=t0)
    assert chords.n_elements == m
    e1, e2, normal = frame(chords.points, chords.triangles)
    d = dirs[chords.parent, 3, 0]                                   # at the cell's centroid
    d = d - np.einsum("ij,ij->i", d, normal)[:, None] * normal
    miss = np.abs(line_diff(angle_of(chords.warp, e1, e2), angle_of(d, e1, e2)))
    print(f"vertex triangles: warp off the P2 direction at the cell centroid by up to {miss.max():.3g}°")
    assert miss.max() > 1e3 * ANGLE_TOL


def test_p1_ply_is_exported_on_its_cells(result_dir, drape):
    """A degree-1 ply's result has no mid-side positions and is exported on its own triangles,
    one per cell through its 3 nodes."""
    ply = load_result(result_dir)["plies"][0]
    assert "midside_position" not in ply["cell"]
    exported = drape.plies[0]
    assert exported.n_elements == ply["cells"].shape[0]
    assert np.array_equal(np.sort(exported.triangles, axis=1), np.sort(ply["cells"], axis=1))
    assert np.array_equal(exported.points, ply["x"])


# ------------------------------------------------------------------ CalculiX: a plate's stiffness

E1, E2, NU12, G12 = 40000.0, 4000.0, 0.25, 1500.0      # MPa, a unidirectional yarn material


def closed_form_modulus(theta_deg):
    """Uniaxial modulus of an orthotropic lamina loaded at θ from its axis 1:
    1/E(θ) = cos⁴θ/E1 + (1/G12 − 2ν12/E1) sin²θ cos²θ + sin⁴θ/E2."""
    c, s = np.cos(np.radians(theta_deg)), np.sin(np.radians(theta_deg))
    return 1.0 / (c**4 / E1 + (1.0 / G12 - 2.0 * NU12 / E1) * s**2 * c**2 + s**4 / E2)


def plate_deck(orientation_block, orientation_name, load_angle_deg, thickness,
               length=200.0, width=10.0, nx=40, ny=2, stretch=0.01):
    """A flat S6 plate, its long side along the load direction c = (cos α, sin α, 0), one
    composite layer with the exported orientation; u_c = 0 on one short edge and u_c = δ on
    the other (nodal systems along c by *TRANSFORM), u_z = 0, one corner fixed across.

    Away from the ends this is the uniaxial stress state of a homogeneous plate. At the ends
    CalculiX constrains the shell node, not every node of the solid it expands the shell into,
    and the state differs there; the difference decays along the plate over a length of the
    order of its width (measured: the modulus 3e-5 low at L/W = 10, 1e-7 at L/W = 20), so the
    plate is 20 widths long and the strain is measured between x = L/4 and 3L/4. The
    transverse shear moduli G13 = G23 do not enter the membrane stiffness (set high)."""
    a = np.radians(load_angle_deg)
    c, b = np.array([np.cos(a), np.sin(a), 0.0]), np.array([-np.sin(a), np.cos(a), 0.0])
    # corner and mid-side nodes on a (2 nx + 1) × (2 ny + 1) grid of local coordinates
    ids = np.arange((2 * nx + 1) * (2 * ny + 1)).reshape(2 * nx + 1, 2 * ny + 1) + 1
    lines = ["*HEADING", "plate with an exported orientation", "*NODE, NSET=NALL"]
    for i in range(2 * nx + 1):
        for j in range(2 * ny + 1):
            x = (i * length / (2 * nx)) * c + (j * width / (2 * ny)) * b
            lines.append(f"{ids[i, j]}, {x[0]:.15g}, {x[1]:.15g}, {x[2]:.15g}")
    lines.append("*ELEMENT, TYPE=S6, ELSET=PLATE")
    e = 0
    for i in range(0, 2 * nx, 2):
        for j in range(0, 2 * ny, 2):
            for tri in (((i, j), (i + 2, j), (i + 2, j + 2), (i + 1, j), (i + 2, j + 1), (i + 1, j + 1)),
                        ((i, j), (i + 2, j + 2), (i, j + 2), (i + 1, j + 1), (i + 1, j + 2), (i, j + 1))):
                e += 1
                lines.append(f"{e}, " + ", ".join(str(ids[p]) for p in tri))
    g_transverse = 10.0 * E1
    probes = (ids[nx // 2, ny], ids[3 * nx // 2, ny])             # x = L/4 and 3L/4
    lines += ["*NSET, NSET=LEFT", ", ".join(str(i) for i in ids[0]),
              "*NSET, NSET=RIGHT", ", ".join(str(i) for i in ids[-1]),
              "*NSET, NSET=CORNER", str(ids[0, 0]),
              "*NSET, NSET=PROBES", ", ".join(str(i) for i in probes),
              "*MATERIAL, NAME=YARN", "*ELASTIC, TYPE=ENGINEERING CONSTANTS",
              f"{E1}, {E2}, {E2}, {NU12}, 0., 0., {G12}, {g_transverse},", f"{g_transverse}, 0.",
              *orientation_block,
              "*SHELL SECTION, ELSET=PLATE, COMPOSITE", f"{thickness:.15g}, , YARN, {orientation_name}",
              "*TRANSFORM, NSET=NALL, TYPE=R", ", ".join(f"{v:.15g}" for v in (*c, *b)),
              "*STEP", "*STATIC", "*BOUNDARY", "LEFT, 1, 1, 0.", f"RIGHT, 1, 1, {stretch * length:.15g}",
              "CORNER, 2, 2, 0.", "NALL, 3, 3, 0.",
              "*NODE PRINT, NSET=RIGHT, TOTALS=ONLY, GLOBAL=YES", "RF",
              "*NODE PRINT, NSET=PROBES, GLOBAL=YES", "U", "*END STEP"]
    return "\n".join(lines) + "\n", c, probes, length / 2.0, width


def run_ccx(tmp_path, name, deck):
    """Run CalculiX on a deck; the total reaction force of set RIGHT and the nodal
    displacements printed (global axes)."""
    (tmp_path / f"{name}.inp").write_text(deck)
    proc = subprocess.run(["ccx", name], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "*ERROR" not in proc.stdout, proc.stdout[-3000:]
    dat = (tmp_path / f"{name}.dat").read_text()
    m = re.search(r"total force \(fx,fy,fz\) for set RIGHT.*\n\s*\n\s*(\S+)\s+(\S+)\s+(\S+)", dat)
    assert m, dat
    block = dat[dat.index("displacements (vx,vy,vz) for set PROBES"):].splitlines()[2:]
    u = {}
    for line in block:
        f = line.split()
        if len(f) != 4:
            break
        u[int(f[0])] = np.array([float(v) for v in f[1:]])
    return np.array([float(v) for v in m.groups()]), u


def test_calculix_plate_stiffness_from_export(drape, tmp_path):
    """A CalculiX run of a plate whose orientation is an exported *ORIENTATION of the most
    sheared element: loaded along that element's warp its modulus is E1; loaded along x (the
    draped warp at θ from x) it is the closed-form E(θ). (Measured: within 8e-7 of both.)"""
    if shutil.which("ccx") is None:
        pytest.skip("CalculiX (Debian package calculix-ccx) is not installed")
    path, = write_format(drape, "calculix", tmp_path)
    ply = drape.plies[0]
    eid = int(np.argmax(np.abs(ply.shear_angle))) + 1           # ids of the first ply: 1..m
    name = f"{ply.name.upper()}_WARP_{eid}"
    block = next((kw, p, d) for kw, p, d in inp_blocks(path)
                 if kw == "ORIENTATION" and p["NAME"] == name)
    text = path.read_text().splitlines()
    k = text.index(f"*ORIENTATION, NAME={name}")
    orientation_block = text[k:k + 2]
    a = np.array([float(v) for v in block[2][0][:3]])
    theta_warp = np.degrees(np.arctan2(a[1], a[0]))
    assert abs(theta_warp - 45.0) > 5.0                           # the draped angle, not 45°
    t = 1.3
    for load_angle, theta in ((theta_warp, 0.0), (0.0, theta_warp)):
        deck, c, probes, gauge, width = plate_deck(orientation_block, name, load_angle, t)
        force, u = run_ccx(tmp_path, f"plate_{theta:.0f}", deck)
        strain = (u[probes[1]] - u[probes[0]]) @ c / gauge
        stress = (force @ c) / (width * t)
        assert np.linalg.norm(force - (force @ c) * c) < 1e-6 * np.linalg.norm(force)   # uniaxial
        # 1e-5: the .dat file has 7 digits, the end effects at the gauge are ~1e-7
        assert stress / strain == pytest.approx(closed_form_modulus(theta), rel=1e-5)
    assert closed_form_modulus(theta_warp) < 0.5 * E1               # the angle matters

