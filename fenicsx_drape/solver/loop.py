r"""The explicit central-difference loop (docs/method.md §6).

With lumped mass m, internal force f_int(xₙ) from the fibre-frame law, external force f_ext
(gravity) and mass-proportional damping c,

    m (v_{n+½} − v_{n−½}) / Δt = f_ext − f_int(xₙ) − c m (v_{n+½} + v_{n−½}) / 2,
    x_{n+1} = xₙ + Δt v_{n+½}.

Clamped nodes follow their prescribed positions x̂(t): x_{n+1} = x̂(t_{n+1}),
v_{n+½} = (x_{n+1} − xₙ)/Δt, and their reaction is R = m (v_{n+½} − v_{n−½})/Δt + f_int − f_ext.

Energies use the force at tₙ times the displacement over [t_{n−½}, t_{n+½}],
Δₙ = ½Δt (v_{n−½} + v_{n+½}), and the kinetic energy at half steps K = ½ m v_{n+½}², for which
the discrete balance W_ext = W_int + K + W_damping holds to round-off:

    W_int += f_int·Δₙ,  W_ext += (f_ext + R)·Δₙ,  W_damping += c m ½(v_{n−½} + v_{n+½})·Δₙ.

Rigid tools and contact (issue 4; :class:`ContactModel`): after f_int(x_{n+1}) the tools are
moved to t_{n+1} (punch: prescribed stroke, die fixed, holder fixed (gap) or a rigid body
under a prescribed force) and the contact forces f_c(x_{n+1}, v_{n+½}) of every tool–ply and
neighbouring ply–ply pair are evaluated; they enter the next velocity update like f_ext
(v += Δt m⁻¹(f_ext + f_c − f_int)). Bookkeeping: W_c += f_c·Δₙ (contact work on the plies),
W_tool += (Σ f_c of a tool)·Δ(tool position) with the same centring, and

    W_ext (loads, clamps) + W_tool = W_int + K + W_damping + D_friction + E_contact

with E_contact the energy stored in the penalty and stick springs (contact.py's docstring).

The step (``solver.adaptive_time_step``): the first Δt is safety × the stable step of the flat
reference. At every history sample the stable step of the deformed plies is estimated again
(:meth:`ExplicitSolver.current_stable_time_step`: shear thins the cells across the yarns and
raises the bending frequency), and Δt is lowered when it has come too close to it
(:meth:`ExplicitSolver.follow_stable_step`). The velocity of the first step at the new size
advances over ½(Δt_old + Δt_new), the time between the two half steps, and so do that step's
energy increments; the contact springs keep their stiffness.

The loop keeps all state in arrays (positions, velocities, the law's frame components), so it
can be checkpointed, and calls outputs only at frames.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from fenicsx_drape.errors import SolverError
from fenicsx_drape.halo import ghost_exchange
from fenicsx_drape.model.build import ply_terms
from fenicsx_drape.physics.contact.model import ContactModel
from fenicsx_drape.solver.health import (check_energy, check_health, check_monitors,
                                         in_plane_stability_report)
from fenicsx_drape.solver.integrator import (accumulate_energy, central_difference_step, free_ply_step,
                                             work_increment)
from fenicsx_drape.solver.state import PlyState
from fenicsx_drape.solver.time_step import current_stable_time_step, reference_time_step


# yarn strain whose strain energy over the plies is the least energy the balance check judges
# against (ExplicitSolver.check_energy)
MICROSTRAIN = 1e-6



# --- the solver ------------------------------------------------------------------------------

@dataclass
class RunResult:
    steps: int
    time_step: float
    wall_time: float
    energies: dict
    reactions: dict
    probes: dict
    history: dict
    performance: dict
    time_step_info: dict
    contact: dict | None = None


class ExplicitSolver:
    """Central differences over all plies with clamps, gravity and damping.

    ``probes`` are callables ``probe(solver) -> dict`` evaluated at history samples;
    ``frame_writer(solver, t)`` is called at output frames (rank-collective).
    """

    def __init__(self, comm, plies, clamps, gravity, solver_spec, probes=None, n_frames=0,
                 log=print, edge_moments=(), tools=None, contact_spec=None, tool_friction=0.2,
                 thickness=None):
        self.comm = comm
        self.n_frames = n_frames
        self.kernel_time = 0.0
        self.edge_moments = list(edge_moments)
        # bending plies: clamped edges with a prescribed normal, edge-moment loads
        self._slope_clamps = {k: [c for c in clamps if c.ply == k and c.slope
                                  and c.facets is not None and p.has_bending]
                              for k, p in enumerate(plies)}
        self._moments = {k: [m for m in self.edge_moments if m.ply == k]
                         for k in range(len(plies))}
        for m in self.edge_moments:
            if not plies[m.ply].has_bending:
                raise SolverError(f"edge moment '{m.name}': ply '{plies[m.ply].name}' has no "
                                  f"bending stiffness (D11 = D22 = D12 = 0)")
        self.plies = [PlyState(p) for p in plies]
        for k, st in enumerate(self.plies):
            st.set_terms(ply_terms(st, solver_spec, gravity, self._slope_clamps[k],
                                   self._moments[k]))
        # the ghost updates of a step, each one message for all plies (halo.ghost_exchange):
        # positions forward before the cell passes, the terms' fields forward between the cell
        # and facet passes (moments), their forces reverse-added after them
        updates = [st.ghost_updates() for st in self.plies]
        self.ghost_positions = ghost_exchange(comm, [st.ply.x_fn for st in self.plies])
        self.ghost_fields = ghost_exchange(comm, [fn for m, _ in updates for fn in m])
        self.ghost_forces = ghost_exchange(comm, [fn for _, f in updates for fn in f])
        # Σ f·Δ of the terms' shares of the internal work (PlyState.works): the bending force's
        # and the slope clamps' (minus their work on the plies)
        self.work = {"bending": 0.0, "slope_clamps": 0.0}
        self.clamps = clamps
        self.spec = solver_spec
        self.probes = probes or {}
        self.log = log if comm.rank == 0 else (lambda *a, **k: None)
        for c in clamps:
            st = self.plies[c.ply]
            st.clamped[c.entries] = True
        # a ply no clamp holds is stepped by one fused pass (free_ply_step; the same on all ranks)
        for k, st in enumerate(self.plies):
            st.free = not any(c.ply == k for c in self.clamps)
        self.energy_acc = np.zeros(3)
        # dead loads (weights, force-controlled tools) times the thinnest ply: the energy
        # below which a balance error means nothing (check_energy)
        # (the dead loads are f_ext before any time-dependent load acts)
        weight = comm.allreduce(sum(float(np.linalg.norm(st.f_ext[:st.n3].reshape(-1, 3),
                                                         axis=1).sum()) for st in self.plies),
                                op=MPI.SUM)
        pushed = sum(abs(t.force) for t in (tools or []) if t.motion == "force")
        # and the strain energy of a yarn strain of 1e-6 over every ply, ½ min(C11, C22) ε² A:
        # a ply lying untouched (no gravity, the punch still above it) has only round-off
        # energies (1e-18 N·mm), whose balance "error" is anything
        microstrain = comm.allreduce(sum(0.5 * min(st.ply.law.C11, st.ply.law.C22)
                                         * MICROSTRAIN ** 2 * float(st.ply.wdet.sum())
                                         for st in self.plies), op=MPI.SUM)
        self.energy_scale = 0.0              # the largest energy seen so far (check_energy)
        self.energy_floor = (weight + pushed) * (min(thickness) if thickness else 0.0) + microstrain
        self.time = 0.0
        self.step = 0
        self.dt_info = self._time_step()
        self.dt = self.dt_info["time_step"]
        self._dt_velocity = 0.0              # > 0: the velocity step of the next step (a change)
        self.last_velocity_step = self.dt
        # rigid tools and contact (None: nothing of it exists and the loop is unchanged)
        self.contact = None
        if tools or (contact_spec is not None and len(plies) > 1):
            if contact_spec is None:
                from fenicsx_drape.scene import ContactSpec
                contact_spec = ContactSpec()
            if thickness is None:
                raise SolverError("contact needs the ply thicknesses")
            self.contact = ContactModel(comm, self.plies, list(tools or []), contact_spec,
                                        tool_friction, self.spec.time_step_safety
                                        if self.spec.time_step <= 0.0 else
                                        self.spec.time_step / self.dt_info["critical"],
                                        thickness)
            self.contact.dt = self.dt
            self.contact.penalty_time_step = self.dt
            m_plies = comm.allreduce(sum(float(st.ply.mass[:st.n3:3].sum()) for st in self.plies),
                                     op=MPI.SUM)
            for tool in self.contact.tools:
                if tool.motion == "force" and tool.mass <= 0.0:
                    # every ply node under the holder adds at most k = α m/Δt²: with m_h = the
                    # total (scaled) ply mass, ω_h² Δt² ≤ α_tool ≪ 4, the step is not lowered
                    tool.mass = m_plies

    # time step ------------------------------------------------------------------------------
    def _time_step(self) -> dict:
        """The step at the reference and what limits it (time_step.reference_time_step)."""
        return reference_time_step(self.plies, self.comm, self.spec)

    def current_stable_time_step(self) -> tuple:
        """(critical step, what limits it) now (time_step.current_stable_time_step)."""
        return current_stable_time_step(self.plies, self.comm)

    def step_limit(self) -> float:
        """The largest Δt/Δt_crit the run lets the current configuration reach before it lowers
        the step: 0.95, or less where the contact penalties need room (α-sum ≤ 4(1 − s²),
        contact.penalty_bound), and never below the scene's own safety."""
        limit = 0.95
        if self.contact is not None:
            limit = min(limit, math.sqrt(max(1.0 - self.contact.alpha_sum / 4.0, 0.0)))
        return max(limit, self._initial_safety())

    def _initial_safety(self) -> float:
        """Δt₀/Δt_crit at the reference: the scene's safety (or its given step) as used."""
        return self.dt_info["initial_time_step"] / self.dt_info["critical"]

    def follow_stable_step(self) -> bool:
        """Lower the step when the deforming plies have brought the critical step below it
        (Δt > step_limit · Δt_crit(now)): the new step is safety · Δt_crit(now), rounded so that
        the remaining steps end at end_time; the contact springs keep their stiffness
        (ContactModel.set_time_step). Called at the sampled steps; the step never grows again.
        Returns whether the step was changed."""
        crit, limited_by = self.current_stable_time_step()
        if self.dt <= self.step_limit() * crit:
            return False
        s = self._initial_safety()
        floor = self.spec.min_time_step_ratio * self.dt_info["initial_time_step"]
        if s * crit < floor:
            raise SolverError(
                f"the run diverged at step {self.step} (t = {self.time:.6g} s): the stable step "
                f"fell to {crit:.4g} s, limited by {limited_by}, below solver.min_time_step_ratio "
                f"= {self.spec.min_time_step_ratio:g} of the first step {self.dt_info['initial_time_step']:.4g} s: "
                f"cells are collapsing there (a fold or a crushed region), which a smaller step "
                f"does not cure; check the scene (holder force, bending stiffness, mesh)"
                f"{in_plane_stability_report(self)}")
        remaining = self.spec.end_time - self.time
        n = max(1, int(math.ceil(remaining / (s * crit) - 1e-9)))
        self.set_time_step(remaining / n, self.step + n)
        change = {"step": self.step, "time": self.time, "time_step": self.dt,
                  "critical": crit, "limited_by": limited_by}
        self.dt_info["changes"].append(change)
        self.log(f"step {self.step} (t = {self.time:.5g} s): critical step now {crit:.4g} s, "
                 f"limited by {limited_by}; time step lowered to {self.dt:.4g} s "
                 f"({self.dt_info['steps']} steps in all)", flush=True)
        return True

    def in_plane_stability_report(self) -> str:
        """health.in_plane_stability_report."""
        return in_plane_stability_report(self)

    def set_time_step(self, dt: float, steps: int) -> None:
        """Continue with step ``dt`` for a run of ``steps`` steps in all (the next step's velocity
        advances over ½(Δt_old + Δt_new), :meth:`advance`)."""
        self._dt_velocity = 0.5 * (self.dt + dt)
        self.dt = dt
        self.dt_info["time_step"] = dt
        self.dt_info["steps"] = steps
        if self.contact is not None:
            self.contact.set_time_step(dt)

    def _set_loads(self, t: float) -> None:
        """Every term's time-dependent data at t (clamp normals n̂(t), edge-moment values)."""
        for st in self.plies:
            st.set_time(t)

    def _external(self, t: float) -> None:
        """f_ext at t of the plies whose loads vary (after :meth:`_set_loads` at t)."""
        for st in self.plies:
            st.external_force()

    def internal_forces(self) -> None:
        """f_int(xₙ) of every ply (PlyState.internal_force), each ghost update once for all
        plies: x forward, the terms' cell passes, their fields forward, their facet passes,
        their forces reverse-added, f_int summed."""
        self.ghost_positions.forward()
        for st in self.plies:
            st.cell_forces()
        self.ghost_fields.forward()
        for st in self.plies:
            st.facet_forces()
        self.ghost_forces.reverse_add()
        for st in self.plies:
            st.sum_forces()

    # one step -------------------------------------------------------------------------------
    def advance(self) -> None:
        """tₙ → tₙ₊₁ for every ply (forces at tₙ are already in ``f_int``). After a change of
        the step (:meth:`follow_stable_step`) the velocity of the first step at the new size
        advances over ½(Δt_old + Δt_new), the interval between the half steps; so do its energy
        increments (then ΔK = f·Δ still holds to round-off)."""
        dt_x = self.dt
        dt = self._dt_velocity if self._dt_velocity > 0.0 else dt_x
        self._dt_velocity = 0.0
        self.last_velocity_step = dt
        t_new = self.time + dt_x
        contact = self.contact
        damping = self.spec.damping
        for st in self.plies:
            if st.free:
                # no clamped entry: the update and the energy increments in one pass (with the
                # work of the first of the terms' shares, the others after it)
                f_c = st.f_c if contact is not None else st.f_ext
                label, f_w = st.works[0] if st.works else (None, st.f_ext)
                w_term, w_c = free_ply_step(st.ply.x, st.v, st.v_old, st.f_int, st.f_ext, f_c,
                                            f_w, st.inv_mass, st.ply.mass, dt, damping, st.n3,
                                            dt_x, contact is not None, label is not None,
                                            self.energy_acc)
                if label is not None:
                    self.work[label] += w_term
                for label, f_w in st.works[1:]:
                    self.work[label] += work_increment(f_w, st.v_old, st.v, dt, st.n3)
                if contact is not None:
                    st.contact_work += w_c
                continue
            f = st.f_ext
            if contact is not None:
                np.add(st.f_ext, st.f_c, out=st.f_tot)
                f = st.f_tot
            central_difference_step(st.ply.x, st.v, st.v_old, st.f_int, f, st.inv_mass, dt,
                                    damping, st.n3, dt_x)
        for c in self.clamps:
            st = self.plies[c.ply]
            x = st.ply.x
            c.apply(t_new, x, st.v, dt_x)
        for st in self.plies:
            if st.free:
                continue
            accumulate_energy(st.f_int, st.f_ext, st.ply.mass, st.v_old, st.v, st.clamped,
                              damping, dt, st.n3, self.energy_acc)
            for label, f_w in st.works:
                self.work[label] += work_increment(f_w, st.v_old, st.v, dt, st.n3)
            if contact is not None:
                st.contact_work += work_increment(st.f_c, st.v_old, st.v, dt, st.n3)
        if contact is not None:
            contact.move_tools(t_new, dt_x)
        tk = time.perf_counter()
        self._set_loads(t_new)
        self.internal_forces()
        self._external(t_new)
        self.kernel_time += time.perf_counter() - tk
        if contact is not None:
            contact.evaluate()
        self.time = t_new
        self.step += 1

    # sampled quantities ---------------------------------------------------------------------
    def reactions(self) -> dict:
        """Σ over each clamp's owned nodes of R = m (v_{n+½} − v_{n−½})/Δt + f_int − f_ext, at
        the last completed step (uses the forces of that step)."""
        out = {}
        for c in self.clamps:
            st = self.plies[c.ply]
            e = c.entries.reshape(-1, 3)[c.owned].ravel()
            R = (st.ply.mass[e] * (st.v[e] - st.v_old[e]) / self.last_velocity_step
                 + self._f_int_sample[c.ply][e] - st.f_ext[e])
            out[c.name] = R.reshape(-1, 3).sum(axis=0)
        names = list(out)
        total = self.comm.allreduce(np.array([out[n] for n in names]).reshape(-1, 3) if names
                                    else np.zeros((0, 3)), op=MPI.SUM)
        return {n: total[i].tolist() for i, n in enumerate(names)}

    def energies(self) -> dict:
        """The work and energy sums (rank-collective). A slope clamp acts through the
        clamped-edge terms of the bending force, f_int ∋ f_clamp: their work W_sc = −Σ f_clamp·Δ
        is the clamp's, as a position clamp's reaction work is, so it is moved from the internal
        to the external work (``slope_clamps``); the balance W_ext − W_int is the same."""
        k = sum(0.5 * float(np.dot(st.ply.mass[:st.n3], st.v[:st.n3] ** 2)) for st in self.plies)
        w_int, w_ext, w_damp = self.comm.allreduce(self.energy_acc, op=MPI.SUM)
        k = self.comm.allreduce(k, op=MPI.SUM)
        shares = {label for st in self.plies for label, _ in st.works}
        slope_clamped = "slope_clamps" in shares
        w_sc = self.comm.allreduce(self.work["slope_clamps"], op=MPI.SUM) if slope_clamped else 0.0
        w_int -= w_sc
        w_ext -= w_sc
        scale = max(abs(w_ext), abs(w_int) + k + abs(w_damp), 1e-300)
        out = {"external": w_ext, "internal": w_int, "kinetic": k, "damping": w_damp,
               "friction": 0.0, "balance_error": (w_ext - w_int - k - w_damp) / scale}
        if self.contact is not None:
            c = self.contact.summary()
            w_c = self.comm.allreduce(sum(st.contact_work for st in self.plies), op=MPI.SUM)
            ext = w_ext + c["tool_work"]
            dissip = w_damp + c["friction"] + c["contact_damping"]
            scale = max(abs(ext), abs(w_int) + k + abs(dissip) + abs(c["energy"]), 1e-300)
            out.update({"external": ext, "tool": c["tool_work"], "loads": w_ext,
                        "contact": w_c, "contact_energy": c["energy"],
                        "friction": c["friction"], "contact_damping": c["contact_damping"],
                        "balance_error": (ext - w_int - k - dissip - c["energy"]) / scale})
        if "bending" in shares:
            # the internal work split by the force that did it (hypoelastic: work, not ½M:κ)
            w_b = self.comm.allreduce(self.work["bending"], op=MPI.SUM) - w_sc
            out["bending"] = w_b
            out["membrane"] = w_int - w_b
        if slope_clamped:
            out["slope_clamps"] = -w_sc
        return out

    def check_health(self) -> None:
        """health.check_health."""
        check_health(self)

    def check_energy(self, e: dict) -> None:
        """health.check_energy."""
        check_energy(self, e)

    def resume(self, state: dict, history: dict, meta=None) -> dict:
        """Continue from a checkpoint: the state between two steps (every array of the plies,
        tools and contact; :func:`checkpoint.restore_state`) and the history so far; the
        time-dependent form data (clamp normals, edge moments) are set for the restored time;
        a step lowered before the checkpoint (``meta``: its time_step, steps and the pending
        velocity step) is taken up again."""
        from fenicsx_drape.output.checkpoint import restore_state

        restore_state(self, state)
        if meta is not None and float(meta["time_step"]) != self.dt:
            self.set_time_step(float(meta["time_step"]), int(meta["steps"]))
            self.dt_info["changes"] = json.loads(meta.get("time_step_changes", "[]"))
        if meta is not None:
            self._dt_velocity = float(meta.get("velocity_time_step", 0.0))
        self._set_loads(self.time)
        self._external(self.time)
        return history

    # the loop ---------------------------------------------------------------------------------
    def run(self, frame_writer=None, step_hook=None, restart=None) -> RunResult:
        """Step to end_time. ``step_hook`` (checkpoint.StepHook): ``start(solver)`` before the
        first step, ``hook(solver, sampled)`` at the end of every step (checkpoints, signals,
        the last good state). ``restart``: a checkpoint.Checkpoint to continue from (its
        frames so far are the frame writer's business)."""
        n_steps = self.dt_info["steps"]      # grows when the step is lowered (follow_stable_step)
        # frames at the times k T / n_frames: written at the step nearest to each
        frame_times = []
        if frame_writer is not None and self.n_frames > 0:
            frame_times = [k * self.spec.end_time / self.n_frames for k in range(self.n_frames + 1)]
        every = max(1, n_steps // max(1, self.spec.history_points))
        history = {"time": [], "reactions": {c.name: [] for c in self.clamps},
                   "clamp_displacement": {c.name: [] for c in self.clamps},
                   "probes": {name: [] for name in self.probes}, "energies": []}
        output_time = 0.0
        self.kernel_time = 0.0
        t0 = time.perf_counter()
        last_log = t0
        self.log(f"time step {self.dt:.4g} s ({n_steps} steps to {self.spec.end_time:g} s; "
                 f"critical {self.dt_info['critical']:.4g} s, limited by {self.dt_info['limited_by']}; "
                 f"wave-speed estimate {self.dt_info['wave_speed_estimate']:.4g} s)")
        if self.dt_info.get("bending_critical") is not None:
            self.log(f"stable steps: membrane {self.dt_info['membrane_critical']:.4g} s, "
                     f"bending {self.dt_info['bending_critical']:.4g} s "
                     f"-> limited by {self.dt_info['limited_by']}")
        if restart is None:
            self._set_loads(self.time)
            self.internal_forces()
            self._external(self.time)
            if self.contact is not None:
                self.contact.evaluate()
                history["contact"] = []
                history["tools"] = {t.name: {"displacement": [], "force": []}
                                    for t in self.contact.tools}
        else:
            history = self.resume(restart.state, restart.history, restart.meta)
        self.history = history
        # the frames up to now are written (at t = 0 just below, or before the checkpoint)
        next_frame = sum(1 for t in frame_times if t <= self.time + 0.5 * self.dt)
        # f_int at the start of a sampled step, for its reactions
        self._f_int_sample = [np.zeros_like(st.f_int) for st in self.plies]

        def write_frame():
            nonlocal output_time
            t_out = time.perf_counter()
            frame_writer(self, self.time)
            output_time += time.perf_counter() - t_out

        if frame_times and restart is None:
            write_frame()
        if step_hook is not None:
            step_hook.start(self)
        first_step = self.step                 # > 0 after a restart: the cost counts this run's steps
        while self.step < self.dt_info["steps"]:
            n_steps = self.dt_info["steps"]
            sampled = (self.step + 1) % every == 0 or self.step + 1 == n_steps
            if sampled:
                for k, st in enumerate(self.plies):
                    self._f_int_sample[k][:] = st.f_int
            self.advance()
            if sampled:
                self.check_health()
                history["time"].append(self.time)
                for name, r in self.reactions().items():
                    history["reactions"][name].append(r)
                for c in self.clamps:
                    history["clamp_displacement"][c.name].append(c.translation(self.time))
                for name, probe in self.probes.items():
                    history["probes"][name].append(probe(self))
                history["energies"].append(self.energies())
                self.check_energy(history["energies"][-1])
                check_monitors(self, history["energies"][-1])
                if self.contact is not None:
                    c = self.contact.summary()
                    for name, tv in c.pop("tools").items():
                        history["tools"][name]["displacement"].append(tv["displacement"])
                        history["tools"][name]["force"].append(tv["force"])
                    history["contact"].append(c)
                if self.spec.adaptive_time_step and self.step < n_steps:
                    self.follow_stable_step()
            if next_frame < len(frame_times) and self.time >= frame_times[next_frame] - 0.5 * self.dt:
                write_frame()
                while (next_frame < len(frame_times)
                       and frame_times[next_frame] <= self.time + 0.5 * self.dt):
                    next_frame += 1
            if self.spec.progress_interval and self.step % 64 == 0:
                now = time.perf_counter()
                if now - last_log > self.spec.progress_interval:
                    last_log = now
                    self._progress(now - t0, n_steps, history)
            if step_hook is not None:
                step_hook(self, sampled)
        wall = time.perf_counter() - t0
        n_steps = self.dt_info["steps"]
        n_cells = self.comm.allreduce(sum(st.ply.cell_dofs.shape[0] for st in self.plies), op=MPI.SUM)
        per = 1e9 * self.comm.size / max((n_steps - first_step) * n_cells, 1)   # ns/element-step/core
        final = history["energies"][-1] if history["energies"] else self.energies()
        c_search = self.contact.search_time if self.contact is not None else 0.0
        c_time = self.contact.contact_time if self.contact is not None else 0.0
        perf = {"elements": int(n_cells), "ns_per_element_step": per * wall,
                "breakdown_ns": {"kernel_and_assembly": per * self.kernel_time,
                                 "update": per * (wall - self.kernel_time - output_time
                                                  - c_search - c_time),
                                 "output": per * output_time,
                                 "contact_search": per * c_search, "contact": per * c_time}}
        contact = None
        if self.contact is not None:
            contact = self._contact_result(history)
        return RunResult(steps=n_steps, time_step=self.dt, wall_time=wall, energies=final,
                         reactions={n: v[-1] for n, v in history["reactions"].items() if v},
                         probes={n: v[-1] for n, v in history["probes"].items() if v},
                         history=history, performance=perf, time_step_info=self.dt_info,
                         contact=contact)

    def _contact_result(self, history) -> dict:
        """results.json "contact": maxima over the samples, final values, tool curves."""
        hc = history["contact"]
        last = self.contact.summary()
        out = {"max_penetration": max((h["max_penetration"] for h in hc), default=0.0),
               "max_penetration_tool": max((h["max_penetration_tool"] for h in hc), default=0.0),
               "max_penetration_ply": max((h["max_penetration_ply"] for h in hc), default=0.0),
               "max_active_tool_nodes": max((h["active_tool_nodes"] for h in hc), default=0),
               "max_active_ply_nodes": max((h["active_ply_nodes"] for h in hc), default=0),
               "active_tool_nodes": last["active_tool_nodes"],
               "active_ply_nodes": last["active_ply_nodes"],
               "friction_dissipation": last["friction"],
               "friction_dissipation_tool": last["friction_tool"],
               "friction_dissipation_ply": last["friction_ply"],
               "ply_pairs": [[self.plies[p.a].ply.name, self.plies[p.b].ply.name]
                             for p in self.contact.pairs],
               "ply_pair_builds": [int(p.n_builds) for p in self.contact.pairs],
               "penalty_alpha_sum": self.contact.alpha_sum,
               "parallel_ply_contact": "allgather" if self.contact.pairs and self.comm.size > 1
               else None,
               "tools": {}}
        for tool in self.contact.tools:
            h = history["tools"][tool.name]
            f = np.array(h["force"]).reshape(-1, 3)
            out["tools"][tool.name] = {
                "motion": tool.motion, "final": last["tools"][tool.name],
                "max_force_z": float(np.abs(f[:, 2]).max()) if f.size else 0.0,
                "mass": tool.mass if tool.motion == "force" else None}
        # K/U: early in a stroke U is still ~0 (the ratio says nothing); reported over the second
        # half of the run, and at the end
        t_end = history["time"][-1] if history["time"] else 0.0
        ratios = [e["kinetic"] / e["internal"] for t, e in zip(history["time"], history["energies"])
                  if t >= 0.5 * t_end and e["internal"] > 0]
        out["kinetic_internal_ratio_max"] = float(max(ratios)) if ratios else None
        e = history["energies"][-1] if history["energies"] else None
        out["kinetic_internal_ratio_end"] = (e["kinetic"] / e["internal"]
                                             if e and e["internal"] > 0 else None)
        return out

    def _progress(self, elapsed, n_steps, history) -> None:
        e = history["energies"][-1] if history["energies"] else self.energies()
        frac = self.step / n_steps
        eta = elapsed * (1 - frac) / max(frac, 1e-12)
        # no internal energy yet (a ply still falling or moved rigidly): K/U says nothing
        ratio = (f"{100 * e['kinetic'] / e['internal']:.2f} %" if e["internal"] > 0
                 else "n/a (U = 0)")
        self.log(f"step {self.step}/{n_steps}  t = {self.time:.5g} s  {100 * frac:.0f} %  "
                 f"ETA {eta:.0f} s  K/U = {ratio}", flush=True)
