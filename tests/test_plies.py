"""Ply meshes (fenicsx_drape/plies.py): fibre-aligned lattices, gmsh meshes, checks. No dolfinx."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fenicsx_drape.model import plies


def check_mesh(points, cells, size, origin):
    """Valid planar mesh of the rectangle: dtypes, CCW, area, no duplicate/unused nodes,
    conforming, boundary nodes exactly on the sides."""
    Lx, Ly = size
    x0, y0 = origin
    x1, y1 = x0 + Lx, y0 + Ly
    assert points.dtype == np.float64 and points.ndim == 2 and points.shape[1] == 2
    assert cells.dtype == np.int64 and cells.ndim == 2 and cells.shape[1] == 3
    area = plies.triangle_areas(points, cells)
    assert np.all(area > 0.0), "clockwise or degenerate triangles"
    assert area.sum() == pytest.approx(Lx * Ly, rel=1e-12)
    assert np.array_equal(np.unique(cells), np.arange(len(points))), "unused nodes"
    h = plies.mesh_quality(points, cells)["min_edge"]
    assert len(cKDTree(points).query_pairs(1e-6 * h)) == 0, "duplicate nodes"
    # all nodes inside the closed rectangle, exactly
    assert points[:, 0].min() >= x0 and points[:, 0].max() <= x1
    assert points[:, 1].min() >= y0 and points[:, 1].max() <= y1
    # conforming: every edge in one or two triangles; edges in one lie on a side, exactly
    edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), 1)
    uniq, count = np.unique(edges, axis=0, return_counts=True)
    assert count.max() <= 2
    b = uniq[count == 1]
    p, q = points[b[:, 0]], points[b[:, 1]]
    on_side = (((p[:, 0] == x0) & (q[:, 0] == x0)) | ((p[:, 0] == x1) & (q[:, 0] == x1))
               | ((p[:, 1] == y0) & (q[:, 1] == y0)) | ((p[:, 1] == y1) & (q[:, 1] == y1)))
    assert np.all(on_side), "boundary edge not exactly on a side"
    # the boundary is closed and has the rectangle's perimeter
    assert np.linalg.norm(p - q, axis=1).sum() == pytest.approx(2 * (Lx + Ly), rel=1e-12)
    # the four corners are nodes
    for c in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
        assert np.any(np.all(points == c, axis=1)), f"corner {c} is not a node"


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
    check_mesh(points, cells, size, origin)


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
    q = plies.mesh_quality(points, cells)
    assert q["num_cells"] == 84 * 28 and q["num_nodes"] == 1233
    assert q["min_altitude"] == pytest.approx(h, rel=1e-12)
    # every triangle a half-diamond: legs h√2 along ±45°, area h²
    assert q["min_area"] == pytest.approx(h * h) and q["max_area"] == pytest.approx(h * h)
    # nodes (h m, h n) with m + n even
    mn = points / h
    assert np.allclose(mn, np.round(mn), atol=1e-9)
    assert np.all(np.round(mn).sum(axis=1).astype(int) % 2 == 0)


def test_lattice_45_odd_corners_are_quarters():
    # h = 50/27: 150/h = 81 and 50/h = 27, so (Lx, 0) and (0, Ly) are odd (diamond centres)
    s = 50.0 / 27 * math.sqrt(2.0)
    points, cells = plies.aligned_lattice((150.0, 50.0), (0.0, 0.0), 45.0, s)
    check_mesh(points, cells, (150.0, 50.0), (0.0, 0.0))
    mask = aligned_mask(points, cells, 45.0)
    assert np.count_nonzero(~mask) == 2
    h = 50.0 / 27
    area = plies.triangle_areas(points, cells)
    assert np.allclose(area[~mask], h * h / 2) and np.allclose(area[mask], h * h)
    corners = {tuple(c) for c in points[cells[~mask]].reshape(-1, 2).round(9).tolist()}
    assert (150.0, 0.0) in corners and (0.0, 50.0) in corners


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
    check_mesh(points, cells, size, origin)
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
        check_mesh(points, cells, size, origin)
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
