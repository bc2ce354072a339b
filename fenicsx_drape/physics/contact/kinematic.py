r"""Kinematic (penetration-free) tool–ply contact with Coulomb friction: ``[contact] method =
"kinematic"`` (docs/method.md §7, "Kinematic contact").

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

(a node sticking to a tool through two steps has v̄ = v̄_T: no dissipation), so W_ext + W_tool = W_int + K + W_damp + D_fric + D_normal, with nothing stored. A node under
two tools at once (a pinch) is corrected by each in turn; the split is then exact per
correction with the velocity after it.

Kernels: :func:`kinematic_tool_contact` (one tool's candidate nodes of one ply; the tools'
``gap_at_nodes`` gives g and n) and :func:`residual_penetration` (the largest penetration left,
measured again after every tool's correction). The orchestration (candidates, the tools'
motion, the statistics) is :class:`~fenicsx_drape.physics.contact.model.ContactModel`'s.
"""

from __future__ import annotations

import math

import numba

from fenicsx_drape.physics.contact.law import (ACC_DAMPING, ACC_FRICTION, FASTMATH, STAT_ACTIVE,
                                               STAT_FX, STAT_FY, STAT_FZ)

#: the scene's ``[contact] method`` values
PENALTY = "penalty"
KINEMATIC = "kinematic"
METHODS = (PENALTY, KINEMATIC)


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def kinematic_tool_contact(nodes, gap, normal, x, v, v_old, v_tool, v_tool_mean, mass, clamped,
                           area, dt, dt_x, damping, offset, mu, f, pressure, stats, acc):
    """Project the penetrating candidate nodes of one ply onto one tool's offset surface with
    the Coulomb impulse (module docstring); returns the tool's work W_tool of the step.

    nodes (m,) int: candidate nodes (owned); gap (m,), normal (m, 3): the tool's signed
    distance and outward normal at the predicted positions; x, v (3N,): predicted positions
    and velocities, corrected in place; v_old (3N,): v_{n−½}; v_tool (3,): the tool's velocity
    over the step, v_tool_mean (3,) its mean with the last step's, v̄_T; mass (3N,): lumped mass per entry; clamped (3N,) bool: a node with a
    clamped entry is left to its clamp; area (N,): nodal area; dt, dt_x: the velocity and
    position steps; damping: c of the mass-proportional damping; offset: h/2; mu: Coulomb
    coefficient. Output: f (3N,) += f_k; pressure (N,) += (f_k·n)/area; stats (6,):
    active nodes and Σ f_k added; acc (2,) += [D_fric, D_normal]."""
    w_tool = 0.0
    inv_dtx = 1.0 / dt_x
    for c in range(nodes.shape[0]):
        i = nodes[c]
        g = gap[c] - offset
        if g >= 0.0:
            continue
        if clamped[3 * i] or clamped[3 * i + 1] or clamped[3 * i + 2]:
            continue
        nx, ny, nz = normal[c, 0], normal[c, 1], normal[c, 2]
        # normal: onto the offset surface, the velocity that brings the node there from xₙ
        dvn = -g * inv_dtx
        vx = v[3 * i] + dvn * nx
        vy = v[3 * i + 1] + dvn * ny
        vz = v[3 * i + 2] + dvn * nz
        # the relative tangential velocity, stopped (stick) or slowed by μ Δv_n (slip)
        rx, ry, rz = vx - v_tool[0], vy - v_tool[1], vz - v_tool[2]
        rn = rx * nx + ry * ny + rz * nz
        ux, uy, uz = rx - rn * nx, ry - rn * ny, rz - rn * nz
        un = math.sqrt(ux * ux + uy * uy + uz * uz)
        lim = mu * dvn
        s = 1.0 if un <= lim else lim / un
        tx, ty, tz = -s * ux, -s * uy, -s * uz
        vx += tx
        vy += ty
        vz += tz
        dx = dt_x * (vx - v[3 * i])
        dy = dt_x * (vy - v[3 * i + 1])
        dz = dt_x * (vz - v[3 * i + 2])
        # f_k = m Δv (1/Δt + c/2): the force of the step's equation that gives this Δv
        m = mass[3 * i]
        scale = m * (1.0 / dt + 0.5 * damping)
        fx = scale * (vx - v[3 * i])
        fy = scale * (vy - v[3 * i + 1])
        fz = scale * (vz - v[3 * i + 2])
        x[3 * i] += dx
        x[3 * i + 1] += dy
        x[3 * i + 2] += dz
        v[3 * i] = vx
        v[3 * i + 1] = vy
        v[3 * i + 2] = vz
        f[3 * i] += fx
        f[3 * i + 1] += fy
        f[3 * i + 2] += fz
        fn = scale * dvn
        pressure[i] += fn / area[i]
        # the work f_k·Δt v̄ split into the tool's, the normal impulse's and friction's
        bx = 0.5 * (v_old[3 * i] + vx) - v_tool_mean[0]
        by = 0.5 * (v_old[3 * i + 1] + vy) - v_tool_mean[1]
        bz = 0.5 * (v_old[3 * i + 2] + vz) - v_tool_mean[2]
        w_tool += (fx * v_tool_mean[0] + fy * v_tool_mean[1] + fz * v_tool_mean[2]) * dt
        acc[ACC_DAMPING] -= fn * (bx * nx + by * ny + bz * nz) * dt
        acc[ACC_FRICTION] -= scale * (tx * bx + ty * by + tz * bz) * dt
        stats[STAT_ACTIVE] += 1.0
        stats[STAT_FX] += fx
        stats[STAT_FY] += fy
        stats[STAT_FZ] += fz
    return w_tool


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
