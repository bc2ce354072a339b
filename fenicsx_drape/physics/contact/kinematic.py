r"""Kinematic (penetration-free) tool–ply and ply–ply contact with Coulomb friction:
``[contact] method = "kinematic"`` (docs/method.md §7, "Kinematic contact").

The penalty of :mod:`~fenicsx_drape.physics.contact.law` is a spring k = α m/Δt² that softens
as the step grows. Here the contact is a constraint on the step's end instead: after the
explicit predictor (the update of every other force, the clamps, the implicit yarn tension;
solver.integrator ``implicit``) every node whose gap to a rigid tool, at the tool's position at
tₙ₊₁, is negative is put back on the tool's offset surface and its velocity corrected by an
impulse, a velocity-level (Moreau 1988) contact with a Coulomb cone on the impulse, in the form
Bridson, Fedkiw & Anderson (2002) give for cloth against rigid bodies. No spring: no bound on
the step, no penetration left at the end of a step (beyond a closest-point projection's
round-off), whatever Δt.

The step of one node (lumped mass m, predicted x*, v*; gap g = d(x*) − h/2 < 0, d the tool's
signed distance, n its outward normal at the closest point, v_T the tool's velocity over the
step):

    normal:      x ← x* − g n,   v ← v* + Δv_n n,   Δv_n = −g/Δt_x   (> 0),

so that x_{n+1} = xₙ + Δt_x v_{n+½} still holds and the node is on the offset surface (exactly:
x − g n = closest point + (h/2) n). Friction on the relative tangential velocity
u_t = (v − v_T) − ((v − v_T)·n) n, with the normal impulse per unit mass Δv_n as the cone's
radius:

    |u_t| ≤ μ Δv_n:  stick,  Δv_t = −u_t;      otherwise slip,  Δv_t = −μ Δv_n u_t/|u_t|,
    v ← v + Δv_t,   x ← x + Δt_x Δv_t.

The impulse as a force of the step. With the damped leapfrog of solver.integrator,
m (v_{n+½} − v_{n−½})/Δt = f − c m (v_{n+½} + v_{n−½})/2, the velocity change Δv = Δv_n n + Δv_t
after the predictor is the force

    f_k = m Δv (1/Δt + c/2)

added to that step's equation; it is added to the ply's contact force f_c for the step's work
(as the implicit tension adds its force to f_int), so ΔK = Σ (f_ext − f_int + f_k)·Δₙ − W_damp
still holds to round-off. Its work f_k·Δₙ, Δₙ = Δt v̄, v̄ = ½(v_{n−½} + v_{n+½}), splits exactly
into, with v̄_T the tool's velocity centred the same way (the mean of its last two steps'
velocities, as the penalty's tool work takes it),

    W_tool   = f_k·v̄_T Δt                         (supplied by the tool),
    D_normal = −(f_k·n)(v̄ − v̄_T)·n Δt             (the inelastic normal impulse),
    D_fric   = −f_k,t·(v̄ − v̄_T) Δt                (friction: μ N × slip while slipping,
                                                    N = f_k·n, slip = û·(v̄ − v̄_T) Δt),

(a node sticking to a tool through two steps has v̄ = v̄_T: no dissipation), so
W_ext + W_tool = W_int + K + W_damp + D_fric + D_normal, with nothing stored. A node corrected
several times in a step (two tools, the sweeps of a stack) has one v̄, its final one: the
kernels keep each correction's tangential and normal parts apart (f_fric, f_norm) and the
tools' parts f·v̄_T Δt, and :func:`impulse_work` takes Σ f·v̄ Δt once all are made, so the split
stays exact, D_fric = Σ f_k,t·v̄_T Δt − Σ f_fric·v̄ Δt and D_normal alike.

Ply–ply (node to triangle, :func:`kinematic_ply_contact`; on several ranks every rank sweeps
the gathered plies, :mod:`~fenicsx_drape.physics.contact.gathered`). A slave node a of
ply A penetrating a triangle of ply B (closest point c = Σ w_j x_j, gap g along u, as the penalty
finds them) and the triangle's nodes are moved apart in inverse proportion to their masses,

    λ = −g/W,  W = 1/m_a + Σ w_j²/m_j,   x_a += λ u/m_a,   x_j −= w_j λ u/m_j,

which closes the gap to first order, with P_n = λ/Δt_x the normal momentum; the relative
tangential velocity u_t is stopped, P_t = −u_t/W, while |P_t| ≤ μ P_n, else P_t = −μ P_n û.
The slave gets the momentum P = P_n u + P_t, the triangle's nodes −w_j P: Σ m Δv = (1 − Σ w_j) P
= 0, momentum conserved exactly. Its work F·(v̄_a − Σ w_j v̄_j) Δt (F = P (1/Δt + c/2)) splits
into the normal impulse's and friction's dissipation as for a tool, with the triangle point's
velocity in place of the tool's; nothing is supplied. The tools and the pairs are swept in turn
until no pair finds a penetration beyond :data:`SWEEP_TOLERANCE` of its offset (at most
``[contact] max_sweeps``, :data:`MAX_SWEEPS` by default): a stack on a tool.

A force-controlled tool (a blank holder, ``motion = "force"``) is not a wall the plies are put
back onto: its position is the plies'. It moves by its own dynamics, m_T z̈ = R − F(t), R the
reaction of the impulses by which it pushes nodes that lie on nothing (a wrinkle's crest,
pushed as by any tool), but never below the nodes that lie on something (``supported``: in
contact with a tool or, as slaves, with the ply below at the last projection): there it rests
(:func:`resting_distance`), and the rest of its force, F − R, is a load on the nodes it rests
on in proportion to their area (:func:`touching_weights`, :func:`apply_load`), not a force of
the predictor (it would push them into what they lie on) but the normal force that widens the
friction cone of its own contact (:func:`load_friction`) and, passed down the stack through
the contact triangles' weights (:func:`transmit_load`), of every interface below to the die,
whose reaction it is. Its passes come first in every sweep, so that the tools that hold the
plies and the pairs have the last word on a pinched node: in the first sweep of a step on every
node it finds in it, in the later ones on those that lie on nothing only, which it so holds
down (pushed in the first sweep alone, a crest was pushed back into it by the pair below, by
half the penetration the pair closed, and stayed there: a third of a ply on the flange of the
4-ply hemisphere). Its penetration is measured where it goes at t_{n+1}, at its placement.

The sweeps after a step's first (and, with the implicit yarn tension, the passes the tension
is solved again between, solver.tension_step CoupledProjection) use
:func:`kinematic_tool_contact_accumulated`, :func:`kinematic_ply_contact` with ``accumulate``
and :func:`load_friction` with ``accumulate``, whose Coulomb cone bounds the step's whole
friction impulse (the sum of its sweeps') by μ times its whole normal impulse and load: a
stack's normal impulses are spread over the sweeps, and the pairs move the nodes after the
tools, so that with a cone of one sweep's impulse (the load in the first sweep only) the
interfaces under a resting tool got their load's friction once, before the pairs had coupled
the plies' motion.

Kernels: :func:`kinematic_tool_contact` (one tool's candidate nodes of one ply; the tools'
``gap_at_nodes`` gives g and n), :func:`kinematic_ply_contact` (one pair's slaves),
:func:`residual_penetration` (the largest penetration left, measured again after every tool's
correction) and those of a resting tool above. The orchestration (candidates, the tools'
motion, the statistics) is :class:`~fenicsx_drape.physics.contact.model.ContactModel`'s.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from fenicsx_drape.physics.contact.law import FASTMATH, STAT_ACTIVE, STAT_FX, STAT_FY, STAT_FZ
from fenicsx_drape.physics.contact.ply_contact import closest_triangle, closest_weights
from fenicsx_drape.physics.geometry import U1, U2, U3

#: the scene's ``[contact] method`` values
PENALTY = "penalty"
KINEMATIC = "kinematic"
METHODS = (PENALTY, KINEMATIC)
#: the passes over the tools and the ply pairs in one step (Gauss–Seidel: a pair's correction
#: pushes a node of the lower ply into a tool, the tool's back into the pair; the gap left falls
#: by m_a/(m_a + m_b) ≈ ½ a pass on one ply over a tool, far more slowly in a stack: on the
#: 4-ply hemisphere still 3·10⁻⁴ of the offset after 60 sweeps, so that it runs every step to
#: MAX_SWEEPS): until no pair finds a penetration beyond SWEEP_TOLERANCE of its offset, at most
#: MAX_SWEEPS. Not looser: at 10⁻³ of the offset (1.3 µm between 1.3 mm plies, a tenth of the
#: 1 % of the ply allowed) the 4-ply hemisphere stops after 41 sweeps instead of 60, but a ply
#: that sticks to a tool under another one creeps (the two-ply incline's lower ply moved
#: 0.011 mm while the upper one slid 1.44; it must not move): a tool's cone in each sweep is
#: that sweep's normal impulse, and the sweeps stopped early leave the step's short.
SWEEP_TOLERANCE = 1e-9
#: the least weight of supported nodes at the point a slave lies on (its closest point on the
#: triangle below, Σ w_j s_j) for the slave to count as supported (the scene's
#: ``[contact] support_fraction``): a resting tool presses supported nodes with its load and,
#: after a step's first sweep, pushes only the others. On the 4-ply demo (2026-12-25) the
#: answer moves with it: ½ → 0.75 → 0.9 takes the shear's RMS distance from the unscaled
#: reference from 1.18 to 0.79 and 0.74°, the friction from 1126 to 1344 and 1840 N·mm
#: (reference 3003), the tool penetration left from 0.009 to 0.010 and 0.015 mm
#: (docs/verification.md); not yet checked on other lattices, so the default stays ½.
SUPPORT_FRACTION = 0.5
#: the most sweeps of one step by default (the scene's ``[contact] max_sweeps``): a bound on its
#: cost where the stack converges slowest (the penetration then left is reported as
#: max_penetration_ply). On the 4-ply demo (2026-12-25) 30 moves the cap's shear by 0.65° and
#: doubles the tool penetration left (0.018 mm), 120 moves it by 0.10°.
MAX_SWEEPS = 60


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def step_cone(px, py, pz, sx, sy, sz, lim):
    """The friction increment of a pass after others in a step, within the Coulomb cone of the
    step's whole impulse: p the step's friction so far, s the increment that would stop the
    relative tangential motion (stick), lim the cone's radius μ × (the step's whole normal
    impulse and load), all in the same units. Q = p + s; |Q| ≤ lim: stick, s; otherwise
    lim Q/|Q| − p (the whole friction on the cone's rim)."""
    qx, qy, qz = px + sx, py + sy, pz + sz
    qn = math.sqrt(qx * qx + qy * qy + qz * qz)
    if qn <= lim:
        return sx, sy, sz
    c = lim / qn
    return c * qx - px, c * qy - py, c * qz - pz


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def apply_impulse(x, v, f, f_fric, f_norm, sums, i, vx, vy, vz, tx, ty, tz, fn, nx, ny, nz,
                  scale, dt, dt_x, v_tool_mean):
    """Node i's corrected velocity (vx, vy, vz) applied: x += Δt_x Δv, v ← it, and the force of
    the step's equation that gives this Δv, f_k = s Δv (s = m (1/Δt + c/2)), added to f, its
    tangential part s (tx, ty, tz) to f_fric and its normal part f_n n to f_norm; the tool's
    work of the two parts with its centred velocity v̄_T, into sums (2,) += [f_k,t·v̄_T Δt,
    f_k,n·v̄_T Δt]. Returns (f_k, their sum). ``i`` unsigned (geometry.U3)."""
    e = U3 * i
    dx = dt_x * (vx - v[e])
    dy = dt_x * (vy - v[e + U1])
    dz = dt_x * (vz - v[e + U2])
    fx = scale * (vx - v[e])
    fy = scale * (vy - v[e + U1])
    fz = scale * (vz - v[e + U2])
    x[e] += dx
    x[e + U1] += dy
    x[e + U2] += dz
    v[e] = vx
    v[e + U1] = vy
    v[e + U2] = vz
    f[e] += fx
    f[e + U1] += fy
    f[e + U2] += fz
    ftx, fty, ftz = scale * tx, scale * ty, scale * tz
    f_fric[e] += ftx
    f_fric[e + U1] += fty
    f_fric[e + U2] += ftz
    f_norm[e] += fn * nx
    f_norm[e + U1] += fn * ny
    f_norm[e + U2] += fn * nz
    wt = (ftx * v_tool_mean[0] + fty * v_tool_mean[1] + ftz * v_tool_mean[2]) * dt
    wn = fn * (nx * v_tool_mean[0] + ny * v_tool_mean[1] + nz * v_tool_mean[2]) * dt
    sums[0] += wt
    sums[1] += wn
    return fx, fy, fz, wt + wn


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def kinematic_tool_contact(nodes, gap, normal, x, v, v_tool, v_tool_mean, mass, clamped, area,
                           dt, dt_x, damping, offset, mu, pressed, band, f, f_fric, f_norm,
                           pressure, supported, stats, sums):
    """Project the penetrating candidate nodes of one ply onto one tool's offset surface with
    the Coulomb impulse (module docstring); returns the tool's work W_tool of the step.

    nodes (m,) int: candidate nodes (owned); gap (m,), normal (m, 3): the tool's signed
    distance and outward normal at the predicted positions; x, v (3N,): predicted positions
    and velocities, corrected in place; v_tool (3,): the tool's velocity over the step,
    v_tool_mean (3,) its mean with the last step's, v̄_T; mass (3N,): lumped mass per entry; clamped (3N,) bool: a node with a
    clamped entry is left to its clamp; area (N,): nodal area; dt, dt_x: the velocity and
    position steps; damping: c of the mass-proportional damping; offset: h/2; mu: Coulomb
    coefficient; pressed (N,): the force a resting tool's load presses the node with (its
    cone μ (Δv_n + pressed/(m (1/Δt + c/2))), in contact within ``band`` of the offset surface;
    its reaction into the tool's force and the pressure, not into f); supported (N,) ← 1 at
    the nodes within ``band`` of it (they lie on it). Output: f (3N,) += f_k, of which f_fric (3N,) += its tangential part and
    f_norm (3N,) += its normal part (for :func:`impulse_work`); pressure (N,) += (f_k·n)/area;
    stats (6,): active nodes and Σ f_k added; sums (2,) += [Σ f_k,t·v̄_T Δt, Σ f_k,n·v̄_T Δt]."""
    w_tool = 0.0
    inv_dtx = 1.0 / dt_x
    for c in range(nodes.shape[0]):
        i = np.uint64(nodes[c])
        e = U3 * i
        g = gap[c] - offset
        if g > band:
            continue
        if clamped[e] or clamped[e + U1] or clamped[e + U2]:
            continue
        supported[i] = 1                 # it lies on the tool
        pr = pressed[i]
        if g >= 0.0 and pr == 0.0:
            continue
        nx, ny, nz = normal[c, 0], normal[c, 1], normal[c, 2]
        m = mass[e]
        scale = m * (1.0 / dt + 0.5 * damping)
        # normal: onto the offset surface, the velocity that brings the node there from xₙ
        dvn = -g * inv_dtx if g < 0.0 else 0.0
        vx = v[e] + dvn * nx
        vy = v[e + U1] + dvn * ny
        vz = v[e + U2] + dvn * nz
        # the relative tangential velocity, stopped (stick) or slowed by μ Δv_n (slip)
        rx, ry, rz = vx - v_tool[0], vy - v_tool[1], vz - v_tool[2]
        rn = rx * nx + ry * ny + rz * nz
        ux, uy, uz = rx - rn * nx, ry - rn * ny, rz - rn * nz
        un = math.sqrt(ux * ux + uy * uy + uz * uz)
        lim = mu * (dvn + pr / scale)
        s = 1.0 if un <= lim else lim / un
        tx, ty, tz = -s * ux, -s * uy, -s * uz
        fn = scale * dvn
        fx, fy, fz, w = apply_impulse(x, v, f, f_fric, f_norm, sums, i, vx + tx, vy + ty,
                                      vz + tz, tx, ty, tz, fn, nx, ny, nz, scale, dt, dt_x,
                                      v_tool_mean)
        w_tool += w
        pressure[i] += (fn + pr) / area[i]
        stats[STAT_ACTIVE] += 1.0
        stats[STAT_FX] += fx + pr * nx
        stats[STAT_FY] += fy + pr * ny
        stats[STAT_FZ] += fz + pr * nz
    return w_tool


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def kinematic_tool_contact_accumulated(nodes, gap, normal, x, v, v_tool, v_tool_mean, mass,
                                       clamped, area, dt, dt_x, damping, offset, mu, pressed,
                                       band, f, f_fric, f_norm, pressure, supported, stats,
                                       sums, first=True):
    """:func:`kinematic_tool_contact` for a pass after others in the same step (the implicit
    tension solved again in between, solver.tension_step CoupledProjection): the Coulomb cone
    bounds the step's whole impulse, not this pass's. With the step's normal and friction
    impulses so far per unit mass, P_n = |f_norm|/s, P_t = f_fric/s (s = m (1/Δt + c/2)), and
    this pass's normal Δv_n (as there), the friction impulse is taken again as a whole,

        P_t' = P_t − u_t (stop the relative tangential velocity u_t),
        |P_t'| ≤ μ (P_n + Δv_n + pressed/s):  stick, Δv_t = −u_t;
        otherwise  Δv_t = μ (P_n + Δv_n + pressed/s) P_t'/|P_t'| − P_t,

    so that a node held by the cone of an earlier pass is held again (not only by this pass's
    Δv_n), and a node in contact (P_n > 0) gets its friction even where this pass finds no
    penetration, also where it is farther than ``band`` from the offset surface (lifted a
    little by the tension solved since the pass that pushed it: the band test is for nodes
    without a normal impulse of the step; such a node is not ``supported`` by this pass). ``pressed`` is the load in every pass (not only the first's). On a node's
    first impulse of the step (P_n = P_t = 0) this is :func:`kinematic_tool_contact`.
    Arguments and outputs as there; ``first``: the step's first sweep, whose pressure and tool
    force count the load (once a step)."""
    w_tool = 0.0
    inv_dtx = 1.0 / dt_x
    for c in range(nodes.shape[0]):
        i = np.uint64(nodes[c])
        e = U3 * i
        g = gap[c] - offset
        if clamped[e] or clamped[e + U1] or clamped[e + U2]:
            continue
        m = mass[e]
        scale = m * (1.0 / dt + 0.5 * damping)
        pnx, pny, pnz = f_norm[e] / scale, f_norm[e + U1] / scale, f_norm[e + U2] / scale
        pn = math.sqrt(pnx * pnx + pny * pny + pnz * pnz)
        # the band only for a node without a normal impulse of the step so far: one pushed in
        # an earlier pass and lifted a little by the tension solved since keeps its cone
        if g > band:
            if pn == 0.0:
                continue
        else:
            supported[i] = 1             # it lies on the tool
        pr = pressed[i]
        if g >= 0.0 and pr == 0.0 and pn == 0.0:
            continue
        ptx, pty, ptz = f_fric[e] / scale, f_fric[e + U1] / scale, f_fric[e + U2] / scale
        nx, ny, nz = normal[c, 0], normal[c, 1], normal[c, 2]
        dvn = -g * inv_dtx if g < 0.0 else 0.0
        vx = v[e] + dvn * nx
        vy = v[e + U1] + dvn * ny
        vz = v[e + U2] + dvn * nz
        rx, ry, rz = vx - v_tool[0], vy - v_tool[1], vz - v_tool[2]
        rn = rx * nx + ry * ny + rz * nz
        ux, uy, uz = rx - rn * nx, ry - rn * ny, rz - rn * nz
        # the step's whole friction impulse, taken again (stick), within its whole cone
        tx, ty, tz = step_cone(ptx, pty, ptz, -ux, -uy, -uz, mu * (pn + dvn + pr / scale))
        fn = scale * dvn
        fx, fy, fz, w = apply_impulse(x, v, f, f_fric, f_norm, sums, i, vx + tx, vy + ty,
                                      vz + tz, tx, ty, tz, fn, nx, ny, nz, scale, dt, dt_x,
                                      v_tool_mean)
        w_tool += w
        # the load presses the node once a step: counted in the first sweep's pressure
        prn = pr if first else 0.0
        pressure[i] += (fn + prn) / area[i]
        if pn == 0.0:
            stats[STAT_ACTIVE] += 1.0
        stats[STAT_FX] += fx + prn * nx
        stats[STAT_FY] += fy + prn * ny
        stats[STAT_FZ] += fz + prn * nz
    return w_tool


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def impulse_work(nodes, f_fric, f_norm, v_old, v, dt):
    """(Σ f_fric·v̄ Δt, Σ f_norm·v̄ Δt) over the nodes ``nodes`` (each once), v̄ = ½(v_old + v)
    the final centred velocity, and f_fric, f_norm zeroed there: the work of a step's impulses
    on the plies, all of them, however many passes made them (module docstring)."""
    w_fric = 0.0
    w_norm = 0.0
    for c in range(nodes.shape[0]):
        i = nodes[c]
        for k in range(3 * i, 3 * i + 3):
            vb = 0.5 * (v_old[k] + v[k]) * dt
            w_fric += f_fric[k] * vb
            w_norm += f_norm[k] * vb
            f_fric[k] = 0.0
            f_norm[k] = 0.0
    return w_fric, w_norm


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def residual_penetration(nodes, gap, offset, clamped) -> float:
    """The largest penetration max(0, h/2 − d) of the candidate nodes not clamped (after the
    corrections: what the constraint left)."""
    worst = 0.0
    for c in range(nodes.shape[0]):
        i = nodes[c]
        if clamped[3 * i] or clamped[3 * i + 1] or clamped[3 * i + 2]:
            continue
        p = offset - gap[c]
        if p > worst:
            worst = p
    return worst


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def kinematic_ply_contact(slaves, cand_ptr, cand_tri, cand_d0, motion, reach, track, tri, x_a,
                          v_a, x_b, v_b, mass_a, mass_b, clamped_a, clamped_b, area_a, dt, dt_x,
                          damping, offset, side, lateral_tol, mu, pressed_a, band, apply, f_a,
                          f_b, fric_a, norm_a, fric_b, norm_b, pressure_a, supported_a,
                          supported_b, stats, accumulate=False, first=True,
                          support=SUPPORT_FRACTION) -> float:
    """Ply–ply kinematic contact of ply A's nodes against ply B's triangles (module docstring,
    "Ply–ply"): the contact triangle, closest point c (weights w_j) and gap g along u of each
    slave as :func:`~fenicsx_drape.physics.contact.ply_contact.ply_contact` finds them (the
    same Verlet list, tracked triangle and rounded free edges); a penetrating slave
    (g < 0) and its triangle's nodes are moved apart by the position impulse λ = −g/W,
    W = 1/m_a + Σ w_j²/m_j (a clamped node: 1/m = 0), x_a += λ u/m_a, x_j −= w_j λ u/m_j, and
    the relative tangential velocity stopped (|P_t| ≤ μ P_n) or slowed by the Coulomb impulse,
    P_n = λ/Δt_x, P_t = −u_t/W; the velocities follow (Δv = Δx/Δt_x). Σ m Δv = (1 − Σ w_j) P = 0:
    momentum is conserved exactly. f_a, f_b += m Δv (1/Δt + c/2), their tangential (friction)
    and normal parts also into fric_a, fric_b and norm_a, norm_b (for :func:`impulse_work`);
    pressure_a += F·u/area. pressed_a (N_a,): the force a resting tool's load presses the
    slave with (as in :func:`kinematic_tool_contact`: its cone μ (P_n + pressed/(1/Δt + c/2)),
    in contact within ``band``); supported_a (N_a,) ← 1 at the slaves within ``band`` of a
    triangle that lies on something (the weights of its supported_b nodes ≥ ``support``, ½ by
    default: a stack lies on the die through every ply, not on a fold of the ply below).
    ``apply`` False: only measure. ``accumulate`` (a sweep or pass after others in the same step: the sweeps of a
    stack, the coupled rounds of solver.tension_step CoupledProjection): as
    :func:`kinematic_tool_contact_accumulated` for a tool, the Coulomb cone bounds the step's
    whole friction impulse on the slave, with its step's normal and friction momenta so far
    P_n' = |norm_a|/k, P_t' = fric_a/k (k = 1/Δt + c/2),

        Q = P_t' − u_t/W,   |Q| ≤ μ (P_n' + P_n + pressed/k):  stick, P_t = −u_t/W;
        otherwise  P_t = μ (P_n' + P_n + pressed/k) Q/|Q| − P_t',

    and a slave with P_n' > 0 gets it also where it is no longer within ``band`` (a pass's
    friction, stick-limited, no longer left as it was when the tension solved since, or the
    next sweep, makes it slide); ``first``: the load counted in the pressure (once a step).
    Returns the largest penetration −g found (before any correction)."""
    worst = 0.0
    inv_dtx = 1.0 / dt_x
    kf = 1.0 / dt + 0.5 * damping
    for s in range(slaves.shape[0]):
        a = np.uint64(slaves[s])
        ea = U3 * a
        px, py, pz = x_a[ea], x_a[ea + U1], x_a[ea + U2]
        best, w0, w1, w2 = closest_triangle(px, py, pz, track[s], cand_ptr[s], cand_ptr[s + 1],
                                            cand_tri, cand_d0, motion, reach, tri, x_b)
        track[s] = best
        if best < 0:
            continue
        bu = np.uint64(best)
        j0, j1, j2 = np.uint64(tri[bu, 0]), np.uint64(tri[bu, 1]), np.uint64(tri[bu, 2])
        i0, i1, i2 = U3 * j0, U3 * j1, U3 * j2
        e1x, e1y, e1z = x_b[i1] - x_b[i0], x_b[i1 + U1] - x_b[i0 + U1], x_b[i1 + U2] - x_b[i0 + U2]
        e2x, e2y, e2z = x_b[i2] - x_b[i0], x_b[i2 + U1] - x_b[i0 + U1], x_b[i2 + U2] - x_b[i0 + U2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        nl = side / math.sqrt(nx * nx + ny * ny + nz * nz)
        nx *= nl
        ny *= nl
        nz *= nl                                  # unit, pointing from B towards A
        dx = px - (w0 * x_b[i0] + w1 * x_b[i1] + w2 * x_b[i2])
        dy = py - (w0 * x_b[i0 + U1] + w1 * x_b[i1 + U1] + w2 * x_b[i2 + U1])
        dz = pz - (w0 * x_b[i0 + U2] + w1 * x_b[i1 + U2] + w2 * x_b[i2 + U2])
        dn = dx * nx + dy * ny + dz * nz
        pr = pressed_a[a]
        # the step's normal momentum on the slave so far (accumulate; the slave not clamped)
        pnp = 0.0
        if accumulate:
            pnp = math.sqrt(norm_a[ea] ** 2 + norm_a[ea + U1] ** 2
                            + norm_a[ea + U2] ** 2) / kf
        if dn - offset > band and pnp == 0.0:
            continue
        lx, ly, lz = dx - dn * nx, dy - dn * ny, dz - dn * nz
        lat2 = lx * lx + ly * ly + lz * lz
        if lat2 > lateral_tol * lateral_tol:
            continue
        # the gap and its direction as the penalty kernel takes them (ply_contact.ply_contact)
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dn > 0.0 and dist > 1e-12 * offset:
            g = dist - offset
            if g > band and pnp == 0.0:
                continue
            nx, ny, nz = dx / dist, dy / dist, dz / dist
        elif lat2 > 1e-24 * offset * offset:
            lat = math.sqrt(lat2)
            g = lat - offset
            nx, ny, nz = lx / lat, ly / lat, lz / lat
        else:
            g = dn - offset
        if -g > worst:
            worst = -g
        if not apply:
            continue
        if (pnp == 0.0 or g <= band) and (w0 * supported_b[j0]
                                          + w1 * supported_b[j1]
                                          + w2 * supported_b[j2]) >= support:
            supported_a[a] = 1
        if g >= 0.0 and pr == 0.0 and pnp == 0.0:
            continue
        # inverse masses (a clamped node does not move)
        ia = 0.0 if (clamped_a[ea] or clamped_a[ea + U1] or clamped_a[ea + U2]) \
            else 1.0 / mass_a[ea]
        ib0 = 0.0 if (clamped_b[i0] or clamped_b[i0 + U1] or clamped_b[i0 + U2]) \
            else 1.0 / mass_b[i0]
        ib1 = 0.0 if (clamped_b[i1] or clamped_b[i1 + U1] or clamped_b[i1 + U2]) \
            else 1.0 / mass_b[i1]
        ib2 = 0.0 if (clamped_b[i2] or clamped_b[i2 + U1] or clamped_b[i2 + U2]) \
            else 1.0 / mass_b[i2]
        W = ia + w0 * w0 * ib0 + w1 * w1 * ib1 + w2 * w2 * ib2
        if W <= 0.0:
            continue
        # normal: the momentum P_n = λ/Δt_x along u that closes the gap
        pn = -g / W * inv_dtx if g < 0.0 else 0.0
        # the relative velocity once the normal impulse is applied, its tangential part
        rx = (v_a[ea] + ia * pn * nx) - (w0 * (v_b[i0] - ib0 * w0 * pn * nx)
                                              + w1 * (v_b[i1] - ib1 * w1 * pn * nx)
                                              + w2 * (v_b[i2] - ib2 * w2 * pn * nx))
        ry = (v_a[ea + U1] + ia * pn * ny) - (w0 * (v_b[i0 + U1] - ib0 * w0 * pn * ny)
                                                  + w1 * (v_b[i1 + U1] - ib1 * w1 * pn * ny)
                                                  + w2 * (v_b[i2 + U1] - ib2 * w2 * pn * ny))
        rz = (v_a[ea + U2] + ia * pn * nz) - (w0 * (v_b[i0 + U2] - ib0 * w0 * pn * nz)
                                                  + w1 * (v_b[i1 + U2] - ib1 * w1 * pn * nz)
                                                  + w2 * (v_b[i2 + U2] - ib2 * w2 * pn * nz))
        rn = rx * nx + ry * ny + rz * nz
        ux, uy, uz = rx - rn * nx, ry - rn * ny, rz - rn * nz
        un = math.sqrt(ux * ux + uy * uy + uz * uz)
        # stick: P_t = −u_t/W stops it; slip: |P_t| = μ P_n
        sc = 1.0 / W
        if pnp > 0.0:
            # the step's whole friction impulse within its whole cone (docstring)
            tx, ty, tz = step_cone(fric_a[ea] / kf, fric_a[ea + U1] / kf,
                                   fric_a[ea + U2] / kf, -sc * ux, -sc * uy, -sc * uz,
                                   mu * (pnp + pn + pr / kf))
        else:
            if un * sc > mu * (pn + pr / kf):
                sc = mu * (pn + pr / kf) / un
            tx, ty, tz = -sc * ux, -sc * uy, -sc * uz
        # the whole impulse P on the slave, −w_j P on the triangle's nodes
        Px, Py, Pz = pn * nx + tx, pn * ny + ty, pn * nz + tz
        dva_x, dva_y, dva_z = ia * Px, ia * Py, ia * Pz
        v_a[ea] += dva_x
        v_a[ea + U1] += dva_y
        v_a[ea + U2] += dva_z
        x_a[ea] += dt_x * dva_x
        x_a[ea + U1] += dt_x * dva_y
        x_a[ea + U2] += dt_x * dva_z
        fn = kf * pn
        if ia > 0.0:
            f_a[ea] += kf * Px
            f_a[ea + U1] += kf * Py
            f_a[ea + U2] += kf * Pz
            fric_a[ea] += kf * tx
            fric_a[ea + U1] += kf * ty
            fric_a[ea + U2] += kf * tz
            norm_a[ea] += fn * nx
            norm_a[ea + U1] += fn * ny
            norm_a[ea + U2] += fn * nz
        for q in range(3):
            i = i0 if q == 0 else (i1 if q == 1 else i2)
            w = w0 if q == 0 else (w1 if q == 1 else w2)
            ib = ib0 if q == 0 else (ib1 if q == 1 else ib2)
            if ib == 0.0:
                continue
            for k in range(3):
                P = Px if k == 0 else (Py if k == 1 else Pz)
                dv = -w * ib * P
                ik = i + np.uint64(k)
                v_b[ik] += dv
                x_b[ik] += dt_x * dv
                f_b[ik] -= w * kf * P
            fric_b[i] -= w * kf * tx
            fric_b[i + U1] -= w * kf * ty
            fric_b[i + U2] -= w * kf * tz
            norm_b[i] -= w * fn * nx
            norm_b[i + U1] -= w * fn * ny
            norm_b[i + U2] -= w * fn * nz
        pressure_a[a] += (fn + (pr if first else 0.0)) / area_a[a]
        stats[STAT_ACTIVE] += 1.0
        stats[STAT_FX] += kf * Px
        stats[STAT_FY] += kf * Py
        stats[STAT_FZ] += kf * Pz
    return worst


# --- a force-controlled tool resting on the plies ------------------------------------------------

@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def resting_distance(nodes, gap, normal, offset, clamped, supported) -> float:
    """How far a tool pushed along −z can move down until it rests on the candidate nodes that
    lie on something (``supported``): min (d − h/2)/(−n_z) over those not clamped whose tool
    normal faces down the push (−n_z ≥ ½); negative: up; inf: none."""
    best = np.inf
    for c in range(nodes.shape[0]):
        i = nodes[c]
        if not supported[i] or clamped[3 * i] or clamped[3 * i + 1] or clamped[3 * i + 2]:
            continue
        nz = -normal[c, 2]
        if nz < 0.5:
            continue
        s = (gap[c] - offset) / nz
        if s < best:
            best = s
    return best


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def touching_weights(nodes, gap, normal, offset, clamped, supported, area, band, w) -> float:
    """w (m,) ← a_i of the supported facing nodes within ``band`` of the tool's offset surface
    (the nodes it rests on), 0 elsewhere; returns Σ w_i (−n_z,i), so that loads F w_i n_i/Σ have
    the z-sum −F."""
    total = 0.0
    for c in range(nodes.shape[0]):
        i = nodes[c]
        w[c] = 0.0
        if not supported[i] or clamped[3 * i] or clamped[3 * i + 1] or clamped[3 * i + 2]:
            continue
        nz = -normal[c, 2]
        if nz < 0.5 or gap[c] - offset > band:
            continue
        w[c] = area[i]
        total += area[i] * nz
    return total


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def apply_load(nodes, normal, w, scale, load, stats) -> None:
    """The tool's force on the nodes it rests on, load_i = scale w_i n_i (Σ load_z = −F for
    scale = F/Σ w_j (−n_z,j)), into load (3N,) (zeroed at the candidates first): not a force
    of the predictor, the nodes rest on what is below, to which the load goes
    (:func:`transmit_load`); its sum and the nodes into stats."""
    for c in range(nodes.shape[0]):
        i = nodes[c]
        for k in range(3):
            load[3 * i + k] = scale * w[c] * normal[c, k]
        if w[c] > 0.0:
            stats[STAT_ACTIVE] += 1.0
            stats[STAT_FX] += load[3 * i]
            stats[STAT_FY] += load[3 * i + 1]
            stats[STAT_FZ] += load[3 * i + 2]


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def load_friction(nodes, load, x, v, v_tool, v_tool_mean, mass, clamped, dt, dt_x, damping, mu,
                  f, f_fric, stats, sums, accumulate=False) -> float:
    """Coulomb friction of a resting tool on the nodes it presses with ``load`` (3N,): the
    relative tangential velocity u_t (to the tool, in the plane normal to the load) stopped if
    the force that does it, m |u_t| (1/Δt + c/2), is ≤ μ |load|, else slowed by that much;
    x, v, f (3N,) as :func:`kinematic_tool_contact`, the friction force into f_fric and its
    Σ f·v̄_T Δt into sums[0]. Returns the tool's work of it. ``accumulate`` (a pass after
    others in the step, the tension solved again in between): the cone bounds the step's whole
    friction impulse per unit mass, P_t = f_fric/(m k) so far (k = 1/Δt + c/2),
    Q = P_t − u_t, |Q| ≤ μ|load|/(m k): stick, Δv_t = −u_t; otherwise
    Δv_t = μ|load|/(m k) Q/|Q| − P_t (as :func:`kinematic_tool_contact_accumulated`)."""
    kf = 1.0 / dt + 0.5 * damping
    w_tool = 0.0
    for c in range(nodes.shape[0]):
        i = nodes[c]
        lx, ly, lz = load[3 * i], load[3 * i + 1], load[3 * i + 2]
        ln = math.sqrt(lx * lx + ly * ly + lz * lz)
        if ln == 0.0 or clamped[3 * i] or clamped[3 * i + 1] or clamped[3 * i + 2]:
            continue
        nx, ny, nz = lx / ln, ly / ln, lz / ln
        rx, ry, rz = v[3 * i] - v_tool[0], v[3 * i + 1] - v_tool[1], v[3 * i + 2] - v_tool[2]
        rn = rx * nx + ry * ny + rz * nz
        ux, uy, uz = rx - rn * nx, ry - rn * ny, rz - rn * nz
        un = math.sqrt(ux * ux + uy * uy + uz * uz)
        m = mass[3 * i]
        lim = mu * ln / (m * kf)
        if accumulate:
            tx, ty, tz = step_cone(f_fric[3 * i] / (m * kf), f_fric[3 * i + 1] / (m * kf),
                                   f_fric[3 * i + 2] / (m * kf), -ux, -uy, -uz, lim)
        else:
            s = 1.0 if un <= lim else lim / un
            tx, ty, tz = -s * ux, -s * uy, -s * uz
        v[3 * i] += tx
        v[3 * i + 1] += ty
        v[3 * i + 2] += tz
        x[3 * i] += dt_x * tx
        x[3 * i + 1] += dt_x * ty
        x[3 * i + 2] += dt_x * tz
        fx, fy, fz = m * kf * tx, m * kf * ty, m * kf * tz
        f[3 * i] += fx
        f[3 * i + 1] += fy
        f[3 * i + 2] += fz
        f_fric[3 * i] += fx
        f_fric[3 * i + 1] += fy
        f_fric[3 * i + 2] += fz
        wt = (fx * v_tool_mean[0] + fy * v_tool_mean[1] + fz * v_tool_mean[2]) * dt
        sums[0] += wt
        w_tool += wt
        stats[STAT_FX] += fx
        stats[STAT_FY] += fy
        stats[STAT_FZ] += fz
    return w_tool


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def transmit_load(slaves, track, tri, x_a, x_b, offset, band, pressed_a, pressed_b) -> None:
    """The force pressing the slaves of ply A (a resting tool's load, from above) passed to the
    nodes of their contact triangles of ply B, pressed_b[j] += w_j pressed_a[a] (w the weights
    of the closest point), for the slaves within ``band`` of B's offset surface."""
    for s in range(slaves.shape[0]):
        a = slaves[s]
        pr = pressed_a[a]
        t = track[s]
        if pr == 0.0 or t < 0:
            continue
        i0, i1, i2 = 3 * tri[t, 0], 3 * tri[t, 1], 3 * tri[t, 2]
        px, py, pz = x_a[3 * a], x_a[3 * a + 1], x_a[3 * a + 2]
        w0, w1, w2 = closest_weights(px, py, pz, x_b[i0], x_b[i0 + 1], x_b[i0 + 2],
                                     x_b[i1], x_b[i1 + 1], x_b[i1 + 2],
                                     x_b[i2], x_b[i2 + 1], x_b[i2 + 2])
        dx = px - (w0 * x_b[i0] + w1 * x_b[i1] + w2 * x_b[i2])
        dy = py - (w0 * x_b[i0 + 1] + w1 * x_b[i1 + 1] + w2 * x_b[i2 + 1])
        dz = pz - (w0 * x_b[i0 + 2] + w1 * x_b[i1 + 2] + w2 * x_b[i2 + 2])
        if math.sqrt(dx * dx + dy * dy + dz * dz) - offset > band:
            continue
        pressed_b[tri[t, 0]] += w0 * pr
        pressed_b[tri[t, 1]] += w1 * pr
        pressed_b[tri[t, 2]] += w2 * pr
