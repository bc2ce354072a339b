"""The explicit step size: the stable step of the plies' force terms, and following it.

Central differences are stable for Δt ≤ 2/ω_max (docs/method.md §6). Every force term states
its own bound on its ply (``ForceTerm.stable_time_step``: the membrane's element eigenvalues,
the bending estimate, ...); the step is the scene's safety times the least of them at the flat
reference (:func:`reference_time_step`). As the plies deform (shear thins the cells across the
yarns and raises the bending frequency) the bounds are taken again in the current configuration
(:func:`current_stable_time_step`) and the solver lowers its step when it comes too close
(:func:`follow_stable_step`, at the history samples: Δt > step_limit · Δt_crit(now)). The velocity
of the first step at the new size advances over ½(Δt_old + Δt_new), the time between the two
half steps (:func:`set_time_step`, the solver's ``velocity_time_step``), and so do that step's
energy increments; a term told of the change keeps what depends on it (the contact springs
their stiffness).
"""

from __future__ import annotations

import math

from fenicsx_drape.errors import SolverError
from fenicsx_drape.solver.health import in_plane_stability_report
from fenicsx_drape.solver.tension_step import reach_shear

#: the largest Δt/Δt_crit(now) the run lets the deforming plies reach before it lowers the step
#: (unless a term needs more room, Term.step_limit)
STEP_LIMIT = 0.95

#: the bounds results.json reports by name in time_step_info ("<name>_critical", the least over
#: the plies; None where no ply has the term)
REPORTED_BOUNDS = ("membrane", "bending")


def _bounds(plies, comm, deformed: bool) -> list:
    """(seconds, what limits it, ply index, term) of every term with a bound, ply by ply in the
    order of the terms."""
    out = []
    for k, st in enumerate(plies):
        for term in st.terms:
            b = term.stable_time_step(comm, deformed)
            if b is not None:
                out.append((b[0], b[1], k, term))
    return out


def reference_time_step(plies, comm, spec) -> dict:
    """The stable step at the reference (the least bound of any term of any ply, and which one
    it is), the step the run takes (safety × critical, or the scene's own step, refused above
    the critical one) rounded to end at end_time, and the details the log and results.json
    report (time_step_info)."""
    cands = _bounds(plies, comm, deformed=False)
    crit, limited_by, k, _ = min(cands, key=lambda c: c[0])
    safety = spec.time_step_safety
    if spec.time_step > 0.0:
        if spec.time_step > crit:
            raise SolverError(
                f"solver.time_step = {spec.time_step:.4g} s is above the stable step "
                f"{crit:.4g} s ({limited_by}); use time_step = 0 "
                f"for the automatic step {safety * crit:.4g} s")
        dt = spec.time_step
    else:
        dt = safety * crit
    n_steps = max(1, int(math.ceil(spec.end_time / dt - 1e-9)))
    details = next((t.step_details for c, _, j, t in cands if j == k and
                    getattr(t, "step_details", None)), {})
    info = {"time_step": spec.end_time / n_steps, "steps": n_steps, "critical": crit,
            "limited_by": limited_by}
    for name in REPORTED_BOUNDS:
        bounds = [c for c, _, _, t in cands if t.name == name]
        info[f"{name}_critical"] = min(bounds) if bounds else None
    info.update({"wave_speed_estimate": details.get("wave_speed_estimate"),
                 "min_altitude": details.get("min_altitude"), "safety": safety,
                 "initial_time_step": spec.end_time / n_steps, "initial_steps": n_steps,
                 "changes": []})
    return info


def current_stable_time_step(plies, comm) -> tuple:
    """(critical step, what limits it) of the current configuration: the least bound of the
    terms in the configuration of the last force evaluation (the membrane bound of the
    deformed cells, the bending estimate scaled by the thinning of the cells, ...).

    Shear thins the cells across the yarns, and the bending frequency follows (measured in
    tests/test_stability.py): at 47° of shear the step is half the flat one, below the step
    a 0.9 safety had chosen there (the divergences of the stiff wrinkle scene).
    """
    crit, what, _, _ = min(_bounds(plies, comm, deformed=True), key=lambda c: c[0])
    return crit, what


def initial_safety(dt_info: dict) -> float:
    """Δt₀/Δt_crit at the reference: the scene's safety (or its given step) as used."""
    return dt_info["initial_time_step"] / dt_info["critical"]


def step_limit(terms, dt_info: dict) -> float:
    """The largest Δt/Δt_crit the run lets the current configuration reach before it lowers
    the step: :data:`STEP_LIMIT`, or less where a term needs room (the contact penalties,
    α-sum ≤ 4(1 − s²)), and never below the scene's own safety."""
    limit = STEP_LIMIT
    for term in terms:
        bound = term.step_limit()
        if bound is not None:
            limit = min(limit, bound)
    return max(limit, initial_safety(dt_info))


def set_time_step(solver, dt: float, steps: int) -> None:
    """Continue with step ``dt`` for a run of ``steps`` steps in all: the next step's velocity
    advances over ½(Δt_old + Δt_new) (``velocity_time_step``), every term is told."""
    solver.velocity_time_step = 0.5 * (solver.dt + dt)
    solver.dt = dt
    solver.dt_info["time_step"] = dt
    solver.dt_info["steps"] = steps
    for term in solver.all_terms():
        term.set_time_step(dt)


def follow_stable_step(solver) -> bool:
    """Lower the step when the deforming plies have brought the critical step below it
    (Δt > step_limit · Δt_crit(now)): the new step is safety · Δt_crit(now), rounded so that
    the remaining steps end at end_time. Called at the sampled steps; the step never grows
    again. Returns whether the step was changed; a step that would fall below
    ``solver.min_time_step_ratio`` of the first one stops the run (SolverError)."""
    info, spec = solver.dt_info, solver.spec
    # with the implicit yarn tension, the membrane's bound takes the largest C12 reached
    reach_shear(getattr(solver, "implicit", ()), solver.comm)
    crit, limited_by = current_stable_time_step(solver.plies, solver.comm)
    if solver.dt <= step_limit(solver.terms, info) * crit:
        return False
    s = initial_safety(info)
    floor = spec.min_time_step_ratio * info["initial_time_step"]
    if s * crit < floor:
        raise SolverError(
            f"the run diverged at step {solver.step} (t = {solver.time:.6g} s): the stable step "
            f"fell to {crit:.4g} s, limited by {limited_by}, below solver.min_time_step_ratio "
            f"= {spec.min_time_step_ratio:g} of the first step {info['initial_time_step']:.4g} s: "
            f"cells are collapsing there (a fold or a crushed region), which a smaller step "
            f"does not cure; check the scene (holder force, bending stiffness, mesh)"
            f"{in_plane_stability_report(solver)}")
    remaining = spec.end_time - solver.time
    n = max(1, int(math.ceil(remaining / (s * crit) - 1e-9)))
    set_time_step(solver, remaining / n, solver.step + n)
    change = {"step": solver.step, "time": solver.time, "time_step": solver.dt,
              "critical": crit, "limited_by": limited_by}
    info["changes"].append(change)
    solver.log(f"step {solver.step} (t = {solver.time:.5g} s): critical step now {crit:.4g} s, "
               f"limited by {limited_by}; time step lowered to {solver.dt:.4g} s "
               f"({info['steps']} steps in all)", flush=True)
    return True
