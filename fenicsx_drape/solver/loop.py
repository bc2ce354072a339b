r"""The explicit central-difference loop (docs/method.md §6): every step

    the terms of several plies' own motion to tₙ₊₁ (the rigid tools),
    clamps and loads at tₙ₊₁ ← forces at tₙ: advance the plies (solver.integrator; with the
    projections of the step's end: the implicit tension, kinematic contact),
    the forces at tₙ₊₁ (every ply's terms, then those of several plies: contact),
    at a history sample: health, the sample, the monitors, the step followed,
    a frame when one is due, the progress line, the step hook.

With lumped mass m, the plies' internal force f_int(xₙ) (the sum of their internal terms:
membrane, bending, ...), external force f_ext (gravity, edge moments), contact force f_c and
mass-proportional damping c,

    m (v_{n+½} − v_{n−½}) / Δt = f_ext + f_c − f_int(xₙ) − c m (v_{n+½} + v_{n−½}) / 2,
    x_{n+1} = xₙ + Δt v_{n+½};

clamped entries (the held components of the clamps' nodes) follow their prescribed positions
x̂(t): x_{n+1} = x̂(t_{n+1}), v_{n+½} = (x_{n+1} − xₙ)/Δt. The forces are those of the terms
(:mod:`fenicsx_drape.physics.term`), which the loop runs without knowing their physics; the
energy balance (solver.energy), the history (solver.history), the step and following it
(solver.time_step), the frames (solver.schedule), the progress line (solver.progress) and the
health checks (solver.health) are modules of their own.

The loop keeps all state in arrays (positions, velocities, the law's frame components, the
terms' state), so it can be checkpointed (output.checkpoint), and calls outputs only at frames.
"""

from __future__ import annotations

import json
import time

import numpy as np
from mpi4py import MPI

from fenicsx_drape.errors import SolverError
from fenicsx_drape.halo import ghost_exchange
from fenicsx_drape.model.build import ply_terms
from fenicsx_drape.output.checkpoint import restore_state
from fenicsx_drape.physics.contact.model import ContactModel
from fenicsx_drape.scene import ContactSpec
from fenicsx_drape.solver.energy import energy_balance, work_labels
from fenicsx_drape.solver.health import (check_energy, check_health, check_monitors,
                                         in_plane_stability_report)
from fenicsx_drape.solver.history import History, sample_interval
from fenicsx_drape.solver.integrator import advance_plies
from fenicsx_drape.solver.progress import Progress, log_time_step
from fenicsx_drape.solver.results import RunResult, performance
from fenicsx_drape.solver.schedule import FrameSchedule
from fenicsx_drape.solver.state import PlyState
from fenicsx_drape.solver.tension_step import (CoupledProjection, add_tension_energies,
                                               implicit_tension_terms, tension_in_state,
                                               with_tension_in_state)
from fenicsx_drape.solver.time_step import (follow_stable_step, reference_time_step,
                                            set_time_step)

# yarn strain whose strain energy over the plies is the least energy the balance check judges
# against (health.check_energy)
MICROSTRAIN = 1e-6


class ExplicitSolver:
    """Central differences over all plies with clamps, loads, damping and the terms of several
    plies (contact with tools and between plies).

    ``probes`` are callables ``probe(solver) -> dict`` evaluated at history samples;
    ``frame_writer(solver, t)`` is called at output frames (rank-collective).
    """

    def __init__(self, comm, plies, clamps, gravity, solver_spec, probes=None, n_frames=0,
                 log=print, edge_moments=(), tools=None, contact_spec=None, tool_friction=0.2,
                 thickness=None):
        self.comm = comm
        self.n_frames = n_frames
        self.kernel_time = 0.0
        self.monitoring_time = 0.0
        self.edge_moments = list(edge_moments)
        # bending plies: clamped edges with a prescribed normal, edge-moment loads
        slope_clamps = {k: [c for c in clamps if c.ply == k and c.slope
                            and c.facets is not None and p.has_bending]
                        for k, p in enumerate(plies)}
        moments = {k: [m for m in self.edge_moments if m.ply == k] for k in range(len(plies))}
        for m in self.edge_moments:
            if not plies[m.ply].has_bending:
                raise SolverError(f"edge moment '{m.name}': ply '{plies[m.ply].name}' has no "
                                  f"bending stiffness (D11 = D22 = D12 = 0)")
        self.plies = [PlyState(p) for p in plies]
        for k, st in enumerate(self.plies):
            st.set_terms(ply_terms(st, solver_spec, gravity, slope_clamps[k], moments[k]))
        # solver.yarn_tension = "implicit": the membranes' tension left out, resolved after the
        # predictor by these terms (solver.tension_step); none otherwise
        self.implicit = implicit_tension_terms(self.plies, solver_spec, comm)
        # the ghost updates of a step, each one message for all plies (halo.ghost_exchange):
        # positions forward before the cell passes (with the terms' own halo nodes: the P1
        # yarn hinges'), the terms' fields forward between the cell and facet passes
        # (moments), their forces reverse-added after them (with the halo nodes' forces)
        updates = [st.ghost_updates() for st in self.plies]
        halos = [st.halo_updates() for st in self.plies]
        self.ghost_positions = ghost_exchange(comm, [st.ply.x_fn for st in self.plies],
                                              [h for fw, _ in halos for h in fw])
        self.ghost_fields = ghost_exchange(comm, [fn for m, _ in updates for fn in m])
        self.ghost_forces = ghost_exchange(comm, [fn for _, f in updates for fn in f],
                                           [h for _, rv in halos for h in rv])
        # Σ f·Δ of the terms' shares of the work (PlyState.works), by label (solver.energy)
        self.work = {label: 0.0 for label in work_labels(self.plies)}
        self.clamps = clamps
        self.spec = solver_spec
        self.probes = probes or {}
        self.log = log if comm.rank == 0 else (lambda *a, **k: None)
        for c in clamps:
            st = self.plies[c.ply]
            st.clamped[c.entries] = True
        # a ply no clamp holds is stepped by one fused pass (free_ply_step; the same on all ranks)
        for k, st in enumerate(self.plies):
            st.free = not any(c.ply == k for c in self.clamps) and st.f_implicit is None
        self.energy_acc = np.zeros(3)
        self.time = 0.0
        self.step = 0
        self.dt_info = reference_time_step(self.plies, comm, self.spec)
        self.dt = self.dt_info["time_step"]
        if self.implicit:
            self.dt_info["yarn_tension"] = {
                "scheme": "implicit",
                "explicit_critical": min(t.explicit_critical for t in self.implicit)}
        self.velocity_time_step = 0.0     # > 0: the velocity step of the next step (a change)
        self.last_velocity_step = self.dt
        # the terms of several plies: rigid tools and contact (none: the loop is the plies')
        self.contact = None
        if tools or (contact_spec is not None and len(plies) > 1):
            if thickness is None:
                raise SolverError("contact needs the ply thicknesses")
            safety = (self.spec.time_step_safety if self.spec.time_step <= 0.0 else
                      self.spec.time_step / self.dt_info["critical"])
            self.contact = ContactModel(comm, self.plies, list(tools or []),
                                        contact_spec or ContactSpec(), tool_friction, safety,
                                        thickness, self.dt)
        self.terms = [] if self.contact is None else [self.contact]
        # the projections of the step's end after the predictor (advance_plies ``implicit``):
        # the implicit tension, kinematic contact (contact.kinematic), or both solved together
        # (tension_step.CoupledProjection): by default not with ply–ply contact or a
        # force-controlled tool, where their rounds cost many times the step (one after the
        # other there, unless ``yarn_tension_contact_rounds`` asks for rounds); their plies
        # are not ``free`` (the fused pass has no place for a correction)
        self.projections = list(self.implicit)
        if self.contact is not None and self.contact.kinematic:
            rounds = solver_spec.yarn_tension_contact_rounds
            if rounds == 0 and not self.contact.pairs and not any(
                    t.motion == "force" for t in self.contact.tools):
                rounds = solver_spec.yarn_tension_max_sweeps
            if self.implicit and rounds > 0:
                self.projections = [CoupledProjection(self.implicit, self.contact,
                                                      solver_spec.yarn_tension_tolerance,
                                                      rounds)]
            else:
                self.projections.append(self.contact)
            for st in self.plies:
                st.free = False
        # dead loads (weights, force-controlled tools) times the thinnest ply: the energy
        # below which a balance error means nothing (health.check_energy)
        # (the dead loads are f_ext before any time-dependent load acts)
        weight = comm.allreduce(sum(float(np.linalg.norm(st.f_ext[:st.n3].reshape(-1, 3),
                                                         axis=1).sum()) for st in self.plies),
                                op=MPI.SUM)
        pushed = sum(term.dead_load() for term in self.terms)
        # and the strain energy of a yarn strain of 1e-6 over every ply, ½ min(C11, C22) ε² A:
        # a ply lying untouched (no gravity, the punch still above it) has only round-off
        # energies (1e-18 N·mm), whose balance "error" is anything
        microstrain = comm.allreduce(sum(0.5 * min(st.ply.law.C11, st.ply.law.C22)
                                         * MICROSTRAIN ** 2 * float(st.ply.wdet.sum())
                                         for st in self.plies), op=MPI.SUM)
        self.energy_scale = 0.0              # the largest energy seen so far (check_energy)
        self.energy_floor = (weight + pushed) * (min(thickness) if thickness else 0.0) + microstrain
        self.history = {}

    def all_terms(self) -> list:
        """Every ply's terms, then the terms of several plies."""
        return [t for st in self.plies for t in st.terms] + self.terms

    # the forces ---------------------------------------------------------------------------------
    def internal_forces(self) -> None:
        """f_int(xₙ) of every ply (PlyState.internal_force), each ghost update once for all
        plies: x forward (and the terms' halo nodes), the terms' cell passes, their fields
        forward, their facet passes, their forces reverse-added (and the halo nodes'), f_int
        summed."""
        self.ghost_positions.forward()
        for st in self.plies:
            st.cell_forces()
        self.ghost_fields.forward()
        for st in self.plies:
            st.facet_forces()
        self.ghost_forces.reverse_add()
        for st in self.plies:
            st.sum_forces()

    def set_time(self, t: float) -> None:
        """Every ply term's time-dependent data at t (clamp normals n̂(t), edge-moment values)."""
        for st in self.plies:
            st.set_time(t)

    def external_forces(self) -> None:
        """f_ext of the plies whose loads vary (after :meth:`set_time`)."""
        for st in self.plies:
            st.external_force()

    def forces(self, t: float) -> None:
        """The forces at t: the plies' terms (timed: ``kernel_time``), then the terms of several
        plies (their own timers)."""
        tk = time.perf_counter()
        self.set_time(t)
        self.internal_forces()
        self.external_forces()
        self.kernel_time += time.perf_counter() - tk
        for term in self.terms:
            term.set_time(t)
            term.cell_pass()
            term.facet_pass()
            term.force()

    # one step -------------------------------------------------------------------------------
    def advance(self) -> None:
        """tₙ → tₙ₊₁ (the forces at tₙ are made). After a change of the step
        (time_step.follow_stable_step) the velocity of the first step at the new size advances
        over ½(Δt_old + Δt_new), the interval between the half steps; so do its energy
        increments (then ΔK = f·Δ still holds to round-off)."""
        dt_x = self.dt
        dt = self.velocity_time_step if self.velocity_time_step > 0.0 else dt_x
        self.velocity_time_step = 0.0
        self.last_velocity_step = dt
        t_new = self.time + dt_x
        # the tools to tₙ₊₁ first (they read only their own state and the last contact
        # forces): kinematic contact projects the plies' step onto them
        for term in self.terms:
            term.advance_time(t_new, dt_x)
        advance_plies(self.plies, self.clamps, t_new, dt, dt_x, self.spec.damping,
                      self.energy_acc, self.work, self.projections)
        self.forces(t_new)
        self.time = t_new
        self.step += 1

    # sampled quantities ---------------------------------------------------------------------
    def energies(self) -> dict:
        """The work and energy sums and the balance error (solver.energy; rank-collective)."""
        e = energy_balance(self.comm, self.plies, self.terms, self.energy_acc, self.work)
        return add_tension_energies(e, self.implicit, self.comm)

    def check_health(self) -> None:
        """health.check_health."""
        check_health(self)

    def check_energy(self, e: dict) -> None:
        """health.check_energy."""
        check_energy(self, e)

    def in_plane_stability_report(self) -> str:
        """health.in_plane_stability_report."""
        return in_plane_stability_report(self)

    def resume(self, state: dict, meta=None) -> None:
        """Continue from a checkpoint: the state between two steps (every array of the plies,
        their terms and the terms of several plies; :func:`checkpoint.restore_state`); the
        time-dependent data (clamp normals, edge moments) are set for the restored time; a step
        lowered before the checkpoint (``meta``: its time_step, steps and the pending velocity
        step) is taken up again."""
        restore_state(self, state)
        if meta is not None and float(meta["time_step"]) != self.dt:
            set_time_step(self, float(meta["time_step"]), int(meta["steps"]))
            self.dt_info["changes"] = json.loads(meta.get("time_step_changes", "[]"))
        if meta is not None:
            self.velocity_time_step = float(meta.get("velocity_time_step", 0.0))
        self.set_time(self.time)
        self.external_forces()

    # the loop ---------------------------------------------------------------------------------
    def run(self, frame_writer=None, step_hook=None, restart=None) -> RunResult:
        """Step to end_time. ``step_hook`` (checkpoint.StepHook): ``start(solver)`` before the
        first step, ``hook(solver, sampled)`` at the end of every step (checkpoints, signals,
        the last good state). ``restart``: a checkpoint.Checkpoint to continue from (its
        frames so far are the frame writer's business)."""
        every = sample_interval(self.dt_info["steps"], self.spec.history_points)
        # the frames see the implicit tension in the law's N (solver.tension_step)
        frames = FrameSchedule(with_tension_in_state(frame_writer, self.implicit), self.n_frames,
                               self.spec.end_time)
        self.kernel_time = 0.0
        self.monitoring_time = 0.0      # the samples: health, history, balance, stable step
        progress = Progress(self.log, self.spec.progress_interval)
        log_time_step(self.log, self.dt, self.dt_info, self.spec.end_time)
        if self.implicit:
            bound = self.dt_info["yarn_tension"]["explicit_critical"]
            self.log(f"implicit yarn tension: its explicit bound {bound:.4g} s no longer limits "
                     f"the step (the step is {self.dt / bound:.3g} times it)")
        if self.contact is not None and self.contact.gathered is not None:
            self.log(f"kinematic ply-ply contact on {self.comm.size} processes: every process "
                     f"sweeps every ply pair ({len(self.contact.pairs)}) on the gathered plies, "
                     "so that part of the step does not divide over the processes")
        if restart is None:
            self.forces(self.time)
            history = History(self, every)
        else:
            self.resume(restart.state, restart.meta)
            history = History(self, every, restart.history)
        self.history = history.data
        frames.start(self, write=restart is None)
        if step_hook is not None:
            step_hook.start(self)
        first_step = self.step          # > 0 after a restart: the cost counts this run's steps
        while self.step < self.dt_info["steps"]:
            sampled = history.sampled(self.step, self.dt_info["steps"])
            if sampled:
                history.before_step(self)
            self.advance()
            if sampled:
                t0 = time.perf_counter()
                self.check_sample(history)
                self.monitoring_time += time.perf_counter() - t0
            frames.maybe_write(self)
            progress.maybe_log(self, history)
            if step_hook is not None:
                step_hook(self, sampled)
        return self.result(history, time.perf_counter() - progress.start, first_step,
                           frames.output_time)

    def check_sample(self, history) -> None:
        """At a history sample: the health checks, the sample, the energy balance and the
        monitors, then the step followed (solver.adaptive_time_step); the implicit tension in
        the law's N meanwhile (its reports read it there, solver.tension_step)."""
        with tension_in_state(self.implicit):
            check_health(self)
            e = history.sample(self)
            check_energy(self, e)
            check_monitors(self, e)
            if self.spec.adaptive_time_step and self.step < self.dt_info["steps"]:
                follow_stable_step(self)

    def result(self, history, wall: float, first_step: int, output_time: float) -> RunResult:
        """The run's results (collective): the last sample's values, the history, the cost of
        this run's steps, the terms' own results."""
        h = history.data
        steps = self.dt_info["steps"]
        timings = {name: s for term in self.terms for name, s in term.timings().items()}
        timings["monitoring"] = self.monitoring_time
        timings["yarn_tension"] = sum(t.solve_time for t in self.implicit)
        perf = performance(self.comm, self.plies, steps - first_step, wall, self.kernel_time,
                           output_time, timings)
        final = history.last_energies(self)
        terms = {term.name: r for term in self.terms
                 if (r := term.results(h)) is not None}
        if self.implicit:
            self.dt_info["yarn_tension"].update(
                {t.state.ply.name: t.summary() for t in self.implicit})
        return RunResult(steps=steps, time_step=self.dt, wall_time=wall, energies=final,
                         reactions={n: v[-1] for n, v in h["reactions"].items() if v},
                         probes={n: v[-1] for n, v in h["probes"].items() if v},
                         history=h, performance=perf, time_step_info=self.dt_info,
                         terms=terms)
