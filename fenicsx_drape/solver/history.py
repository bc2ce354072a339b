r"""The run's history: what is sampled every ``solver.history_points``-th of the run (the
clamps' reactions and translations, the probes, the energies, what the terms of several plies
record) into results.json "history" (docs/scene-format.md).

A clamp's reaction at the last completed step is the force that made its prescribed motion,

    R = m (v_{n+½} − v_{n−½}) / Δt + f_int(xₙ) − f_ext,

Δt the velocity step of that step (½(Δt_old + Δt_new) at a change of the step), f_int(xₙ) the
internal force at its start (kept before the step, :meth:`History.before_step`), plus the
internal force of an implicit term over the step (``PlyState.f_implicit``: the implicit yarn
tension at xₙ₊₁, solver.tension_step), summed over the clamp's held entries: a component the
clamp leaves free (``[[clamp]] components``) reports 0. An entry two clamps hold (overlapping
node sets, the same component) is reported by the first of them in the scene's order only
(physics.loads.reported_entries), so the clamps' reactions sum to the support force.
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from fenicsx_drape.physics.loads import reported_entries


def sample_interval(steps: int, history_points: int) -> int:
    """Steps between two samples: ``history_points`` samples over ``steps`` steps."""
    return max(1, steps // max(1, history_points))


class History:
    """The samples of a run (``data``: the results.json "history" dictionary) and what a
    sample needs from the step before it. ``data``: the samples so far of a restarted run."""

    def __init__(self, solver, every: int, data: dict | None = None):
        self.every = every
        if data is None:
            data = {"time": [], "reactions": {c.name: [] for c in solver.clamps},
                    "clamp_displacement": {c.name: [] for c in solver.clamps},
                    "probes": {name: [] for name in solver.probes}, "energies": []}
            for term in solver.terms:
                term.history_start(data)
        self.data = data
        # f_int at the start of a sampled step, for its reactions
        self.f_int = [np.zeros_like(st.f_int) for st in solver.plies]
        # the entries whose reaction each clamp reports (each clamped entry by one clamp)
        self.reported = reported_entries(solver.clamps)

    def sampled(self, step: int, steps: int) -> bool:
        """Whether the step from ``step`` to ``step + 1`` of ``steps`` ends at a sample (the
        last one always does)."""
        return (step + 1) % self.every == 0 or step + 1 == steps

    def before_step(self, solver) -> None:
        """Keep f_int(xₙ) of the step about to be taken."""
        for f, st in zip(self.f_int, solver.plies):
            f[:] = st.f_int

    def sample(self, solver) -> dict:
        """Append the sample at the solver's time (collective); returns its energies."""
        h = self.data
        h["time"].append(solver.time)
        for name, r in reactions(solver, self.f_int, self.reported).items():
            h["reactions"][name].append(r)
        for c in solver.clamps:
            h["clamp_displacement"][c.name].append(c.translation(solver.time))
        for name, probe in solver.probes.items():
            h["probes"][name].append(probe(solver))
        e = solver.energies()
        h["energies"].append(e)
        for term in solver.terms:
            term.history_sample(h)
        return e

    def last_energies(self, solver) -> dict:
        """The energies of the last sample, or now (collective) before the first."""
        return self.data["energies"][-1] if self.data["energies"] else solver.energies()


def reactions(solver, f_int, reported) -> dict:
    """Σ over each clamp's reported entries of R = m (v_{n+½} − v_{n−½})/Δt + f_int − f_ext at
    the last completed step, ``f_int`` the plies' internal forces at its start (collective), by
    component: the held components' (0 on those a clamp leaves free, ``Clamp.components``).
    ``reported``: per clamp the mask over its entries it reports
    (:func:`~fenicsx_drape.physics.loads.reported_entries`: its owned entries that no clamp
    before it holds)."""
    out = {}
    for c, mask in zip(solver.clamps, reported):
        st = solver.plies[c.ply]
        e = c.entries
        R = (st.ply.mass[e] * (st.v[e] - st.v_old[e]) / solver.last_velocity_step
             + f_int[c.ply][e] - st.f_ext[e])
        if st.f_implicit is not None:
            R += st.f_implicit[e]          # the implicit yarn tension of the step
        R[~mask] = 0.0                     # not owned, or another clamp's entries
        out[c.name] = np.zeros(3)
        out[c.name][c.held] = R.reshape(-1, len(c.held)).sum(axis=0)
    names = list(out)
    total = solver.comm.allreduce(np.array([out[n] for n in names]).reshape(-1, 3) if names
                                  else np.zeros((0, 3)), op=MPI.SUM)
    return {n: total[i].tolist() for i, n in enumerate(names)}
