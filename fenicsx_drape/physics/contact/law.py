r"""The contact law of both interactions: penalty normal force and regularised Coulomb
friction (:func:`penalty_friction`), and what each kernel call reports (``stats``, ``acc``).

penetration p = max(0, −gap); normal force f_n = k p (+ optional viscous part −c v_n, with
c = 2ζ√(k m), never adhesive: f_n ≥ 0); tangential: a per-pair spring of stiffness k_t with
elastic predictor and return mapping,

    f_t* = R(f_tₙ₋₁) − k_t Δu_t,   Δu_t = Δt (v_rel − (v_rel·n) n),
    |f_t*| ≤ μ f_n: stick, f_t = f_t*;   else slip, f_t = μ f_n f_t*/|f_t*|,

with R the rotation of the stored force into the current tangent plane (magnitude kept). The
stored force is per node–tool (or node–pair) and is reset when the pair was not in contact at
the previous evaluation (``stamp[i] == step − 1``; ``step`` must grow by exactly 1 between
evaluations). v_rel is the velocity of the node relative to the tool (or to the triangle
point, Σ w_j v_j): in the solver v_{n+½} at positions x_{n+1}, so Δu_t is the relative
displacement since the last evaluation.

Friction dissipation: per evaluation, the work the pair's tangential spring takes from the
relative motion on the trapezoidal increment (the solver's, see below) minus the change of its
stored energy E_t = |f_t|²/(2k_t),

    D = −½ (R(f_tₙ₋₁) + f_t)·Δu_t − (|f_t|² − |f_tₙ₋₁|²)/(2k_t)
      = ½ Δs (μ f_n + R(f_tₙ₋₁)·f_t*/|f_t*|),   Δs = (|f_t*| − μ f_n)/k_t

(with k_t Δu_t = R(f_tₙ₋₁) − f_t*): 0 in stick, the slip Δs times the mean of the new cone
radius and the old force along the slip. It is exact for any history of f_n; μ f_n Δs is so
only while f_n (the cone radius) is constant. When a pair that was in contact at the last
evaluation is out of it (:func:`released_friction`), its spring's last force still does its
work on that increment (the trapezoidal increment's other half) and its stored energy is
forgotten:

    D_release = |f_tₙ₋₁|²/(2k_t) − ½ Δt f_tₙ₋₁·v_rel.

On the 1-ply P1 hemisphere (5 mm lattice), whose nodes chatter on the tools (millions of
releases), μ f_n Δs counted 0.2 % of the tool work too much and the releases, uncounted, were
0.3 % of it: energy balance error 1.1e-3 with those counts, 3e-6 with these, on the same run.

Energy bookkeeping
------------------
The kernels report per call ``stats`` = [active nodes, max penetration, stored energy
(Σ ½ k p² + |f_t|²/(2k_t)), Σ f_x, Σ f_y, Σ f_z (force on the ply nodes; the tool's reaction is
minus this)] and accumulate ``acc`` = [friction dissipation Σ (D + D_release), contact damping
dissipation]. With the solver's work convention (force at tₙ times Δₙ = ½Δt(v_{n−½} + v_{n+½}))
the contact work on the plies W_c = Σ f·Δₙ satisfies W_c = W_tool − ΔE_contact − D_friction −
D_contact_damping, W_tool = Σ_tools (Σ f)·Δx_tool the work the moving tools do (tool
displacement over the same Δₙ): Σₙ fₙ·Δₙ = Σₙ ½(fₙ + fₙ₊₁)·(xₙ₊₁ − xₙ) up to a boundary term
≈ ½ Δt f·(v_end − v_start) from the half-step stagger (the kernel's increment is x_{n+1} − x_n,
the solver's Δₙ is centred on tₙ), which does not accumulate (measured −3.75e-4 = −1.5 Δt/T of
D on a 4000-step accelerating slide, exactly that term), and the trapezoidal sum is what D
counts, so

    W_ext (gravity, clamps, tools) = U_int + K + E_contact + D_friction + D_damping
                                     (+ D_contact_damping).
"""

from __future__ import annotations

import math

import numba

#: indices into ``stats`` (overwritten by every kernel call)
STAT_ACTIVE, STAT_MAX_PENETRATION, STAT_ENERGY, STAT_FX, STAT_FY, STAT_FZ = range(6)
N_STATS = 6
#: indices into ``acc`` (accumulated over calls)
ACC_FRICTION, ACC_DAMPING = range(2)
N_ACC = 2

#: fastmath for the contact loops without reassociation: with it, a loop compiled in this process
#: and the same loop loaded from numba's cache gave results differing in the last bits (a
#: checkpoint restart was no longer bitwise the uninterrupted run); contraction, no-NaN/inf and
#: approximate functions keep every result reproducible.
FASTMATH = {"nnan", "ninf", "nsz", "arcp", "contract", "afn"}


# --- the law -------------------------------------------------------------------------------------

@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def penalty_friction(gap, nx, ny, nz, vx, vy, vz, k, kt, mu, c_damp, dt, ft, i, stamp, step):
    """Force on the node (fx, fy, fz), normal force f_n, friction and damping dissipation of
    this evaluation and the stored energy, for a penetrating pair (gap < 0); updates ft[i]."""
    pen = -gap
    vn = vx * nx + vy * ny + vz * nz
    fn_el = k * pen
    fn = fn_el - c_damp * vn
    if fn < 0.0:
        fn = 0.0
    d_damp = (fn - fn_el) * (-vn) * dt
    # stored tangential force, reset for a new contact, rotated into the current tangent plane
    if stamp[i] != step - 1:
        ft[i, 0] = 0.0
        ft[i, 1] = 0.0
        ft[i, 2] = 0.0
    stamp[i] = step
    ox, oy, oz = ft[i, 0], ft[i, 1], ft[i, 2]
    o2 = ox * ox + oy * oy + oz * oz
    on = ox * nx + oy * ny + oz * nz
    px, py, pz = ox - on * nx, oy - on * ny, oz - on * nz
    if on * on > 1e-24 * o2:                      # the tangent plane turned: keep |f_t|
        p2 = px * px + py * py + pz * pz
        if p2 > 0.0:
            sc = math.sqrt(o2 / p2)
            px *= sc
            py *= sc
            pz *= sc
    # elastic predictor
    kdt = kt * dt
    tx = px - kdt * (vx - vn * nx)
    ty = py - kdt * (vy - vn * ny)
    tz = pz - kdt * (vz - vn * nz)
    tn = math.sqrt(tx * tx + ty * ty + tz * tz)
    lim = mu * fn
    d_fric = 0.0
    inv_kt = 1.0 / kt
    if tn > lim:                                  # slip: return to the Coulomb cone
        inv_tn = 1.0 / tn
        sc = lim * inv_tn
        # D = ½ Δs (μ f_n + R(f_tₙ₋₁)·f_t*/|f_t*|): the tangential work minus ΔE_t
        d_fric = 0.5 * (tn - lim) * inv_kt * (lim + (px * tx + py * ty + pz * tz) * inv_tn)
        tx *= sc
        ty *= sc
        tz *= sc
    ft[i, 0], ft[i, 1], ft[i, 2] = tx, ty, tz
    energy = 0.5 * k * pen * pen + 0.5 * (tx * tx + ty * ty + tz * tz) * inv_kt
    return fn * nx + tx, fn * ny + ty, fn * nz + tz, fn, d_fric, d_damp, energy


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def released_friction(vx, vy, vz, kt, dt, ft, i):
    """Friction dissipation of a pair in contact at the last evaluation and out of it at this
    one (``stamp[i] == step − 1``, relative velocity v_rel): the last force's work on the
    increment and its stored energy, D_release = |f_tₙ₋₁|²/(2k_t) − ½ Δt f_tₙ₋₁·v_rel.
    Reads ft[i] (left as it is: the next contact resets it)."""
    ox, oy, oz = ft[i, 0], ft[i, 1], ft[i, 2]
    return 0.5 * (ox * ox + oy * oy + oz * oz) / kt - 0.5 * dt * (ox * vx + oy * vy + oz * vz)


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def tally(stats, acc, g, fx, fy, fz, energy, d_fric, d_damp):
    """One active contact (gap g < 0, force f on the node) into the call's ``stats`` (zeroed
    at the start of each kernel call) and the accumulated dissipation ``acc``."""
    stats[STAT_ACTIVE] += 1.0
    if -g > stats[STAT_MAX_PENETRATION]:
        stats[STAT_MAX_PENETRATION] = -g
    stats[STAT_ENERGY] += energy
    stats[STAT_FX] += fx
    stats[STAT_FY] += fy
    stats[STAT_FZ] += fz
    acc[ACC_FRICTION] += d_fric
    acc[ACC_DAMPING] += d_damp
