r"""The explicit central-difference update of a ply's owned entries and its energy increments
(docs/method.md §6).

With lumped mass m, the ply's forces f = f_ext + f_c − f_int(xₙ) and mass-proportional damping c,

    m (v_{n+½} − v_{n−½}) / Δt = f − c m (v_{n+½} + v_{n−½}) / 2,    x_{n+1} = xₙ + Δt v_{n+½},

and the work of each force over [t_{n−½}, t_{n+½}], Δₙ = ½Δt (v_{n−½} + v_{n+½}):

    W_int += f_int·Δₙ,  W_ext += (f_ext + R)·Δₙ,  W_damping += c m ½(v_{n−½} + v_{n+½})·Δₙ,

R the reaction of the clamped entries. Compiled loops over flat arrays, no allocation;
:func:`advance_plies` runs them over the plies.

A ply no clamp holds (``PlyState.free``) is advanced by one fused pass (:func:`free_ply_step`);
the others by the update, the clamps' prescribed motion, then the energy increments. The work
of every term's labelled shares (``PlyState.works``) is summed into ``work`` by label, that of
a ply's contact force f_c (when a term adds to it) into ``PlyState.contact_work``.
"""

from __future__ import annotations

import numba
import numpy as np


def advance_plies(plies, clamps, t_new, dt, dt_x, damping, acc, work, implicit=()) -> None:
    """xₙ → xₙ₊₁, v_{n−½} → v_{n+½} of every ply with the forces at tₙ, the clamped entries
    moved to their prescribed positions at ``t_new``, and the energy increments: [W_int, W_ext,
    W_damping] into ``acc``, the shares into ``work`` (label → Σ f·Δ). ``dt`` the velocity
    step tₙ₊½ − tₙ₋½, ``dt_x`` the position step tₙ₊₁ − tₙ. ``implicit``: terms that correct
    the step after the clamps and before the energy increments (``project(dt, dt_x, damping)``:
    the implicit yarn tension, solver.tension_step; kinematic contact, contact.kinematic,
    which adds the force of its impulses to f_c; their plies are not ``free``)."""
    for st in plies:
        with_contact = st.f_c is not None
        if st.free:
            # no clamped entry: the update and the energy increments in one pass (with the
            # work of the first of the terms' shares, the others after it)
            f_c = st.f_c if with_contact else st.f_ext
            label, f_w = st.works[0] if st.works else (None, st.f_ext)
            w_term, w_c = free_ply_step(st.ply.x, st.v, st.v_old, st.f_int, st.f_ext, f_c,
                                        f_w, st.inv_mass, st.ply.mass, dt, damping, st.n3,
                                        dt_x, with_contact, label is not None, acc)
            if label is not None:
                work[label] += w_term
            for label, f_w in st.works[1:]:
                work[label] += work_increment(f_w, st.v_old, st.v, dt, st.n3)
            if with_contact:
                st.contact_work += w_c
            continue
        f = st.f_ext
        if with_contact:
            np.add(st.f_ext, st.f_c, out=st.f_tot)
            f = st.f_tot
        central_difference_step(st.ply.x, st.v, st.v_old, st.f_int, f, st.inv_mass, dt,
                                damping, st.n3, dt_x)
    for c in clamps:
        st = plies[c.ply]
        c.apply(t_new, st.ply.x, st.v, dt_x)
    for term in implicit:
        term.project(dt, dt_x, damping)
    for st in plies:
        if st.free:
            continue
        accumulate_energy(st.f_int, st.f_ext, st.ply.mass, st.v_old, st.v, st.clamped,
                          damping, dt, st.n3, acc)
        for label, f_w in st.works:
            work[label] += work_increment(f_w, st.v_old, st.v, dt, st.n3)
        if st.f_c is not None:
            st.contact_work += work_increment(st.f_c, st.v_old, st.v, dt, st.n3)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def accumulate_energy(f_int, f_ext, mass, v_old, v_new, clamped, damping, dt, n3, acc):
    """Add this step's increments to acc = [W_int, W_ext, W_damping] (owned entries)."""
    w_int = 0.0
    w_ext = 0.0
    w_damp = 0.0
    for i in range(n3):
        d = 0.5 * dt * (v_old[i] + v_new[i])
        w_int += f_int[i] * d
        if clamped[i]:
            w_ext += (mass[i] * (v_new[i] - v_old[i]) / dt + f_int[i]) * d
        else:
            w_ext += f_ext[i] * d
            w_damp += damping * mass[i] * 0.5 * (v_old[i] + v_new[i]) * d
    acc[0] += w_int
    acc[1] += w_ext
    acc[2] += w_damp


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def central_difference_step(x, v, v_old, f_int, f_ext, inv_mass, dt, damping, n3, dt_x):
    """v_old ← v; advance v and x of the owned entries by one damped central-difference step:
    the velocity over ``dt`` = tₙ₊½ − tₙ₋½, the position over ``dt_x`` = tₙ₊₁ − tₙ (the two
    differ at the one step where the step size changes: dt = ½(Δt_old + Δt_new))."""
    a = 1.0 - 0.5 * damping * dt
    b = 1.0 / (1.0 + 0.5 * damping * dt)
    for i in range(n3):
        v_old[i] = v[i]
        v[i] = (a * v[i] + dt * inv_mass[i] * (f_ext[i] - f_int[i])) * b
        x[i] += dt_x * v[i]


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def free_ply_step(x, v, v_old, f_int, f_ext, f_c, f_bend, inv_mass, mass, dt, damping, n3, dt_x,
                  with_contact, with_bending, acc):
    """One pass over the owned entries of a ply without clamped entries doing, per entry i,
    what :func:`central_difference_step`, :func:`accumulate_energy` and the bending and contact
    :func:`work_increment` do in four (each reading v_old and v again):

        f = f_ext + f_c (with contact),   v_old ← v,   v ← (a v + Δt m⁻¹ (f − f_int)) b,
        x ← x + Δt_x v,   Δ = ½Δt (v_old + v),
        W_int += f_int·Δ,  W_ext += f_ext·Δ,  W_damp += c m ½(v_old + v)·Δ   (into acc),

    a = 1 − ½cΔt, b = 1/(1 + ½cΔt). Returns the bending work f_bend·Δ and the contact work
    f_c·Δ of the step (0 for what the ply does not have). Positions and velocities are those of
    the four loops; the sums equal theirs to round-off (a different order of the additions, and
    the sums of f·(v_old + v) and m (v_old + v)² taken before their factors ½Δt and ¼cΔt)."""
    a = 1.0 - 0.5 * damping * dt
    b = 1.0 / (1.0 + 0.5 * damping * dt)
    # the sums of f·(v_old + v) and m (v_old + v)², their factors ½Δt and ¼cΔt once at the end
    w_int = 0.0
    w_ext = 0.0
    w_damp = 0.0
    w_bend = 0.0
    w_c = 0.0
    for i in range(n3):
        vo = v[i]
        fe = f_ext[i]
        f = fe + f_c[i] if with_contact else fe
        vn = (a * vo + dt * inv_mass[i] * (f - f_int[i])) * b
        v_old[i] = vo
        v[i] = vn
        x[i] += dt_x * vn
        s = vo + vn
        w_int += f_int[i] * s
        w_ext += fe * s
        w_damp += mass[i] * s * s
        if with_bending:
            w_bend += f_bend[i] * s
        if with_contact:
            w_c += f_c[i] * s
    h = 0.5 * dt
    acc[0] += h * w_int
    acc[1] += h * w_ext
    acc[2] += 0.5 * damping * h * w_damp
    return h * w_bend, h * w_c


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def work_increment(f, v_old, v_new, dt, n3):
    """Σ f·½Δt(v_old + v_new) over the owned entries (the bending share of W_int)."""
    w = 0.0
    for i in range(n3):
        w += f[i] * 0.5 * dt * (v_old[i] + v_new[i])
    return w
