"""Warp and weft yarn lines of the aligned lattice (fenicsx_drape.model.yarn_lines).

References: the lattice's own definition (nodes X0 + i e1 + j e2), which gives the number of
lines and of nodes per line in closed form for 0°/90° grids and 45° diamond lattices; for a
general angle, the straight lattice lines j·s through the rectangle; the mesh's edges for the
triangles without a segment of a family. Also the implicit tension's refusal of such a ply.
"""

import math

import numpy as np
import pytest

from fenicsx_drape.errors import SolverError
from fenicsx_drape.model.plies import aligned_lattice
from fenicsx_drape.model.yarn_lines import (WARP, WEFT, end_hinges, mesh_edges, nodal_areas,
                                            unheld_cells, unheld_report, yarn_directions,
                                            yarn_hinges, yarn_lines)
from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import load_scene

SIZE = (100.0, 50.0)


def check_lines_partition_yarn_edges(points, cells, lines, a):
    """Every edge parallel to a is in exactly one line; lines are ordered along +a."""
    e = mesh_edges(cells)
    d = points[e[:, 1]] - points[e[:, 0]]
    par = np.abs(d[:, 0] * a[1] - d[:, 1] * a[0]) / np.linalg.norm(d, axis=1) < 1e-8
    yarn = {tuple(sorted(p)) for p in e[par]}
    seen = []
    for k in range(lines.n_lines):
        ln = lines.line(k)
        assert len(ln) >= 2
        assert np.all(np.diff(points[ln] @ a) > 0.0)
        seen += [tuple(sorted(p)) for p in zip(ln[:-1], ln[1:])]
    assert len(seen) == len(set(seen)) and set(seen) == yarn


@pytest.mark.parametrize("diagonals", ["one_way", "centre"])
@pytest.mark.parametrize("angle", [0.0, 90.0])
def test_grid_lines_closed_form(angle, diagonals):
    """0°/90°: nx = Lx/s, ny = Ly/s cells; the x-lines are ny + 1 lines of nx + 1 nodes."""
    s = 5.0
    points, cells = aligned_lattice(SIZE, (3.0, -2.0), angle, s, diagonals)
    warp, weft = yarn_lines(points, cells, angle)
    nx, ny = round(SIZE[0] / s), round(SIZE[1] / s)
    x_lines, y_lines = (warp, weft) if angle == 0.0 else (weft, warp)
    assert x_lines.n_lines == ny + 1 and np.all(x_lines.lengths() == nx + 1)
    assert y_lines.n_lines == nx + 1 and np.all(y_lines.lengths() == ny + 1)
    for lines, a in zip((warp, weft), yarn_directions(angle)):
        check_lines_partition_yarn_edges(points, cells, lines, a)
    h = yarn_hinges(points, cells, warp, weft)
    assert len(h) == (ny + 1) * (nx - 1) + (nx + 1) * (ny - 1)
    # every hinge has its cross chord on the other family's line, one lattice step each side
    # (or one-sided on the ply's edge)
    assert np.all(h.nodes[:, 3] != h.nodes[:, 4])


@pytest.mark.parametrize("diagonals", ["one_way", "centre"])
@pytest.mark.parametrize("angle", [45.0, -45.0, 135.0])
def test_diamond_lines_closed_form(angle, diagonals):
    """45°: nodes (h m, h n), m + n even, 0 ≤ m ≤ p, 0 ≤ n ≤ q (Lx = p h, Ly = q h): the warp
    lines are m − n = d, the weft lines m + n = d, d even, each with the nodes of the
    rectangle on it (lines of one node, at corners, are no lines)."""
    points, cells = aligned_lattice(SIZE, (0.0, 0.0), angle, 5.0, diagonals)
    # h from the lattice itself: the smallest non-zero |x| of a node
    xs = np.unique(np.round(points[:, 0], 9))
    h = xs[1] - xs[0]
    p, q = round(SIZE[0] / h), round(SIZE[1] / h)

    def counts(plus):
        out = []
        for d in range(-q - p, p + q + 1):
            if d % 2:
                continue
            m = np.arange(p + 1)
            n = d - m if plus else m - d
            c = int(np.count_nonzero((n >= 0) & (n <= q)))
            if c >= 2:
                out.append(c)
        return sorted(out)

    warp, weft = yarn_lines(points, cells, angle)
    a1, a2 = yarn_directions(angle)
    # which lattice diagonal the warp follows: (1, 1) (m − n const) or (−1, 1) (m + n const)
    warp_is_minus = a1[0] * a1[1] > 0
    assert sorted(warp.lengths()) == counts(plus=not warp_is_minus)
    assert sorted(weft.lengths()) == counts(plus=warp_is_minus)
    for lines, a in ((warp, a1), (weft, a2)):
        check_lines_partition_yarn_edges(points, cells, lines, a)


@pytest.mark.parametrize("angle", [30.0, 17.0, 60.0])
def test_rotated_lines_are_the_lattice_lines(angle):
    """General angle: each line lies on one lattice line X·a⊥ = j s; every lattice line whose
    chord through the rectangle is longer than 3 s is exactly one yarn line, whose node count
    is the number of lattice nodes on the chord to within 2 (a cut point added at each end,
    or an end node moved onto the side)."""
    s, Lx, Ly = 5.0, *SIZE
    points, cells = aligned_lattice(SIZE, (0.0, 0.0), angle, s, "one_way")
    warp, weft = yarn_lines(points, cells, angle)
    a1, a2 = yarn_directions(angle)
    corners = np.array([[0.0, 0.0], [Lx, 0.0], [Lx, Ly], [0.0, Ly]])
    for lines, a, b in ((warp, a1, a2), (weft, a2, -a1)):
        check_lines_partition_yarn_edges(points, cells, lines, a)
        on = {}
        for k in range(lines.n_lines):
            j = points[lines.line(k)] @ b / s
            assert np.ptp(j) < 1e-9 and abs(j[0] - round(j[0])) < 1e-9
            on.setdefault(round(j[0]), []).append(len(lines.line(k)))
        assert all(len(v) == 1 for v in on.values())
        jr = corners @ b / s
        for j in range(math.ceil(jr.min()), math.floor(jr.max()) + 1):
            base = j * s * b
            lo, hi = -np.inf, np.inf
            for ax, L in ((0, Lx), (1, Ly)):
                t1, t2 = -base[ax] / a[ax], (L - base[ax]) / a[ax]
                lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
            if hi - lo > 3 * s:
                n_lattice = math.floor(hi / s - 1e-9) - math.ceil(lo / s + 1e-9) + 1
                assert j in on and abs(on[j][0] - n_lattice) <= 2


def test_nodal_areas_sum_to_the_ply():
    points, cells = aligned_lattice(SIZE, (0.0, 0.0), 30.0, 5.0, "centre")
    assert abs(nodal_areas(points, cells).sum() - SIZE[0] * SIZE[1]) < 1e-9 * SIZE[0] * SIZE[1]


def test_clamp_hinges():
    """A 0° strip clamped at x = 0: one clamp hinge per warp line, half a Voronoi length, the
    virtual node the reflection of the first free node."""
    s = 5.0
    points, cells = aligned_lattice((50.0, 20.0), (0.0, 0.0), 0.0, s, "one_way")
    warp, weft = yarn_lines(points, cells, 0.0)
    clamped = points[:, 0] < 1e-9
    h, V = end_hinges(points, cells, warp, weft, clamped)
    assert len(h) == warp.n_lines and np.all(h.family == WARP)
    assert np.allclose(h.ell, s / 2)
    n = len(points)
    assert np.all(h.nodes[:, 0] >= n)
    assert np.allclose(V[:, 0], -s) and np.allclose(V[:, 1], points[h.nodes[:, 1], 1])
    assert not np.any(h.family == WEFT)


@pytest.mark.parametrize("size, spacing", [(SIZE, 5.0), ((150.0, 50.0), 50.0 / 27 * 2 ** 0.5)])
@pytest.mark.parametrize("angle", [0.0, 45.0, -45.0, 60.0, 30.0])
def test_unheld_cells(angle, size, spacing):
    """unheld_cells agrees with the edges themselves: a triangle lacks a warp (weft) segment
    iff none of its edges is parallel to a1 (a2), every such edge being a segment (above).
    None on the 0° and 45° lattices (also with odd corners, whose quarter pieces the lattice
    drops); at 30° and 60° the cut pieces, which unheld_report counts and locates."""
    points, cells = aligned_lattice(size, (0.0, 0.0), angle, spacing, "centre")
    warp, weft = yarn_lines(points, cells, angle)
    bad = unheld_cells(cells, len(points), warp, weft)
    p = points[cells]
    e = np.stack([p[:, (k + 1) % 3] - p[:, k] for k in range(3)], axis=1)
    e /= np.linalg.norm(e, axis=2, keepdims=True)
    held = np.ones(len(cells), dtype=bool)
    for a in yarn_directions(angle):
        held &= (np.abs(e[..., 0] * a[1] - e[..., 1] * a[0]) < 1e-8).any(axis=1)
    assert np.array_equal(bad, np.flatnonzero(~held))
    report = unheld_report(points, cells, warp, weft)
    if angle in (0.0, 45.0, -45.0):
        assert bad.size == 0 and report is None
    else:
        assert bad.size
        first = np.round(points[cells[bad[0]]].mean(axis=0), 6) + 0.0
        assert report.startswith(f"{bad.size} of its {len(cells)} triangles have no warp or no "
                                 "weft yarn edge")
        assert f"centred at ({first[0]:.6g}, {first[1]:.6g})" in report


def test_implicit_tension_refuses_a_ply_with_unheld_cells(tmp_path):
    """A 30° ply on the implicit tension: its cut pieces, whose stretch along one yarn only the
    shear would resist, are refused before the first step, the error naming the ply and where
    they are."""
    path = tmp_path / "strip.toml"
    path.write_text("""
[scene]
name = "strip30"
[material.G1151]
areal_density = 6.3e-10
thickness = 1.3
C11 = 10000.0
C22 = 10000.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]
[[ply]]
name = "strip"
material = "G1151"
size = [40.0, 20.0]
origin = [0.0, 0.0]
warp_angle = 30.0
mesh = { kind = "aligned", size = 5.0, degree = 1 }
[[clamp]]
name = "fixed"
ply = "strip"
box = { xmin = -1.0, xmax = 0.01 }
displacement = [0.0, 0.0, 0.0]
[solver]
end_time = 0.001
yarn_tension = "implicit"
progress_interval = 0
[output]
frames = 0
""")
    scene = load_scene(str(path))
    with pytest.raises(SolverError, match=r"ply 'strip': .* \d+ of its \d+ triangles have no "
                       r"warp or no weft yarn edge, centred at \([-\d.e]+, [-\d.e]+\), "):
        run_scene(scene, output=tmp_path / "out", log=lambda *a, **k: None)
