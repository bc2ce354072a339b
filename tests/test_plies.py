"""Ply meshes (fenicsx_drape/plies.py): fibre-aligned lattices, gmsh meshes, checks. No dolfinx."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fenicsx_drape.model import plies


def diamond_corners(size, theta, spacing):
    """For a 45° lattice whose sides fit its node step h (class "diamond"): h and the parity of
    m + n at the corners (0, 0), (Lx, 0), (Lx, Ly), (0, Ly) (m = x/h, n = y/h); else None."""
    kind, _, _, (h, _) = plies.lattice_frame(size, theta, spacing)
    if kind != "diamond":
        return None
    p, q = round(size[0] / h), round(size[1] / h)
    return h, [0, p % 2, (p + q) % 2, q % 2]


def corner_cut(size, theta, spacing):
    """(area, perimeter change) of the corners a 45° lattice drops (docs/method.md §5): at an
    odd corner the quarter piece (h²/2; the sides' 2h replaced by a yarn edge h√2); nothing
    at an even corner or on other lattices."""
    dc = diamond_corners(size, theta, spacing)
    if dc is None:
        return 0.0, 0.0
    h, parity = dc
    return sum(parity) * h * h / 2, sum(parity) * (math.sqrt(2) - 2) * h


def check_mesh(points, cells, size, origin, theta=0.0, spacing=2.5):
    """Valid planar mesh of the rectangle: dtypes, CCW, area (Lx·Ly less the dropped corners
    of a 45° lattice, `corner_cut`), no duplicate/unused nodes, conforming, boundary nodes
    exactly on the sides, boundary edges on the sides or (dropped corners) yarn edges within
    h of a corner."""
    Lx, Ly = size
    x0, y0 = origin
    x1, y1 = x0 + Lx, y0 + Ly
    cut_area, cut_perimeter = corner_cut(size, theta, spacing)
    dc = diamond_corners(size, theta, spacing)
    assert points.dtype == np.float64 and points.ndim == 2 and points.shape[1] == 2
    assert cells.dtype == np.int64 and cells.ndim == 2 and cells.shape[1] == 3
    area = plies.triangle_areas(points, cells)
    assert np.all(area > 0.0), "clockwise or degenerate triangles"
    assert area.sum() == pytest.approx(Lx * Ly - cut_area, rel=1e-12)
    assert np.array_equal(np.unique(cells), np.arange(len(points))), "unused nodes"
    h = plies.mesh_quality(points, cells)["min_edge"]
    assert len(cKDTree(points).query_pairs(1e-6 * h)) == 0, "duplicate nodes"
    # all nodes inside the closed rectangle, exactly
    assert points[:, 0].min() >= x0 and points[:, 0].max() <= x1
    assert points[:, 1].min() >= y0 and points[:, 1].max() <= y1
    # conforming: every edge in one or two triangles; edges in one lie on a side, exactly,
    # or cut a corner of a 45° lattice along a yarn
    edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), 1)
    uniq, count = np.unique(edges, axis=0, return_counts=True)
    assert count.max() <= 2
    b = uniq[count == 1]
    p, q = points[b[:, 0]], points[b[:, 1]]
    on_side = (((p[:, 0] == x0) & (q[:, 0] == x0)) | ((p[:, 0] == x1) & (q[:, 0] == x1))
               | ((p[:, 1] == y0) & (q[:, 1] == y0)) | ((p[:, 1] == y1) & (q[:, 1] == y1)))
    corners = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    if dc is None:
        assert np.all(on_side), "boundary edge not exactly on a side"
    else:
        d = q[~on_side] - p[~on_side]
        assert np.allclose(np.abs(d[:, 0]), np.abs(d[:, 1]), rtol=1e-9, atol=0.0), \
            "boundary edge neither on a side nor along a ±45° yarn"
        near = [np.abs(e[:, None, :] - corners[None]).max(axis=2).min(axis=1)
                for e in (p[~on_side], q[~on_side])]
        assert np.all(np.maximum(*near) <= dc[0] * (1 + 1e-9)), \
            "a yarn boundary edge away from the corners"
    # the boundary is closed and has the rectangle's perimeter (less the corners' change)
    assert np.linalg.norm(p - q, axis=1).sum() == pytest.approx(2 * (Lx + Ly) + cut_perimeter,
                                                                rel=1e-12)
    # the four corners are nodes, unless dropped (the odd corners of a 45° lattice)
    for k, c in enumerate(corners):
        dropped = dc is not None and dc[1][k] == 1
        assert np.any(np.all(points == c, axis=1)) != dropped, f"corner {c}"


def aligned_mask(points, cells, theta_deg, tol=1e-8):
    t = math.radians(theta_deg)
    a = [np.array([math.cos(t), math.sin(t)]), np.array([-math.sin(t), math.cos(t)])]
    p = points[cells]
    e = np.stack([p[:, (k + 1) % 3] - p[:, k] for k in range(3)], axis=1)
    e = e / np.linalg.norm(e, axis=2, keepdims=True)
    par = [np.abs(e[..., 0] * d[1] - e[..., 1] * d[0]) < tol for d in a]
    return par[0].any(1) & par[1].any(1)


# --- aligned lattices --------------------------------------------------------------------

@pytest.mark.parametrize("theta", [0.0, 90.0, 180.0, -90.0, 45.0, -45.0, 135.0, 30.0, -17.3])
@pytest.mark.parametrize("size,origin", [((150.0, 50.0), (0.0, 0.0)),
                                         ((97.3, 61.1), (-3.2, 5.0))])
def test_lattice_valid(theta, size, origin):
    points, cells = plies.aligned_lattice(size, origin, theta, 2.5)
    check_mesh(points, cells, size, origin, theta, 2.5)


@pytest.mark.parametrize("theta", [0.0, 90.0, 180.0, 270.0, 45.0, -45.0, 135.0, 225.0])
def test_lattice_fully_aligned_bias_specimen(theta):
    points, cells = plies.aligned_lattice((150.0, 50.0), (0.0, 0.0), theta, 2.5)
    assert plies.fibre_alignment(points, cells, theta) == 1.0
    assert aligned_mask(points, cells, theta).all()
    # the weft angle describes the same lattice
    assert plies.fibre_alignment(points, cells, theta + 90.0) == 1.0


def test_lattice_45_counts():
    points, cells = plies.aligned_lattice((150.0, 50.0), (0.0, 0.0), 45.0, 2.5)
    h = 50.0 / 28  # s/√2 = 1.768 adjusted: 50/h = 28, 150/h = 84
    check_mesh(points, cells, (150.0, 50.0), (0.0, 0.0), 45.0, 2.5)
    q = plies.mesh_quality(points, cells)
    # Lx Ly / h² half-diamonds, the nodes m + n even of [0, 84] × [0, 28] (corners all even)
    assert q["num_cells"] == 84 * 28 and q["num_nodes"] == (85 * 29 + 1) // 2
    assert q["min_altitude"] == pytest.approx(h, rel=1e-12)
    # every triangle a half-diamond: legs h√2 along ±45°, area h²
    assert q["min_area"] == pytest.approx(h * h) and q["max_area"] == pytest.approx(h * h)
    # nodes (h m, h n) with m + n even
    mn = points / h
    assert np.allclose(mn, np.round(mn), atol=1e-9)
    assert np.all(np.round(mn).sum(axis=1).astype(int) % 2 == 0)


def test_lattice_45_odd_corners_dropped():
    """h = 50/27: 150/h = 81 and 50/h = 27, so (Lx, 0) and (0, Ly) are odd (diamond centres):
    their quarter pieces (h²/2, one yarn edge, the corner on no yarn line) are dropped, and
    only half-diamonds are left, Lx Ly / h² − 2·½ of them."""
    s = 50.0 / 27 * math.sqrt(2.0)
    h = 50.0 / 27
    points, cells = plies.aligned_lattice((150.0, 50.0), (0.0, 0.0), 45.0, s)
    check_mesh(points, cells, (150.0, 50.0), (0.0, 0.0), 45.0, s)
    assert aligned_mask(points, cells, 45.0).all()
    assert np.allclose(plies.triangle_areas(points, cells), h * h)
    assert len(cells) == 81 * 27 - 1
    # the nodes m + n even of [0, 81] × [0, 27], no other
    assert len(points) == 82 * 28 // 2


def node_families(points, cells, theta_deg, tol=1e-8):
    """(has a warp edge, has a weft edge) of every node: an edge whose sine to a1 (a2) is
    below tol, the yarn edges of docs/method.md §5."""
    t = math.radians(theta_deg)
    a = [np.array([math.cos(t), math.sin(t)]), np.array([-math.sin(t), math.cos(t)])]
    e = np.unique(np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]),
                          axis=1), axis=0)
    d = points[e[:, 1]] - points[e[:, 0]]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    out = []
    for ak in a:
        has = np.zeros(len(points), dtype=bool)
        has[e[np.abs(d[:, 0] * ak[1] - d[:, 1] * ak[0]) < tol].ravel()] = True
        out.append(has)
    return out


@pytest.mark.parametrize("diagonals", plies.DIAGONALS)
@pytest.mark.parametrize("theta", [0.0, 90.0, 45.0, -45.0, 135.0])
@pytest.mark.parametrize("size, origin, spacing", [
    ((300.0, 300.0), (-150.0, -150.0), 5.0),     # 45°: h = 300/85, two odd corners
    ((300.0, 300.0), (-150.0, -150.0), 5.05),    # 45°: h = 300/84, all corners even
    ((300.0, 300.0), (-150.0, -150.0), 10.0),
    ((150.0, 50.0), (0.0, 0.0), 2.5),
    ((150.0, 50.0), (0.0, 0.0), 50.0 / 27 * math.sqrt(2.0)),
    ((100.0, 100.0), (0.0, 0.0), 3.3),
    ((150.0, 90.0), (3.0, -2.0), 4.0)])
def test_every_triangle_has_a_warp_and_a_weft_edge(size, origin, spacing, theta, diagonals):
    """0°/90° grids and 45° lattices whose sides fit the node step: every triangle has a warp
    and a weft edge (the implicit tension's segments hold both its fibre stretches); every node
    is on both yarns but a 45° lattice's corner nodes (even m + n), on one; the area is Lx·Ly
    less at most two quarter pieces, h² ≤ (1.2 s/√2)² = 0.72 s² (`_diamond_step` keeps h
    within 0.8–1.2 s/√2), and the mesh is valid (`check_mesh`, the corners' closed form)."""
    points, cells = plies.aligned_lattice(size, origin, theta, spacing, diagonals)
    assert aligned_mask(points, cells, theta).all()
    warp, weft = node_families(points, cells, theta)
    assert (warp | weft).all()
    x0, y0 = origin
    corners = np.array([(x0, y0), (x0 + size[0], y0), (x0 + size[0], y0 + size[1]),
                        (x0, y0 + size[1])])
    one = np.flatnonzero(~(warp & weft))
    assert all(np.any(np.all(points[k] == corners, axis=1)) for k in one), points[one]
    if theta in (0.0, 90.0):
        assert one.size == 0
    lost = size[0] * size[1] - plies.triangle_areas(points, cells).sum()
    assert -1e-9 * size[0] * size[1] <= lost <= 0.72 * spacing ** 2
    check_mesh(points, cells, size, origin, theta, spacing)


@pytest.mark.parametrize("theta", [30.0, 60.0])
def test_general_angle_cut_pieces_lack_a_yarn_edge(theta):
    """At a general angle a straight side meets the lattice lines between their crossings: the
    cut pieces lack a warp or a weft edge (the implicit tension refuses such a ply, test in
    tests/test_yarn_lines.py); the triangles away from the sides have both."""
    size, origin, s = (300.0, 300.0), (-150.0, -150.0), 5.0
    points, cells = plies.aligned_lattice(size, origin, theta, s)
    x0, y0 = origin
    c = points[cells].reshape(-1, 2)
    dist = np.min(np.abs(np.column_stack([c[:, 0] - x0, x0 + size[0] - c[:, 0],
                                          c[:, 1] - y0, y0 + size[1] - c[:, 1]])),
                  axis=1).reshape(-1, 3).min(axis=1)
    mask = aligned_mask(points, cells, theta)
    assert np.all(mask | (dist < 2.0 * s))
    assert np.count_nonzero(~mask) > size[0] / s


def test_lattice_grid_adjusts_spacing():
    # 10 × 7 with s = 3: nx = 3, ny = 2, rectangles 10/3 × 3.5
    points, cells = plies.aligned_lattice((10.0, 7.0), (1.0, 2.0), 0.0, 3.0)
    check_mesh(points, cells, (10.0, 7.0), (1.0, 2.0))
    assert len(cells) == 2 * 3 * 2 and len(points) == 4 * 3
    assert plies.fibre_alignment(points, cells, 0.0) == 1.0
    assert plies.min_altitude(points, cells) == pytest.approx(
        (10 / 3) * 3.5 / math.hypot(10 / 3, 3.5))


@pytest.mark.parametrize("theta", [30.0, -17.3, 62.0])
def test_lattice_general_angle_interior_aligned(theta):
    size, origin, s = (150.0, 50.0), (0.0, 0.0), 2.5
    points, cells = plies.aligned_lattice(size, origin, theta, s)
    check_mesh(points, cells, size, origin, theta, s)
    c = points[cells]
    dist = np.minimum.reduce([c[..., 0] - origin[0], origin[0] + size[0] - c[..., 0],
                              c[..., 1] - origin[1], origin[1] + size[1] - c[..., 1]])
    interior = dist.min(axis=1) > 2.0 * s
    assert interior.sum() > 0.5 * len(cells)
    assert aligned_mask(points, cells, theta)[interior].all()
    frac = plies.fibre_alignment(points, cells, theta)
    assert 0.8 < frac < 1.0
    # interior triangles are right triangles with legs s (area s²/2)
    assert np.allclose(plies.triangle_areas(points, cells)[interior], s * s / 2)
    # the cut pieces stay reasonable for the time step
    assert plies.min_altitude(points, cells) > 0.1 * s


def test_lattice_random_cases_valid():
    rng = np.random.default_rng(12345)
    for _ in range(25):
        size = tuple(rng.uniform(4.0, 40.0, 2))
        origin = tuple(rng.uniform(-20.0, 20.0, 2))
        theta = rng.uniform(-180.0, 180.0)
        s = rng.uniform(0.8, min(4.0, *size))
        points, cells = plies.aligned_lattice(size, origin, theta, s)
        check_mesh(points, cells, size, origin, theta, s)
        assert plies.min_altitude(points, cells) > 0.05 * s


def test_lattice_spacing_equal_to_ply():
    points, cells = plies.aligned_lattice((5.0, 5.0), (0.0, 0.0), 0.0, 5.0)
    check_mesh(points, cells, (5.0, 5.0), (0.0, 0.0))
    assert len(cells) == 2


# --- unstructured ------------------------------------------------------------------------

def test_unstructured_valid():
    size, origin = (150.0, 50.0), (-75.0, 10.0)
    points, cells = plies.unstructured_mesh(size, origin, 3.6)
    check_mesh(points, cells, size, origin)
    q = plies.mesh_quality(points, cells)
    assert 500 < q["num_cells"] < 3000
    assert q["max_edge"] < 2.0 * 3.6 and q["min_altitude"] > 0.3 * 3.6
    assert plies.fibre_alignment(points, cells, 45.0) < 0.5


def test_unstructured_keeps_callers_gmsh():
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("caller")
        gmsh.model.geo.addPoint(0.0, 0.0, 0.0)
        gmsh.model.geo.synchronize()
        points, cells = plies.unstructured_mesh((10.0, 5.0), (2.0, 3.0), 1.0)
        check_mesh(points, cells, (10.0, 5.0), (2.0, 3.0))
        assert gmsh.model.getCurrent() == "caller"
        assert gmsh.model.getEntities() == [(0, 1)]
    finally:
        gmsh.finalize()
    # and works again on its own afterwards
    points, cells = plies.unstructured_mesh((10.0, 5.0), (0.0, 0.0), 1.0)
    check_mesh(points, cells, (10.0, 5.0), (0.0, 0.0))


# --- quality and alignment ---------------------------------------------------------------

def test_mesh_quality_two_triangles():
    points = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    cells = np.array([[0, 1, 2], [0, 2, 3]])
    q = plies.mesh_quality(points, cells)
    assert q["num_cells"] == 2 and q["num_nodes"] == 4 and q["num_inverted"] == 0
    assert q["min_area"] == pytest.approx(1.0) and q["max_area"] == pytest.approx(1.0)
    assert q["min_altitude"] == pytest.approx(2.0 / math.sqrt(5.0))
    assert plies.min_altitude(points, cells) == pytest.approx(2.0 / math.sqrt(5.0))
    assert plies.mesh_quality(points, cells[:, ::-1])["num_inverted"] == 2


def test_fibre_alignment_rotated_grid():
    points, cells = plies.aligned_lattice((20.0, 10.0), (0.0, 0.0), 0.0, 2.0)
    # legs along 0°/90°, hypotenuses along 45°: aligned for 0°, not for 45° or 10°
    assert plies.fibre_alignment(points, cells, 0.0) == 1.0
    assert plies.fibre_alignment(points, cells, 45.0) == 0.0
    assert plies.fibre_alignment(points, cells, 10.0) == 0.0
    t = math.radians(23.0)
    R = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    assert plies.fibre_alignment(points @ R.T, cells, 23.0) == 1.0
    assert plies.fibre_alignment(points @ R.T, cells, 23.0 + 1e-5) == 0.0


# --- bad input ---------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs,match", [
    (dict(size=(0.0, 50.0)), "size must be positive"),
    (dict(size=(150.0, -1.0)), "size must be positive"),
    (dict(size=(float("nan"), 50.0)), "size must be finite"),
    (dict(size=(150.0,)), "size must be"),
    (dict(size="abc"), "size"),
    (dict(origin=(0.0, float("inf"))), "origin must be finite"),
    (dict(spacing=0.0), "spacing must be positive"),
    (dict(spacing=-2.5), "spacing must be positive"),
    (dict(spacing=float("nan")), "spacing must be finite"),
    (dict(spacing=60.0), "larger than the ply"),
    (dict(spacing=None), "spacing must be a number"),
    (dict(warp_angle_deg=float("nan")), "warp angle must be finite"),
])
def test_lattice_bad_input(kwargs, match):
    args = dict(size=(150.0, 50.0), origin=(0.0, 0.0), warp_angle_deg=45.0, spacing=2.5)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        plies.aligned_lattice(**args)


@pytest.mark.parametrize("size,h,match", [
    ((150.0, 50.0), 0.0, "mesh size h must be positive"),
    ((150.0, 50.0), float("nan"), "mesh size h must be finite"),
    ((150.0, 50.0), 80.0, "larger than the ply"),
    ((-150.0, 50.0), 2.5, "size must be positive"),
])
def test_unstructured_bad_input(size, h, match):
    with pytest.raises(ValueError, match=match):
        plies.unstructured_mesh(size, (0.0, 0.0), h)


def test_quality_bad_input():
    with pytest.raises(ValueError, match="no cells"):
        plies.mesh_quality(np.zeros((0, 2)), np.zeros((0, 3), dtype=np.int64))
    with pytest.raises(ValueError, match="warp angle must be finite"):
        plies.fibre_alignment(np.zeros((3, 2)), np.array([[0, 1, 2]]), float("nan"))


def _triangle_set(points, cells, centre, rot90=0):
    """The triangles as a set of rounded vertex-coordinate triples, after rotating the mesh
    rot90 quarter turns about ``centre`` (order-free)."""
    p = np.asarray(points, float) - centre
    for _ in range(rot90):
        p = np.column_stack([-p[:, 1], p[:, 0]])
    key = np.round(p, 6)
    return {tuple(sorted(map(tuple, key[c]))) for c in cells}


@pytest.mark.parametrize("angle, size, spacing", [(0.0, (100.0, 100.0), 10.0),
                                                  (45.0, (80 * 2 ** 0.5, 80 * 2 ** 0.5), 10.0),
                                                  (90.0, (80.0, 80.0), 10.0)])
def test_centre_diagonals_give_the_lattice_its_four_fold_symmetry(angle, size, spacing):
    """diagonals = "centre": the mesh of a square ply is invariant under quarter turns about the
    ply centre (the one-way split is not: its diagonals all run one way)."""
    centre = np.array([-10.0, 5.0]) + 0.5 * np.array(size)
    pts, cells = plies.aligned_lattice(size, (-10.0, 5.0), angle, spacing, diagonals="centre")
    ref = _triangle_set(pts, cells, centre)
    for k in (1, 2, 3):
        assert _triangle_set(pts, cells, centre, k) == ref
    pts1, cells1 = plies.aligned_lattice(size, (-10.0, 5.0), angle, spacing)
    assert _triangle_set(pts1, cells1, centre, 1) != _triangle_set(pts1, cells1, centre)
    # still fibre-aligned: every triangle has legs along warp and weft
    assert plies.fibre_alignment(pts, cells, angle) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="diagonals"):
        plies.aligned_lattice(size, (0.0, 0.0), angle, spacing, diagonals="both")
