"""Rigid tools (fenicsx_drape/tools/, meshes/hemisphere_tooling.py): exact signed distances
against hand-computed cases, meshed tools against the analytic ones, culling, bad meshes."""

import importlib.util
import json
import math
import os

import numpy as np
import pytest

from fenicsx_drape.tools.analytic import BlankHolder, Die, Punch
from fenicsx_drape.tools.hemisphere import HemisphereTooling
from fenicsx_drape.tools.meshed import MeshedTool, ToolMeshError
from fenicsx_drape.tools.motion import PrescribedMotion

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
S = math.sqrt(0.5)


def _load_script():
    spec = importlib.util.spec_from_file_location(
        "hemisphere_tooling", os.path.join(ROOT, "meshes", "hemisphere_tooling.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


ht = _load_script()

#: small tooling for the mesh tests (same punch and die working surfaces as the scene defaults,
#: short shank, narrow die and holder: fewer triangles)
SMALL = HemisphereTooling(punch_shank=20.0, die_outer_radius=110.0, die_thickness=15.0,
                          holder_outer_radius=110.0, holder_thickness=5.0, holder_fillet_radius=3.0)


def check(tool, X, g, n, q, atol=1e-12):
    gg, nn, qq = tool.gap(np.asarray(X, dtype=float))
    np.testing.assert_allclose(gg, g, rtol=0, atol=atol)
    np.testing.assert_allclose(nn, n, rtol=0, atol=1e-12)
    np.testing.assert_allclose(qq, q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(nn, axis=1), 1.0, atol=1e-14)


# ------------------------------------------------------------------------ analytic: hand cases
def test_punch_hand_cases():
    p = Punch(radius=75.0, shank_length=100.0, z_tip=10.0, center=(5.0, -3.0))
    c = np.array([5.0, -3.0, 85.0])                            # centre of the hemisphere
    u = np.array([S, 0.0, -S])
    X = [c + [0, 0, -82.0],                                    # 7 mm below the tip
         c + 79.0 * u,                                         # 4 mm off the head at 45°
         [83.0, -3.0, 135.0],                                  # 3 mm beside the shank
         c + [0, 0, -70.0],                                    # inside, 5 mm above the tip
         [83.0, -3.0, 189.0]]                                  # off the top edge (3, 4)
    check(p, X, [7.0, 4.0, 3.0, -5.0, 5.0],
          [[0, 0, -1], u, [1, 0, 0], [0, 0, -1], [0.6, 0, 0.8]],
          [[5, -3, 10], c + 75.0 * u, [80, -3, 135], [5, -3, 10], [80, -3, 185]])
    np.testing.assert_allclose(p.position, [5.0, -3.0, 10.0])
    np.testing.assert_allclose(p.bbox(), [[-70, -78, 10], [80, 72, 185]])


def test_die_hand_cases():
    d = Die(opening_radius=82.2, fillet_radius=10.0, z_top=0.0, outer_radius=230.0, thickness=100.0)
    C = np.array([92.2, 0.0, -10.0])                           # fillet centre (r, ·, z) at y = 0
    w = np.array([-S, 0.0, S])
    e30 = np.array([math.cos(math.pi / 6), math.sin(math.pi / 6), 0.0])
    far = math.hypot(92.2, 10.0)
    X = [120.0 * e30 + [0, 0, 3.0],                            # 3 mm over the plane
         C + 12.0 * w,                                         # 2 mm off the fillet at 135°
         [0.0, 0.0, 0.0],                                      # centre of the opening
         [40.0, 0.0, -50.0],                                   # in the opening, off the wall
         [150.0, 0.0, -2.0]]                                   # 2 mm inside under the top
    check(d, X, [3.0, 2.0, far - 10.0, 42.2, -2.0],
          [[0, 0, 1], w, [-92.2 / far, 0, 10.0 / far], [-1, 0, 0], [0, 0, 1]],
          [120.0 * e30, C + 10.0 * w, [92.2 * (1 - 10 / far), 0, -10 * (1 - 10 / far)],
           [82.2, 0, -50], [150, 0, 0]], atol=1e-11)


def test_holder_hand_cases():
    h = BlankHolder(inner_radius=94.2, outer_radius=220.0, z_bottom=5.2, thickness=20.0)
    dc = math.hypot(4.2, 3.0)
    X = [[0.0, 150.0, 4.55],                                   # under the holder: ply-top gap
         [50.0, 0.0, 10.0],                                    # in the hole
         [90.0, 0.0, 2.2],                                     # below-inside of the inner edge
         [150.0, 0.0, 5.7]]                                    # 0.5 mm into the holder
    check(h, X, [0.65, 44.2, dc, -0.5],
          [[0, 0, -1], [-1, 0, 0], [-4.2 / dc, 0, -3.0 / dc], [0, 0, -1]],
          [[0, 150, 5.2], [94.2, 0, 10], [94.2, 0, 5.2], [150, 0, 5.2]], atol=1e-12)
    # rounded inner edge (fillet 5 mm, centre at r = 99.2, z = 10.2): a point below the fillet
    # at 45° is at distance |p − c| − 5 from it, along the radial line through the centre
    hf = BlankHolder(inner_radius=94.2, outer_radius=220.0, z_bottom=5.2, thickness=20.0,
                     fillet_radius=5.0)
    c = np.array([99.2, 10.2])
    d = np.array([-1.0, -1.0]) / math.sqrt(2.0)
    p = c + 7.0 * d                                            # 2 mm outside the fillet
    check(hf, [[p[0], 0.0, p[1]], [150.0, 0.0, 4.55], [96.0, 0.0, 2.2]],
          [2.0, 0.65, math.hypot(96.0 - 99.2, 2.2 - 10.2) - 5.0],
          [[d[0], 0, d[1]], [0, 0, -1],
           [(96.0 - 99.2) / math.hypot(3.2, 8.0), 0, (2.2 - 10.2) / math.hypot(3.2, 8.0)]],
          [[c[0] + 5 * d[0], 0, c[1] + 5 * d[1]], [150, 0, 5.2],
           [99.2 + 5 * (-3.2) / math.hypot(3.2, 8.0), 0, 10.2 + 5 * (-8.0) / math.hypot(3.2, 8.0)]],
          atol=1e-12)
    with pytest.raises(ValueError, match="fillet"):
        BlankHolder(inner_radius=94.2, outer_radius=220.0, z_bottom=5.2, thickness=4.0,
                    fillet_radius=5.0)


def test_points_on_the_surfaces():
    rng = np.random.default_rng(0)
    p = Punch(75.0, 100.0, 0.0)
    th = rng.uniform(-0.5 * math.pi, 0.0, 50)                  # latitude on the head
    ph = rng.uniform(0, 2 * math.pi, 50)
    U = np.column_stack([np.cos(th) * np.cos(ph), np.cos(th) * np.sin(ph), np.sin(th)])
    head = np.array([0, 0, 75.0]) + 75.0 * U
    shank = np.column_stack([75 * np.cos(ph), 75 * np.sin(ph), rng.uniform(75, 175, 50)])
    for X, N in ((head, U), (shank, np.column_stack([np.cos(ph), np.sin(ph), 0 * ph]))):
        g, n, q = p.gap(X)
        assert np.abs(g).max() < 1e-12
        np.testing.assert_allclose(q, X, atol=1e-12)
        np.testing.assert_allclose(n, N, atol=1e-12)
    d = Die(82.2, 10.0, 0.0)
    a = rng.uniform(0.5 * math.pi, math.pi, 50)                # along the fillet
    rf = 92.2 + 10 * np.cos(a)
    fil = np.column_stack([rf * np.cos(ph), rf * np.sin(ph), -10 + 10 * np.sin(a)])
    top = np.column_stack([rng.uniform(92.2, 230, 50) * np.cos(ph),
                           rng.uniform(92.2, 230, 50) * np.sin(ph), 0 * ph])
    wall = np.column_stack([82.2 * np.cos(ph), 82.2 * np.sin(ph), rng.uniform(-100, -10, 50)])
    for X in (fil, top, wall):
        g, n, q = d.gap(X)
        assert np.abs(g).max() < 1e-12
        np.testing.assert_allclose(q, X, atol=1e-12)
    h = BlankHolder(94.2, 220.0, 5.2)
    X = np.column_stack([rng.uniform(94.2, 220, 50), 0 * ph, 5.2 + 0 * ph])
    g, n, _ = h.gap(X)
    assert np.abs(g).max() < 1e-12 and np.allclose(n, [0, 0, -1])


def test_normals_continuous_across_joins():
    """At a fixed offset δ outside, g = δ everywhere and n turns smoothly over the sphere →
    cylinder join, the top plane → fillet → wall joins and around the convex edges."""
    delta = 2.0
    p = Punch(75.0, 100.0, 0.0)
    # meridian of the offset surface: quarter circle of radius R+δ, then the shank line
    t = np.linspace(-0.5 * math.pi, 0.0, 401)
    pts = [np.column_stack([77 * np.cos(t), 0 * t, 75 + 77 * np.sin(t)]),
           np.column_stack([77 + 0 * t[1:], 0 * t[1:], np.linspace(75, 175, 401)[1:]]),
           # round the top edge on a quarter circle of radius δ about (75, 175)
           np.column_stack([75 + 2 * np.cos(0.5 * math.pi * np.linspace(0, 1, 101)), 0 * t[:101],
                            175 + 2 * np.sin(0.5 * math.pi * np.linspace(0, 1, 101))])]
    d = Die(82.2, 10.0, 0.0)
    a = np.linspace(0.5 * math.pi, math.pi, 401)
    dpts = [np.column_stack([np.linspace(140, 92.2, 401), 0 * a, delta + 0 * a]),
            np.column_stack([92.2 + 12 * np.cos(a), 0 * a, -10 + 12 * np.sin(a)]),
            np.column_stack([80.2 + 0 * a, 0 * a, np.linspace(-10, -60, 401)])]
    for tool, parts in ((p, pts), (d, dpts)):
        X = np.concatenate(parts)
        g, n, _ = tool.gap(X)
        np.testing.assert_allclose(g, delta, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-14)
        step = np.linalg.norm(np.diff(X, axis=0), axis=1)
        turn = np.arccos(np.clip(np.einsum("ij,ij->i", n[1:], n[:-1]), -1, 1))
        # the normal turns by at most (step / offset-curve radius): δ = 2 at the sharp edge
        assert turn.max() <= step.max() / delta + 1e-9
    # just either side of the sphere/cylinder and fillet/plane joins
    eps = 1e-9
    g, n, _ = p.gap([[77, 0, 75 - eps], [77, 0, 75 + eps]])
    np.testing.assert_allclose(n, [[1, 0, 0]] * 2, atol=1e-8)
    g, n, _ = d.gap([[92.2 - eps, 0, 2], [92.2 + eps, 0, 2],
                     [80.2, 0, -10 + eps], [80.2, 0, -10 - eps]])
    np.testing.assert_allclose(n, [[0, 0, 1]] * 2 + [[-1, 0, 0]] * 2, atol=1e-8)
    np.testing.assert_allclose(g, 2.0, atol=1e-12)


def _meridian_polyline(pieces, per_arc=20001):
    """The profile pieces of a tool sampled as one (r, z) polyline per piece (arcs by angle,
    ``per_arc`` points: chord sagitta ≤ 1e-8 mm on the 10 mm fillet), for a brute-force
    distance independent of the tools' own profile kernel."""
    out = []
    for piece in pieces:
        if piece[0] == "seg":
            out.append(np.array([piece[1], piece[2]], dtype=float))
        else:
            (cr, cz), rho, th0, th1, _ = piece[1:]
            t = np.linspace(th0, th1, per_arc)
            out.append(np.column_stack([cr + rho * np.cos(t), cz + rho * np.sin(t)]))
    return out


def _polyline_distance(P, lines, chunk=64):
    """Distance of each (r, z) in P (m, 2) to the union of the polylines (``chunk`` points at a
    time: a 20 000-segment arc times all points at once took 1.5 GB)."""
    best = np.full(len(P), np.inf)
    for L in lines:
        a, b = L[:-1], L[1:]
        d = b - a
        dd = np.einsum("ij,ij->i", d, d)
        for i in range(0, len(P), chunk):
            Pc = P[i:i + chunk, None, :]
            t = np.clip(np.einsum("mij,ij->mi", Pc - a[None], d) / dd, 0.0, 1.0)
            q = a[None] + t[..., None] * d[None]
            best[i:i + chunk] = np.minimum(best[i:i + chunk],
                                           np.linalg.norm(Pc - q, axis=2).min(axis=1))
    return best


def test_distance_against_a_sampled_profile():
    """|g| of every analytic tool equals the brute-force distance to its meridian profile sampled
    densely (arcs by angle, so points beside, behind and at the centre of each fillet test the
    arc's angular range), the sign is that of the point's side of the closed meridian polygon
    (matplotlib-free even-odd test), and ``gap_at_nodes`` (the solver's in-place query) gives
    the same g and n as ``gap``."""
    rng = np.random.default_rng(11)
    tools = [Punch(75.0, 100.0, 3.0, center=(2.0, -1.0)), Die(82.2, 10.0, -1.0),
             BlankHolder(94.2, 220.0, 5.2, fillet_radius=4.0)]
    for tool in tools:
        pieces = tool._local_profile()
        lines = _meridian_polyline(pieces)
        (rmin, rmax, zmin, zmax) = tool._profile_cached()[1]
        # around the whole profile, and concentrated around each arc (centre included)
        rz = [rng.uniform([0.0, zmin - 15], [rmax + 15, zmax + 15], size=(600, 2))]
        for piece in pieces:
            if piece[0] == "arc":
                (cr, cz), rho = piece[1], piece[2]
                rz.append(np.array([[cr, cz]]))
                rz.append(rng.uniform([cr - 2 * rho, cz - 2 * rho], [cr + 2 * rho, cz + 2 * rho],
                                      size=(400, 2)))
        rz = np.concatenate(rz)
        rz = rz[rz[:, 0] > 1e-3]
        phi = rng.uniform(0, 2 * math.pi, len(rz))
        c = tool.position
        X = np.column_stack([c[0] + rz[:, 0] * np.cos(phi), c[1] + rz[:, 0] * np.sin(phi),
                             c[2] + rz[:, 1]])
        g, n, _ = tool.gap(X)
        np.testing.assert_allclose(np.abs(g), _polyline_distance(rz, lines), rtol=0, atol=1e-7)
        # sign: even-odd crossings of the closed polygon (the punch's closed by the axis)
        poly = np.concatenate([L[:-1] for L in lines] + [lines[-1][-1:]])
        inside = np.zeros(len(rz), dtype=bool)
        for (r0, z0), (r1, z1) in zip(poly, np.roll(poly, -1, axis=0)):
            cross = (z0 > rz[:, 1]) != (z1 > rz[:, 1])
            with np.errstate(divide="ignore", invalid="ignore"):
                r_at = r0 + (rz[:, 1] - z0) * (r1 - r0) / (z1 - z0)
            inside ^= cross & (rz[:, 0] < r_at)
        far = np.abs(g) > 1e-6
        assert np.array_equal(g[far] < 0, inside[far])
        nodes = rng.permutation(len(X))[: len(X) // 2]
        gn, nn = np.empty(nodes.size), np.empty((nodes.size, 3))
        tool.gap_at_nodes(X.reshape(-1), nodes, gn, nn)
        np.testing.assert_array_equal(gn, g[nodes])
        np.testing.assert_array_equal(nn, n[nodes])


def test_translate_and_positions():
    p = Punch(75.0, 100.0, 10.0)
    p.translate(-30.0)
    assert p.z_tip == pytest.approx(-20.0)
    g, _, _ = p.gap([[0, 0, -25.0]])
    assert g[0] == pytest.approx(5.0)
    p.set_position(3.0)
    np.testing.assert_allclose(p.position, [0, 0, 3.0])
    p.translate([1.0, 2.0, 0.0])
    np.testing.assert_allclose(p.position, [1, 2, 3.0])
    h = BlankHolder(94.2, 220.0, 5.2)
    h.translate(-0.2)
    assert h.gap([[150, 0, 4.0]])[0][0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="translation"):
        p.translate([1.0, 2.0])
    with pytest.raises(ValueError, match="shape"):
        p.gap(np.zeros((4, 2)))
    assert p.gap(np.zeros((0, 3)))[0].shape == (0,)


def test_bad_dimensions():
    with pytest.raises(ValueError, match="punch radius"):
        Punch(radius=-1.0)
    with pytest.raises(ValueError, match="outer radius"):
        Die(opening_radius=100.0, fillet_radius=10.0, outer_radius=105.0)
    with pytest.raises(ValueError, match="inner radius"):
        BlankHolder(inner_radius=200.0, outer_radius=150.0)
    with pytest.raises(ValueError, match="leaves no room"):
        HemisphereTooling(die_opening_radius=78.0)


def test_default_holder_mass_is_the_holder_solid():
    """HemisphereTooling.holder_mass (Pappus, closed form) against the volume of the solid the
    contact sees: 2π ∫∫ r [g(r, z) < 0] dr dz over the holder's own signed distance, midpoint
    rule on a 0.04 mm grid. A 15 mm fillet takes 1.2 % off the ring: the test tells it."""
    t = HemisphereTooling(holder_fillet_radius=15.0)
    holder = t.holder()
    dr = 0.04
    r = np.arange(t.holder_inner + 0.5 * dr, t.holder_outer_radius, dr)
    z = np.arange(t.holder_bottom + 0.5 * dr, t.holder_bottom + t.holder_thickness, dr)
    R, Z = np.meshgrid(r, z, indexing="ij")
    g, _, _ = holder.gap(np.c_[R.ravel(), np.zeros(R.size), Z.ravel()])
    volume = 2.0 * np.pi * float(np.sum(R.ravel()[g < 0.0])) * dr * dr
    ring = np.pi * (t.holder_outer_radius ** 2 - t.holder_inner ** 2) * t.holder_thickness
    assert 1.0 - volume / ring > 0.01                          # the fillet matters at this size
    assert t.holder_mass() == pytest.approx(7.85e-9 * volume, rel=2e-4)
    assert t.holder_mass(density=1.0) == pytest.approx(volume, rel=2e-4)
    # the default tooling: about 19.5 kg of steel
    assert HemisphereTooling().holder_mass() == pytest.approx(0.0195, rel=0.01)


def test_hemisphere_tooling_defaults():
    t = HemisphereTooling()
    assert t.stack_thickness == pytest.approx(5.2)
    assert t.opening_radius == pytest.approx(82.2)             # 75 + 4·1.3 + 2
    assert t.holder_inner == pytest.approx(94.2)               # opening + fillet + 2
    assert t.ply_z(0) == pytest.approx(0.65) and t.ply_z(3) == pytest.approx(4.55)
    punch, die, holder = ht.analytic_tools(t)
    assert punch.z_tip == pytest.approx(6.2) and holder.z_bottom == pytest.approx(5.2)
    # every ply mid-surface is h/2 from the die (ply 0) or the holder (ply 3)
    assert die.gap([[150, 0, t.ply_z(0)]])[0][0] == pytest.approx(0.65)
    assert holder.gap([[150, 0, t.ply_z(3)]])[0][0] == pytest.approx(0.65)
    m = t.punch_motion(0.01)
    np.testing.assert_allclose(m.displacement(0.0), 0.0)
    np.testing.assert_allclose(m.displacement(0.01), [0, 0, -75.0])
    np.testing.assert_allclose(m.displacement(0.005), [0, 0, -37.5])
    e = 1e-7
    v_fd = (m.displacement(0.003 + e) - m.displacement(0.003 - e)) / (2 * e)
    np.testing.assert_allclose(m.velocity(0.003), v_fd, rtol=1e-6)
    np.testing.assert_allclose(m.velocity(0.0), 0.0)
    with pytest.raises(ValueError, match="ramp"):
        PrescribedMotion(1.0, 1.0, ramp="cubic")


def test_candidates_superset():
    rng = np.random.default_rng(3)
    X = rng.uniform([-250, -250, -110], [250, 250, 200], size=(40000, 3))
    for tool in HemisphereTooling().tools():
        for radius in (1.0, 5.0, 20.0):
            g, _, _ = tool.gap(X)
            c = tool.candidates(X, radius)
            near = np.flatnonzero(np.abs(g) < radius)
            assert np.isin(near, c).all()
            assert c.size < X.shape[0]
    die = Die(82.2, 10.0, 0.0)
    assert die.candidates([[0.0, 0.0, 1.0]], 5.0).size == 0   # over the opening: culled


# ------------------------------------------------------------------------ meshed tools
@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    """The SMALL tooling meshed at the sizes of the convergence test."""
    out = {}
    for size, which in ((4.0, ("punch", "die", "holder")), (2.0, ("punch", "die")),
                        (1.0, ("die",))):
        d = tmp_path_factory.mktemp(f"tooling_{size:g}")
        out[size] = ht.build_tooling(SMALL, d, size=size, which=which)
    return out


def _working_points(tool, n, rng):
    """Points between 0.5 mm inside and 3 mm outside the working surfaces (punch: head and
    lower shank; die: top, fillet and wall, not over the middle of the opening)."""
    lo, hi = tool.bbox()
    X = rng.uniform(lo - 3, hi + 3, size=(n, 3))
    g, _, q = tool.gap(X)
    keep = (g > -0.5) & (g < 3.0)
    if isinstance(tool, Punch):
        keep &= q[:, 2] < tool.z_tip + tool.radius + 10.0
    else:
        keep &= (np.hypot(q[:, 0], q[:, 1]) < tool.outer_radius - 1.0)
        keep &= q[:, 2] > tool.z_top - tool.thickness + 1.0
        keep &= np.hypot(X[:, 0], X[:, 1]) > 20.0
    return X[keep]


def _surface_pieces(tool, P):
    """(on, radius): on[i, k] whether point i lies on the smooth piece k of the surface of the
    punch or die ``tool`` (within 1e-6 mm), radius[k] the smallest radius of curvature of
    piece k (inf for a plane)."""
    r = np.hypot(P[:, 0] - tool.center[0], P[:, 1] - tool.center[1])
    tol = 1e-6
    if isinstance(tool, Punch):
        R, L = tool.radius, tool.shank_length
        z = P[:, 2] - tool.z_tip
        on = [np.abs(np.hypot(r, z - R) - R) < tol,                     # head (sphere)
              np.abs(r - R) < tol,                                     # shank (cylinder)
              np.abs(z - R - L) < tol]                                 # top (plane)
        return np.column_stack(on), np.array([R, R, np.inf])
    Ro, rf, Rout, T = tool.opening_radius, tool.fillet_radius, tool.outer_radius, tool.thickness
    z = P[:, 2] - tool.z_top
    on = [np.abs(z) < tol, np.abs(z + T) < tol,                            # top, bottom
          np.abs(np.hypot(r - Ro - rf, z + rf) - rf) < tol,               # fillet (torus)
          np.abs(r - Ro) < tol, np.abs(r - Rout) < tol]                   # wall, outer side
    return np.column_stack(on), np.array([np.inf, np.inf, rf, Ro, Rout])


def _chordal_bound(tool, mesh):
    """(largest distance, largest normal angle in degrees) between the working surfaces of
    ``tool`` and the triangles of ``mesh``, from closed forms: a triangle whose vertices lie on
    a surface of curvature radius ≥ ρ, with circumradius R_c (R_c = abc/(4·area)), is within
    the sagitta ρ − √(ρ² − R_c²) ≈ R_c²/(2ρ) of it (for a sphere the triangle's plane cuts it
    in the circumcircle; for chords of length ``size`` the bound is size²/(8ρ)) and its normal
    within asin(R_c/ρ) of the surface's over it. A triangle on one piece takes that piece's ρ
    (a plane: 0 and 0°), one spanning pieces the smallest ρ among them. The die's outer side and
    bottom (not working surfaces, left out of the working points) are left out here too."""
    V, T = mesh.vertices, mesh.triangles
    on, radius = _surface_pieces(tool, V)
    assert on.any(axis=1).all()                                # every vertex on the surface
    a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    la, lb, lc = (np.linalg.norm(b - c, axis=1), np.linalg.norm(c - a, axis=1),
                  np.linalg.norm(a - b, axis=1))
    Rc = la * lb * lc / (2.0 * np.linalg.norm(np.cross(b - a, c - a), axis=1))
    common = on[T[:, 0]] & on[T[:, 1]] & on[T[:, 2]]
    touched = on[T[:, 0]] | on[T[:, 1]] | on[T[:, 2]]
    rho = np.where(common.any(axis=1), np.where(common, radius, np.inf).min(axis=1),
                   np.where(touched, radius, np.inf).min(axis=1))
    if not isinstance(tool, Punch):
        r = np.hypot(V[:, 0] - tool.center[0], V[:, 1] - tool.center[1])
        working = (r < tool.outer_radius - 1.0) & (V[:, 2] > tool.z_top - tool.thickness + 1.0)
        rho[~working[T].all(axis=1)] = np.inf
    curved = np.isfinite(rho)
    assert (Rc[curved] < rho[curved]).all()
    sagitta = rho[curved] - np.sqrt(rho[curved] ** 2 - Rc[curved] ** 2)
    return sagitta.max(), np.degrees(np.arcsin(Rc[curved] / rho[curved]).max())


def test_meshed_vs_analytic(meshes):
    """A meshed punch and die against the exact ones on points around their working surfaces:
    |g_mesh − g_exact| and the distance of the meshed closest point to the exact surface are
    at most the largest distance between the two surfaces (|d(x, A) − d(x, B)| ≤ that
    distance), here the chordal bound of :func:`_chordal_bound` from the meshes' own
    triangles; the normals outside within asin(R_c/ρ); and the error converges at second
    order in the mesh size (the bound ~ size²)."""
    rng = np.random.default_rng(7)
    punch, die, _ = SMALL.tools()
    for name, tool, sizes in (("punch", punch, (4.0, 2.0)), ("die", die, (4.0, 2.0, 1.0))):
        X = _working_points(tool, 150000, rng)
        assert X.shape[0] > 5000
        ga, na, _ = tool.gap(X)
        errors = []
        for size in sizes:
            m = MeshedTool.from_file(meshes[size][name])
            assert m.closed and m.components == 1
            bound, max_deg = _chordal_bound(tool, m)
            gm, nm, qm = m.gap(X)
            err = np.abs(gm - ga).max()
            errors.append(err)
            assert err <= bound, (name, size, err, bound)
            # the meshed closest point is on the tool within the same bound
            assert np.abs(tool.gap(qm)[0]).max() <= bound, (name, size, bound)
            out = ga > 0.2
            ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", na[out], nm[out]), -1, 1)))
            assert ang.max() <= max_deg, (name, size, ang.max(), max_deg)
        order = np.log(np.array(errors[:-1]) / errors[1:]) / np.log(2.0)
        assert order.min() > 1.7, (name, errors, order)       # chordal error ~ size²


def test_meshed_sign_and_translation(meshes):
    punch, die, holder = SMALL.tools()
    m = MeshedTool.from_file(meshes[2.0]["punch"])
    assert m.enclosed_volume == pytest.approx(2 / 3 * math.pi * 75 ** 3 + math.pi * 75 ** 2 * 20,
                                              rel=2e-3)
    X = np.array([[0, 0, punch.z_tip - 3.0], [0, 0, punch.z_tip + 2.0], [0, 0, punch.z_tip + 75],
                  [80, 0, punch.z_tip + 80], [70, 0, punch.z_tip + 80]])
    for d in (0.0, -40.0):
        punch.translate(d)
        m.translate(d)
        ga, na, _ = punch.gap(X + [0, 0, d])
        gm, nm, _ = m.gap(X + [0, 0, d])
        np.testing.assert_allclose(gm, ga, atol=0.02)
        np.testing.assert_allclose(np.sign(gm), [1, -1, -1, 1, -1])
    np.testing.assert_allclose(m.position, [0, 0, -40.0])
    # holder: flat pressing face is exact at any mesh size
    mh = MeshedTool.from_file(meshes[4.0]["holder"])
    Y = np.array([[100.0, 0, SMALL.ply_z(3)], [0, 104.0, SMALL.holder_bottom + 1.0]])
    np.testing.assert_allclose(mh.gap(Y)[0], holder.gap(Y)[0], atol=1e-9)
    # candidates: a superset of the points within the radius
    rng = np.random.default_rng(5)
    Z = rng.uniform(*(m.bbox() + [[-15] * 3, [15] * 3]), size=(20000, 3))
    g, _, _ = m.gap(Z)
    for radius in (2.0, 8.0):
        assert np.isin(np.flatnonzero(np.abs(g) < radius), m.candidates(Z, radius)).all()


def test_meshed_neighbour_lists(meshes):
    """Verlet lists built with radius r are exact for points within r − skin after moving by
    at most the skin."""
    m = MeshedTool.from_file(meshes[2.0]["die"])
    rng = np.random.default_rng(11)
    X0 = _working_points(SMALL.die(), 60000, rng)
    nb = m.neighbours(X0, radius=4.0)
    X = X0 + rng.uniform(-1, 1, X0.shape) * (1.0 / math.sqrt(3))  # moved by <= 1 mm
    g, n, q, t = m.query(X)
    gl, nl, ql, tl = m.query(X, neighbours=nb)
    ok = np.abs(g) <= 3.0
    assert ok.sum() > 1000
    np.testing.assert_allclose(gl[ok], g[ok], rtol=0, atol=1e-12)    # ties between triangles
    np.testing.assert_allclose(nl[ok], n[ok], rtol=0, atol=1e-9)     # sharing an edge: same q
    np.testing.assert_allclose(ql[ok], q[ok], rtol=0, atol=1e-12)
    assert (tl[ok] >= 0).all()
    # the solver's in-place query over the same lists: the same g and n
    gn, nn = np.empty(len(X)), np.empty((len(X), 3))
    m.gap_at_nodes(X.reshape(-1), np.arange(len(X)), gn, nn, nb)
    np.testing.assert_array_equal(gn, gl)
    np.testing.assert_array_equal(nn, nl)
    with pytest.raises(ValueError, match="built for"):
        m.query(X[:10], neighbours=nb)


def test_tool_mesh_errors(meshes, tmp_path):
    with pytest.raises(ToolMeshError, match="not found"):
        MeshedTool.from_file(tmp_path / "nothing.msh")
    bad = tmp_path / "garbage.msh"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(ToolMeshError, match="could not be read"):
        MeshedTool.from_file(bad)
    good = MeshedTool.from_file(meshes[4.0]["holder"])
    V, T = good.vertices, good.triangles.copy()
    T1 = T.copy()
    T1[17] = T1[17, [0, 2, 1]]                                 # one triangle flipped
    with pytest.raises(ToolMeshError, match="inconsistent orientation"):
        MeshedTool(V, T1, name="holder")
    with pytest.raises(ToolMeshError, match="point into the tool material"):
        MeshedTool(V, T[:, [0, 2, 1]], name="holder")          # all flipped: inward normals
    fixed = MeshedTool(V, T[:, [0, 2, 1]], flip=True)
    assert fixed.enclosed_volume == pytest.approx(good.enclosed_volume)
    T2 = T.copy()
    T2[3] = [T2[3, 0], T2[3, 0], T2[3, 1]]
    with pytest.raises(ToolMeshError, match="degenerate"):
        MeshedTool(V, T2)
    # an open surface (the pressing face only) is accepted; its side is the normals' side
    _, _, q = good.gap(V[T].mean(axis=1))
    face = np.flatnonzero(np.abs(V[T].mean(axis=1)[:, 2] - SMALL.holder_bottom) < 1e-9)
    o = MeshedTool(V, T[face], name="face")
    assert not o.closed
    assert o.gap([[100.0, 0, SMALL.holder_bottom - 1.0]])[0][0] == pytest.approx(1.0)
    assert o.gap([[100.0, 0, SMALL.holder_bottom + 1.0]])[0][0] == pytest.approx(-1.0)


def test_tooling_script_cli(tmp_path, capsys):
    argv = ["--out", str(tmp_path), "--size", "8", "--punch-shank", "20",
            "--die-outer-radius", "110", "--die-thickness", "15", "--holder-outer-radius", "110",
            "--holder-thickness", "5", "--holder-fillet-radius", "2", "--die-fillet-radius", "8"]
    assert ht.main(argv) == 0
    rec = json.loads((tmp_path / "tooling.json").read_text())
    assert rec["die_opening_radius"] == pytest.approx(82.2)
    assert rec["holder_inner_radius"] == pytest.approx(92.2)   # 82.2 + 8 + 2
    assert rec["die_fillet_radius"] == 8.0 and rec["holder_fillet_radius"] == 2.0
    for k in ("punch", "die", "holder"):
        assert (tmp_path / f"{k}.msh").is_file()
        assert rec["mesh"][k]["triangles"] > 100
    assert "normals within" in capsys.readouterr().out
    assert ht.main(["--out", str(tmp_path), "--die-opening-radius", "70"]) == 2
    assert "leaves no room" in capsys.readouterr().err


def test_tooling_orientation_fallback(tmp_path, monkeypatch):
    """If gmsh's natural mesh orientation disagreed with the parametric normal, the surfaces
    found inward after meshing are reversed and remeshed: simulate it by lying about the
    normal, every surface then starts inward."""
    import gmsh
    real = gmsh.model.getNormal
    monkeypatch.setattr(gmsh.model, "getNormal", lambda tag, uv: [-v for v in real(tag, uv)])
    paths = ht.build_tooling(SMALL, tmp_path, size=8.0, which=("punch", "holder"))
    for k in ("punch", "holder"):
        m = MeshedTool.from_file(paths[k])                     # closed, outward: accepted
        assert m.closed and m.enclosed_volume > 0
