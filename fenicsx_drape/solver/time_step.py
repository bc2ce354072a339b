"""The explicit step size: the stable step of the plies' force terms, and following it.

Central differences are stable for Δt ≤ 2/ω_max (docs/method.md §6). Every force term states
its own bound on its ply (``ForceTerm.stable_time_step``: the membrane's element eigenvalues,
the bending estimate, ...); the step is the scene's safety times the least of them at the flat
reference (:func:`reference_time_step`). As the plies deform (shear thins the cells across the
yarns and raises the bending frequency) the bounds are taken again in the current configuration
(:func:`current_stable_time_step`) and the solver lowers its step when it comes too close.
"""

from __future__ import annotations

import math

from fenicsx_drape.errors import SolverError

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
