"""Ply outlines (model/outline.py) and flat patterns (export/flat_pattern.py).

Polygon outlines mesh fibre-aligned (every edge away from the outline along the warp, the weft
or the lattice diagonal; the areas sum to the polygon's area), a rectangle given as an outline
is the lattice of `aligned_lattice` bit for bit for every ply of the demos, DXF files round-trip
exactly (and are read by ezdxf where it is installed), bad outlines are refused by the scene
with a message naming the key, and the flat pattern of a ply formed by an affine map is the
pre-image of the trim circle (closed form).
"""

import copy
import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from fenicsx_drape import cli
from fenicsx_drape.export.flat_pattern import (TrimCircle, flat_pattern, loop_area, write_dxf,
                                               write_svg)
from fenicsx_drape.model.build import ply_mesh
from fenicsx_drape.model.outline import (OutlineError, check_outline, distance_to_outline,
                                         outline_lattice, read_dxf_outline)
from fenicsx_drape.model.plies import aligned_lattice, triangle_areas
from fenicsx_drape.scene import SceneError, load_scene, validate

REPO = Path(__file__).resolve().parents[1]


def polygon_area(P):
    P = np.asarray(P, float)
    return 0.5 * abs(np.dot(P[:, 0], np.roll(P[:, 1], -1)) - np.dot(np.roll(P[:, 0], -1), P[:, 1]))


L_SHAPE = [[0, 0], [100, 0], [100, 43.3], [41.7, 43.3], [41.7, 100], [0, 100]]
HEXAGON = [[50 + 50 * math.cos(k * math.pi / 3), 50 + 50 * math.sin(k * math.pi / 3)]
           for k in range(6)]
CIRCLE64 = [[60 * math.cos(2 * math.pi * k / 64), 60 * math.sin(2 * math.pi * k / 64)]
            for k in range(64)]


def _edges(cells):
    return np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), axis=1)


@pytest.mark.parametrize("polygon", [L_SHAPE, HEXAGON, CIRCLE64], ids=["L", "hexagon", "circle64"])
@pytest.mark.parametrize("theta", [0.0, 30.0, 45.0, -17.0])
def test_polygon_lattice_is_fibre_aligned(polygon, theta):
    s = 5.0
    points, cells = outline_lattice(polygon, theta, s)
    P = np.asarray(polygon, float)
    a = triangle_areas(points, cells)
    assert np.all(a > 0.0)
    assert abs(a.sum() - polygon_area(P)) <= 1e-9 * polygon_area(P)
    # conforming: interior edges shared by two triangles, boundary edges on the outline
    uniq, count = np.unique(_edges(cells), axis=0, return_counts=True)
    assert count.max() == 2
    b = uniq[count == 1]
    ends = np.concatenate([points[b[:, 0]], points[b[:, 1]]])
    assert distance_to_outline(ends, P).max() < 1e-9 * s
    # every edge of a triangle with no node on the outline runs along warp, weft or diagonal
    th = math.radians(theta)
    a1 = np.array([math.cos(th), math.sin(th)])
    a2 = np.array([-math.sin(th), math.cos(th)])
    on_outline = distance_to_outline(points, P) < 1e-9 * s
    inner = cells[~on_outline[cells].any(axis=1)]
    assert len(inner) > 0.5 * len(cells)
    e = points[_edges(inner)[:, 1]] - points[_edges(inner)[:, 0]]
    e /= np.linalg.norm(e, axis=1)[:, None]
    d = (a1 + a2) / math.sqrt(2.0), (a2 - a1) / math.sqrt(2.0)
    sines = np.stack([np.abs(e[:, 0] * u[1] - e[:, 1] * u[0]) for u in (a1, a2, *d)], axis=1)
    # 0°/45° lattices have steps fitted to the bounding box (cells may be slightly rectangular,
    # their diagonal is then off 45° by the fit); the yarn edges themselves are exact
    yarn = sines[:, :2].min(axis=1) < 1e-9
    diag = sines[:, 2:].min(axis=1) < 0.05
    assert np.all(yarn | diag)
    # the cut boundary is smooth to the lattice spacing: consecutive outline nodes are at
    # least the merge radius (0.4 of the yarn step, itself within 3 % of s here) apart
    gaps = np.linalg.norm(points[b[:, 0]] - points[b[:, 1]], axis=1)
    assert gaps.min() > 0.39 * s


def test_rectangle_outline_is_the_lattice_of_every_demo_ply():
    """A ply given by the outline of its rectangle (any vertex order, either orientation) gets
    exactly the lattice of size/origin, and that is aligned_lattice's."""
    n = 0
    for toml in sorted((REPO / "demos").glob("*.toml")):
        scene = load_scene(toml)
        for spec in scene.plies:
            if spec.mesh.kind != "aligned":
                continue
            (x0, y0), (Lx, Ly) = spec.origin, spec.size
            corners = [(x0 + Lx, y0 + Ly), (x0, y0 + Ly), (x0, y0), (x0 + Lx, y0)]
            old = aligned_lattice(spec.size, spec.origin, spec.warp_angle, spec.mesh.size,
                                  spec.mesh.diagonals)
            for outline in (tuple(corners), tuple(corners[::-1])):
                new = ply_mesh(dataclasses.replace(spec, outline=outline), log=lambda *a: None)
                assert np.array_equal(new[0], old[0]) and np.array_equal(new[1], old[1])
            plain = ply_mesh(spec, log=lambda *a: None)
            assert np.array_equal(plain[0], old[0]) and np.array_equal(plain[1], old[1])
            n += 1
    assert n >= 9


def test_dxf_round_trip(tmp_path):
    loops = [check_outline(HEXAGON), check_outline(CIRCLE64), check_outline(L_SHAPE)]
    for k, loop in enumerate(loops):
        path = write_dxf(tmp_path / f"o{k}.dxf", [loop], layer="PLY")
        back = read_dxf_outline(path, layer="PLY")
        assert back.shape == loop.shape
        assert np.abs(back - loop).max() <= 1e-9
        assert read_dxf_outline(path).shape == loop.shape          # every layer
        with pytest.raises(OutlineError, match="no closed outline"):
            read_dxf_outline(path, layer="OTHER")


def test_dxf_read_by_ezdxf(tmp_path):
    ezdxf = pytest.importorskip("ezdxf")
    loop = check_outline(CIRCLE64)
    path = write_dxf(tmp_path / "c.dxf", [loop], layer="PLY")
    doc = ezdxf.readfile(str(path))
    polys = [e for e in doc.modelspace() if e.dxftype() == "POLYLINE"]
    assert len(polys) == 1 and polys[0].is_closed and polys[0].dxf.layer == "PLY"
    xy = np.array([[v.dxf.location[0], v.dxf.location[1]] for v in polys[0].vertices])
    assert np.abs(xy - loop).max() <= 1e-9
    assert doc.header["$INSUNITS"] == 4


def _dxf(entities, insunits=None):
    head = ["0", "SECTION", "2", "HEADER"]
    if insunits is not None:
        head += ["9", "$INSUNITS", "70", str(insunits)]
    head += ["0", "ENDSEC", "0", "SECTION", "2", "ENTITIES"]
    return "\n".join(head + entities + ["0", "ENDSEC", "0", "EOF"]) + "\n"


def _line(p, q, layer="0"):
    return ["0", "LINE", "8", layer, "10", repr(p[0]), "20", repr(p[1]), "11", repr(q[0]),
            "21", repr(q[1])]


def _arc(c, r, a0, a1, layer="0"):
    return ["0", "ARC", "8", layer, "10", repr(c[0]), "20", repr(c[1]), "40", repr(r),
            "50", repr(a0), "51", repr(a1)]


def test_dxf_line_arc_chain_and_bulges(tmp_path):
    """A slot (two half circles r = 20 joined by lines of 60 mm), drawn once as a shuffled
    chain of LINE and ARC and once as an LWPOLYLINE with bulges: vertices on the slot, area
    that of the inscribed polygon of the two arcs."""
    r, L = 20.0, 60.0
    ents = (_arc((L, 0.0), r, -90.0, 90.0) + _line((0.0, -r), (L, -r))
            + _arc((0.0, 0.0), r, 90.0, 270.0) + _line((L, r), (0.0, r)))
    (tmp_path / "slot.dxf").write_text(_dxf(ents, insunits=4))
    lw = ["0", "LWPOLYLINE", "8", "0", "90", "4", "70", "1",
          "10", "0.0", "20", "-20.0", "10", "60.0", "20", "-20.0", "42", "1.0",
          "10", "60.0", "20", "20.0", "10", "0.0", "20", "20.0", "42", "1.0"]
    (tmp_path / "slot_lw.dxf").write_text(_dxf(lw))
    for name in ("slot.dxf", "slot_lw.dxf"):
        P = read_dxf_outline(tmp_path / name)
        x = P[:, 0]
        dist = np.where(x < 0, np.hypot(x, P[:, 1]) - r,
                        np.where(x > L, np.hypot(x - L, P[:, 1]) - r, np.abs(P[:, 1]) - r))
        assert np.abs(dist).max() < 1e-9
        m = 36  # chords of 5° on each half circle
        inscribed = 2 * L * r + m * r * r * math.sin(math.pi / m)
        assert abs(polygon_area(P) - inscribed) < 1e-9 * inscribed


def test_dxf_errors(tmp_path):
    open_chain = _line((0.0, 0.0), (50.0, 0.0)) + _line((50.0, 0.0), (50.0, 50.0))
    (tmp_path / "open.dxf").write_text(_dxf(open_chain))
    with pytest.raises(OutlineError, match="open outline"):
        read_dxf_outline(tmp_path / "open.dxf")
    sq = [(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0)]
    square = sum((_line(sq[k], sq[(k + 1) % 4]) for k in range(4)), [])
    (tmp_path / "inch.dxf").write_text(_dxf(square, insunits=1))
    with pytest.raises(OutlineError, match="inches|in\\b.*units = 'in'"):
        read_dxf_outline(tmp_path / "inch.dxf")
    with pytest.raises(OutlineError, match="units"):
        read_dxf_outline(tmp_path / "inch.dxf", units="mm")
    P = read_dxf_outline(tmp_path / "inch.dxf", units="in")
    assert np.allclose(np.ptp(P, axis=0), [101.6, 101.6], rtol=0, atol=1e-12)


BASE = {
    "scene": {"name": "outline"},
    "material": {"M": {"areal_density": 6.3e-10, "thickness": 1.3, "C11": 10000.0,
                       "C22": 10000.0, "C12": [0.088, -0.83, 2.92, -4.01, 2.03]}},
    "ply": [{"name": "p", "material": "M", "outline": HEXAGON, "warp_angle": 30.0,
             "mesh": {"kind": "aligned", "size": 5.0, "degree": 1}}],
    "solver": {"end_time": 1e-4},
}


def _scene(tmp_path, **ply):
    data = copy.deepcopy(BASE)
    data["ply"][0].update(ply)
    for k in [k for k, v in ply.items() if v is None]:
        del data["ply"][0][k]
    return validate(data, str(tmp_path / "s.toml"))


def test_scene_outline_keys(tmp_path):
    s = _scene(tmp_path)
    spec = s.plies[0]
    P = check_outline(HEXAGON)
    assert np.array_equal(np.asarray(spec.outline), P)
    assert spec.origin == tuple(P.min(0)) and spec.size == tuple(np.ptp(P, axis=0))
    points, cells = ply_mesh(spec, log=lambda *a: None)
    assert abs(triangle_areas(points, cells).sum() - polygon_area(P)) < 1e-9 * polygon_area(P)
    write_dxf(tmp_path / "hex.dxf", [P], layer="CUT")
    s = _scene(tmp_path, outline={"dxf": "hex.dxf", "layer": "cut"})
    assert np.abs(np.asarray(s.plies[0].outline) - P).max() <= 1e-9


@pytest.mark.parametrize("ply, match", [
    ({"outline": [[0, 0], [50, 50], [50, 0], [0, 50]]}, "self-intersecting"),
    ({"outline": [[0, 0], [0.05, 0], [0.05, 0.05], [0, 0.1]]}, "too small"),
    ({"outline": [[0, 0], [10, 0]]}, "at least 3"),
    ({"outline": [[0, 0], [50, 0], [0, 50]], "size": [10.0, 10.0]}, "not both"),
    ({"outline": {"dxf": "missing.dxf"}}, "not found"),
    ({"outline": {"dxf": "x.dxf", "colour": 3}}, "unknown key"),
    ({"outline": "hexagon"}, "expected"),
])
def test_scene_outline_errors(tmp_path, ply, match):
    with pytest.raises(SceneError, match=match) as err:
        _scene(tmp_path, **ply)
    assert "outline" in str(err.value) or "size" in str(err.value)


def test_scene_dxf_unit_mismatch(tmp_path):
    write_dxf(tmp_path / "m.dxf", [check_outline(HEXAGON) / 1000.0])
    text = (tmp_path / "m.dxf").read_text().replace("$INSUNITS\n70\n4\n", "$INSUNITS\n70\n6\n")
    (tmp_path / "m.dxf").write_text(text)
    with pytest.raises(SceneError, match="drawn in m"):
        _scene(tmp_path, outline={"dxf": "m.dxf"})
    s = _scene(tmp_path, outline={"dxf": "m.dxf", "units": "m"})
    assert np.abs(np.asarray(s.plies[0].outline) - check_outline(HEXAGON)).max() < 1e-9
    with pytest.raises(SceneError, match="units"):
        _scene(tmp_path, outline={"dxf": "m.dxf", "units": "mm"})


# ----------------------------------------------------------------------------- flat pattern

def _inscribed_bounds(loop, area, rho_min):
    """An inscribed chord polygon of a convex curve has an area below the curve's, and misses
    at most Σ ℓ_k ℓ_k²/(8 ρ_min)·(2/3)·… < Σ ℓ_k³/(8 ρ_min) (the sagitta times the chord)."""
    ell = np.linalg.norm(np.roll(loop, -1, axis=0) - loop, axis=1)
    return area - np.sum(ell ** 3) / (8.0 * rho_min), area


@pytest.mark.parametrize("theta", [0.0, 30.0])
def test_flat_pattern_of_an_undeformed_ply_is_the_trim_disc(theta):
    points, cells = aligned_lattice((200.0, 200.0), (-100.0, -100.0), theta, 5.0)
    x = np.column_stack([points, np.full(len(points), 3.0)])
    trim = TrimCircle(70.0, (10.0, -5.0))
    loops = flat_pattern(points, x, cells, trim)
    assert len(loops) == 1
    P = loops[0]
    assert np.abs(np.hypot(P[:, 0] - 10.0, P[:, 1] + 5.0) - 70.0).max() < 1e-9
    lo, hi = _inscribed_bounds(P, math.pi * 70.0 ** 2, 70.0)
    assert loop_area(P) > 0 and lo <= loop_area(P) <= hi


def test_flat_pattern_of_an_affine_clamp_is_the_inverse_image():
    """x = A X + b (stretch and shear, as an affine clamp drives a ply): the pattern lies on
    the ellipse A⁻¹(circle − b), of area π R²/det A."""
    A = np.array([[1.15, 0.25], [0.05, 0.9]])
    b = np.array([4.0, -3.0])
    points, cells = aligned_lattice((240.0, 240.0), (-120.0, -120.0), 45.0, 4.0)
    x = np.column_stack([points @ A.T + b, np.zeros(len(points))])
    R, c = 60.0, np.array([1.0, 2.0])
    loops = flat_pattern(points, x, cells, TrimCircle(R, tuple(c)))
    assert len(loops) == 1
    P = loops[0]
    assert np.abs(np.linalg.norm(P @ A.T + b - c, axis=1) - R).max() < 1e-9
    sv = np.linalg.svd(A, compute_uv=False)          # ellipse semi-axes R/σ_max, R/σ_min
    a_min, a_max = R / sv[0], R / sv[1]
    lo, hi = _inscribed_bounds(P, math.pi * R * R / np.linalg.det(A), a_min ** 2 / a_max)
    assert lo <= loop_area(P) <= hi


def test_flat_pattern_clipped_by_the_ply_edge_and_written(tmp_path):
    """A disc larger than the ply in one direction: the pattern follows the ply's edge there;
    DXF and SVG hold the same loop."""
    points, cells = aligned_lattice((100.0, 60.0), (-50.0, -30.0), 0.0, 2.5)
    x = np.column_stack([points, np.zeros(len(points))])
    P = flat_pattern(points, x, cells, TrimCircle(40.0))[0]
    assert np.abs(P[:, 1]).max() == 30.0
    on_circle = np.abs(np.hypot(P[:, 0], P[:, 1]) - 40.0) < 1e-9
    on_edge = np.abs(np.abs(P[:, 1]) - 30.0) == 0.0
    assert np.all(on_circle | on_edge)
    back = read_dxf_outline(write_dxf(tmp_path / "p.dxf", [P]))   # drops collinear points
    assert np.abs(back - check_outline(P)).max() <= 1e-9
    svg = write_svg(tmp_path / "p.svg", [P]).read_text()
    d = ET.fromstring(svg).find("{http://www.w3.org/2000/svg}path").get("d")
    xy = np.array([[float(v) for v in tok.split(",")] for tok in
                   d.replace("M", "").replace("Z", "").split("L")])
    assert np.array_equal(xy, P * [1.0, -1.0])


CLI_SCENE = """
[scene]
name = "hexagon"

[material.G]
areal_density = 6.3e-10
thickness = 1.3
C11 = 10000.0
C22 = 10000.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]

[[ply]]
name = "hex"
material = "G"
outline = { dxf = "hex.dxf", layer = "PLY" }
warp_angle = 30.0
mesh = { kind = "aligned", size = 5.0, degree = 1 }

[[clamp]]
name = "held"
ply = "hex"
boundary = true

[solver]
end_time = 2e-5
tension_stiffness_scaling = 0.001

[output]
frames = 1
fields = ["displacement"]
"""


def test_outline_scene_runs_and_flat_pattern_cli(tmp_path):
    """A hexagonal ply read from a DXF, held flat (no load): the run meshes and writes it, and
    `fenicsx-drape flat-pattern` writes the trim disc itself as DXF and SVG."""
    write_dxf(tmp_path / "hex.dxf", [check_outline(HEXAGON)], layer="PLY")
    (tmp_path / "hexagon.toml").write_text(CLI_SCENE)
    out = tmp_path / "result"
    assert cli.main(["run", str(tmp_path / "hexagon.toml"), "-o", str(out), "-q"]) == 0
    assert cli.main(["flat-pattern", str(out), "--radius", "30", "--centre", "50", "50",
                     "-q"]) == 0
    dxf = sorted((out / "export").glob("*_hex_flat.dxf"))
    svg = sorted((out / "export").glob("*_hex_flat.svg"))
    assert len(dxf) == 1 and len(svg) == 1
    P = read_dxf_outline(dxf[0])
    assert np.abs(np.hypot(P[:, 0] - 50.0, P[:, 1] - 50.0) - 30.0).max() < 1e-9
    lo, hi = _inscribed_bounds(P, math.pi * 30.0 ** 2, 30.0)
    assert lo <= polygon_area(P) <= hi
    assert cli.main(["flat-pattern", str(out), "--radius", "30", "--ply", "nope", "-q"]) == 2
