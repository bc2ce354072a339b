"""Flat patterns trimmed by a closed polygon (export/flat_pattern.py, `flat-pattern --trim`).

The kept region of a ply moved by an affine map x = A X + b is exactly the polygon's pre-image
A⁻¹(Q − b) clipped to the ply (straight edges map to straight edges, corners to corners), so
every check here is a closed form: the loop's vertices map onto Q's boundary, its corners are
A⁻¹(q_j − b), its area is the polygon's area over det A, or that of a rectangle ∩ rectangle.
"""

import math

import numpy as np
import pytest

from fenicsx_drape import cli
from fenicsx_drape.export.flat_pattern import (TrimPolygon, flat_pattern, loop_area, read_trim,
                                               write_dxf)
from fenicsx_drape.model.outline import check_outline, distance_to_outline, read_dxf_outline
from fenicsx_drape.model.plies import aligned_lattice

L_SHAPE = [[-60.3, -50.1], [55.2, -50.1], [55.2, -6.7], [-8.3, -6.7], [-8.3, 60.4], [-60.3, 60.4]]
ROTATED_SQUARE = [[5.0 + 62.0 * math.cos(math.radians(17.0 + 90.0 * k)),
                   -3.0 + 62.0 * math.sin(math.radians(17.0 + 90.0 * k))] for k in range(4)]


def shoelace(P):
    P = np.asarray(P, float)
    return 0.5 * (np.dot(P[:, 0], np.roll(P[:, 1], -1)) - np.dot(np.roll(P[:, 0], -1), P[:, 1]))


def _ply(theta=30.0, size=200.0, step=5.0):
    return aligned_lattice((size, size), (-size / 2, -size / 2), theta, step)


def _assert_is_polygon(loop, Q):
    """Every loop vertex on Q's boundary, every corner of Q a loop vertex, the same area."""
    Q = np.asarray(Q, float)
    assert distance_to_outline(loop, Q).max() < 1e-9
    corner_gap = np.min(np.linalg.norm(Q[:, None, :] - loop[None, :, :], axis=2), axis=1)
    assert corner_gap.max() < 1e-9
    assert loop_area(loop) > 0.0
    assert abs(loop_area(loop) - abs(shoelace(Q))) <= 1e-9 * abs(shoelace(Q))


@pytest.mark.parametrize("polygon", [L_SHAPE, ROTATED_SQUARE], ids=["L", "rotated-square"])
@pytest.mark.parametrize("theta", [0.0, 30.0])
def test_undeformed_ply_gives_the_polygon_itself(polygon, theta):
    points, cells = _ply(theta)
    x = np.column_stack([points, np.full(len(points), 7.0)])
    loops = flat_pattern(points, x, cells, TrimPolygon(polygon))
    assert len(loops) == 1
    _assert_is_polygon(loops[0], polygon)


@pytest.mark.parametrize("A", [[[1.15, 0.25], [0.05, 0.9]],      # stretch and shear
                               [[-1.05, 0.1], [0.2, 0.95]]],     # the same folded over (det < 0)
                         ids=["affine", "mirrored"])
def test_affine_map_gives_the_inverse_image(A):
    A = np.array(A)
    b = np.array([4.0, -3.0])
    points, cells = _ply(45.0, 260.0, 4.0)
    x = np.column_stack([points @ A.T + b, np.zeros(len(points))])
    Q = np.array(L_SHAPE)
    loops = flat_pattern(points, x, cells, TrimPolygon(Q))
    assert len(loops) == 1
    pre_image = (Q - b) @ np.linalg.inv(A).T
    _assert_is_polygon(loops[0], pre_image)
    assert abs(loop_area(loops[0]) - abs(shoelace(Q)) / abs(np.linalg.det(A))) \
        <= 1e-9 * abs(shoelace(Q))


def test_polygon_partly_outside_the_ply_gives_the_intersection():
    """Ply [−50, 50] × [−30, 30], trim [20.3, 80.7] × [−10.2, 45.1]: the pattern is the
    rectangle [20.3, 50] × [−10.2, 30], area 29.7 × 40.2."""
    points, cells = aligned_lattice((100.0, 60.0), (-50.0, -30.0), 0.0, 2.5)
    x = np.column_stack([points, np.zeros(len(points))])
    trim = TrimPolygon([[20.3, -10.2], [80.7, -10.2], [80.7, 45.1], [20.3, 45.1]])
    loops = flat_pattern(points, x, cells, trim)
    assert len(loops) == 1
    _assert_is_polygon(loops[0], [[20.3, -10.2], [50.0, -10.2], [50.0, 30.0], [20.3, 30.0]])
    assert abs(loop_area(loops[0]) - (50.0 - 20.3) * (30.0 + 10.2)) < 1e-9


def test_trim_files_read_as_the_same_polygon(tmp_path):
    """A CSV (header, comment, closing row repeated) and a DXF give the same polygon."""
    csv = tmp_path / "edge.csv"
    csv.write_text("x, y\n# the part's edge\n" + "".join(f"{a!r}, {b!r}\n" for a, b in L_SHAPE)
                   + f"{L_SHAPE[0][0]!r}, {L_SHAPE[0][1]!r}\n\n")
    dxf = write_dxf(tmp_path / "edge.dxf", [check_outline(L_SHAPE)])
    Q = check_outline(L_SHAPE)
    for path in (csv, dxf):
        V = read_trim(path).vertices                   # the same cycle, maybe from another start
        assert len(V) == len(Q)
        k = int(np.flatnonzero(np.all(V == Q[0], axis=1))[0])
        assert np.array_equal(np.roll(V, -k, axis=0), Q)


OPEN_DXF = """0\nSECTION\n2\nENTITIES\n0\nLWPOLYLINE\n8\n0\n90\n4\n70\n0
10\n0.0\n20\n0.0\n10\n10.0\n20\n0.0\n10\n10.0\n20\n10.0\n10\n0.0\n20\n10.0\n0\nENDSEC\n0\nEOF\n"""


@pytest.mark.parametrize("name, text, message", [
    ("open.dxf", OPEN_DXF, "open outline"),
    ("bowtie.csv", "0, 0\n10, 10\n10, 0\n0, 10\n", "self-intersecting"),
    ("two.csv", "0, 0\n10, 0\n", "3 distinct vertices"),
    ("words.csv", "x, y\n1, 2\nthree, four\n5, 6\n", "line 3"),
    ("empty.csv", "", "no 'x, y' rows"),
    ("missing.csv", None, "cannot read"),
    ("edge.step", "ISO-10303-21;", "expected a .dxf"),
])
def test_bad_trim_exits_2_with_a_message(tmp_path, capsys, name, text, message):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    assert cli.main(["flat-pattern", str(tmp_path / "no-result"), "--trim", str(path)]) == 2
    err = capsys.readouterr().err
    assert "error" in err and message in err


def test_radius_and_trim_are_exclusive(tmp_path, capsys):
    csv = tmp_path / "q.csv"
    csv.write_text("".join(f"{a}, {b}\n" for a, b in L_SHAPE))
    with pytest.raises(SystemExit) as exc:
        cli.main(["flat-pattern", str(tmp_path), "--trim", str(csv), "--radius", "30"])
    assert exc.value.code == 2
    assert cli.main(["flat-pattern", str(tmp_path), "--trim", str(csv), "--centre", "0", "0"]) == 2
    assert "--centre goes with --radius" in capsys.readouterr().err


SCENE = """
[scene]
name = "square"

[material.G]
areal_density = 6.3e-10
thickness = 1.3
C11 = 10000.0
C22 = 10000.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]

[[ply]]
name = "sq"
material = "G"
size = [100.0, 100.0]
origin = [-50.0, -50.0]
warp_angle = 30.0
mesh = { kind = "aligned", size = 5.0, degree = 1 }

[[clamp]]
name = "held"
ply = "sq"
boundary = true

[solver]
end_time = 2e-5
tension_stiffness_scaling = 0.001

[output]
frames = 1
fields = ["displacement"]
"""


def test_flat_pattern_cli_with_a_trim_polygon(tmp_path):
    """A square ply held flat (no load): `flat-pattern --trim edge.csv` writes the polygon
    itself as the pattern (the CSV's L-shape scaled into the ply), DXF and SVG."""
    (tmp_path / "square.toml").write_text(SCENE)
    out = tmp_path / "result"
    assert cli.main(["run", str(tmp_path / "square.toml"), "-o", str(out), "-q"]) == 0
    Q = 0.6 * np.array(L_SHAPE)
    (tmp_path / "edge.csv").write_text("".join(f"{float(a)!r}, {float(b)!r}\n" for a, b in Q))
    assert cli.main(["flat-pattern", str(out), "--trim", str(tmp_path / "edge.csv"), "-q"]) == 0
    dxf = sorted((out / "export").glob("*_sq_flat.dxf"))
    assert len(dxf) == 1 and len(sorted((out / "export").glob("*_sq_flat.svg"))) == 1
    _assert_is_polygon(read_dxf_outline(dxf[0]), Q)
    (tmp_path / "far.csv").write_text("200, 200\n300, 200\n300, 300\n")
    assert cli.main(["flat-pattern", str(out), "--trim", str(tmp_path / "far.csv"), "-q"]) == 2
