r"""The explicit central-difference loop (shared/DESIGN.md §6).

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

import numba
import numpy as np
from mpi4py import MPI

from fenicsx_drape import compat
from fenicsx_drape.physics.kernels import law_block, membrane_forces, shell_forces, work_increment
from fenicsx_drape.physics.material import STATE_SIZE, STATE_SIZE_BENDING, in_plane_stability_margin
from fenicsx_drape.physics.bending_kernel import NumbaBending
from fenicsx_drape.physics.inplane_bending import NumbaInPlaneBending, UFLInPlaneBending, eigenvalue_bound
from fenicsx_drape.errors import SolverError
from fenicsx_drape.physics.contact.model import ContactModel
from fenicsx_drape.solver.health import check_monitors
from fenicsx_drape.physics.shell import (PlyDiscretisation, UFLBending, UFLMembrane, bending_stable_time_step,
                    bending_step_factor, stable_time_step)


# yarn strain whose strain energy over the plies is the least energy the balance check judges
# against (ExplicitSolver.check_energy)
MICROSTRAIN = 1e-6



# --- energy bookkeeping (fused, no allocation) --------------------------------------------------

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
    :func:`kernels.work_increment` do in four (each reading v_old and v again):

        f = f_ext + f_c (with contact),   v_old ← v,   v ← (a v + Δt m⁻¹ (f − f_int)) b,
        x ← x + Δt_x v,   Δ = ½Δt (v_old + v),
        W_int += f_int·Δ,  W_ext += f_ext·Δ,  W_damp += c m ½(v_old + v)·Δ   (into acc),

    a = 1 − ½cΔt, b = 1/(1 + ½cΔt). Returns the bending work f_bend·Δ and the contact work
    f_c·Δ of the step (0 for what the ply does not have). Positions and velocities are those of
    the four loops; the sums equal theirs to round-off (a different order of the additions)."""
    a = 1.0 - 0.5 * damping * dt
    b = 1.0 / (1.0 + 0.5 * damping * dt)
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
        d = 0.5 * dt * (vo + vn)
        w_int += f_int[i] * d
        w_ext += fe * d
        w_damp += damping * mass[i] * 0.5 * (vo + vn) * d
        if with_bending:
            w_bend += f_bend[i] * d
        if with_contact:
            w_c += f_c[i] * d
    acc[0] += w_int
    acc[1] += w_ext
    acc[2] += w_damp
    return w_bend, w_c


# --- per-ply state ---------------------------------------------------------------------------

def _with_in_plane(critical: float, lam_g: float) -> float:
    """Δt = 2/√(λ_m + λ_g), λ_m = (2/Δt_m)²: the membrane step with the in-plane bending bound
    added (both act on the in-plane dofs; λ_max(K_m + K_g) ≤ λ_m + λ_g)."""
    lam_m = (2.0 / critical) ** 2 if np.isfinite(critical) else 0.0
    return 2.0 / math.sqrt(lam_m + lam_g)


class PlyState:
    """Velocities, forces and the law's state of one ply (everything a checkpoint needs)."""

    def __init__(self, ply: PlyDiscretisation, gravity, assembly: str, clamp_edges=(),
                 moment_edges=(), bending_penalty=8.0, bending_assembly="numba"):
        self.ply = ply
        n = ply.x.size
        self.n3 = 3 * ply.n_owned
        self.v = np.zeros(n)
        self.v_old = np.zeros(n)
        self.f_int = np.zeros(n)
        self.inv_mass = 1.0 / ply.mass
        g = np.zeros(3) if gravity is None else np.asarray(gravity, dtype=float)
        # gravity acts on the physical mass, not the scaled one
        self.f_ext = (ply.mass.reshape(-1, 3) / ply.mass_scaling * g).ravel()
        self.f_gravity = self.f_ext.copy()
        self.clamped = np.zeros(n, dtype=np.bool_)
        npts = ply.n_points
        self.F_prev = np.zeros((npts, 3, 2))
        self.F_prev[:, 0, 0] = 1.0
        self.F_prev[:, 1, 1] = 1.0
        self.S = np.zeros((npts, 3))
        self.gamma = np.zeros(npts)
        self.ufl = UFLMembrane(ply) if assembly == "ufl" else None
        self.params = ply.law.params          # packed once: no allocation in the step
        self.c12_data = ply.law.c12_data
        self.law_block = law_block()          # the kernels' block of points (kernels.py)
        # bending (DESIGN §4b): only for plies with D11, D22 or D12 > 0; otherwise nothing of it
        # exists and the membrane-only kernel runs unchanged
        self.bending = ply.has_bending
        self.bend = None
        self.f_clamp = None
        if self.bending:
            self.state = np.zeros((npts, STATE_SIZE_BENDING))
            self.kappa = np.zeros((npts, 3))   # κ at the last update (flat reference: 0)
            self.M = np.zeros((npts, 3))
            self.dparams = ply.law.bending_params
            # the same forces either way (tests/test_bending_numba.py); "ufl" is the definition
            bending_class = {"numba": NumbaBending, "ufl": UFLBending}[bending_assembly]
            self.bend = bending_class(ply, clamp_edges, moment_edges, alpha=bending_penalty)
            self.f_bend = self.bend.f_b.x.array
            # the slope clamps' share of f_bend (their work is the clamps', ExplicitSolver.energies)
            self.f_clamp = None if self.bend.f_clamp is None else self.bend.f_clamp.x.array
            self.fused_bending_cells = (bending_assembly == "numba"
                                        and np.array_equal(self.bend.d2_owned, ply.d2NdX2))
        else:
            self.state = np.zeros((npts, STATE_SIZE))
        # in-plane yarn bending (inplane_bending.py): only for plies whose material has it
        self.in_plane = None
        self.no_yarns = (np.zeros((0, 2)), np.zeros(0))
        self.fused_yarns = self.no_yarns
        if ply.has_in_plane_bending:
            if bending_assembly == "numba":
                # the facet tables of the bending force serve it too (same facets and rule)
                shared = self.bend.interior if self.bending else None
                self.in_plane = NumbaInPlaneBending(ply, alpha=bending_penalty,
                                                    interior_facets=shared)
            else:
                self.in_plane = UFLInPlaneBending(ply, alpha=bending_penalty)
            if self.bending and self.fused_bending_cells and bending_assembly == "numba":
                # its cell term rides in the material pass with the bending cell term, its
                # facet terms in the bending facet loop: it has no loop of its own
                self.fused_yarns = (self.in_plane.yarnA, self.in_plane.yarnD)
        self.has_edge_loads = bool(moment_edges)
        self.f_membrane = ply.f_fn.x.array     # view made once (dolfinx makes one per call)

    def internal_force(self) -> None:
        """f_int(xₙ) of this ply alone, with its own ghost updates: the three phases below
        with, between them, the updates :meth:`ghost_updates` names (the solver makes those of
        all plies at once, :meth:`ExplicitSolver.internal_forces`; x must have its ghosts)."""
        moments, forces = self.ghost_updates()
        self.cell_forces()
        for fn in moments:
            compat.scatter_forward(fn)
        self.facet_forces()
        for fn in forces:
            compat.scatter_reverse_add(fn)
        self.sum_forces()

    def ghost_updates(self) -> tuple:
        """(moments, forces): the dolfinx Functions whose ghosts the caller updates between
        the phases, forward after :meth:`cell_forces` (M_ref of the ghost cells, for the facet
        terms) and reverse-added after :meth:`facet_forces` (the membrane and bending forces).
        The UFL variants (the definitions, for tests) assemble with dolfinx, which makes its
        own updates: their Functions are not listed."""
        numba_bending = self.bending and isinstance(self.bend, NumbaBending)
        moments = [self.bend.M_q] if numba_bending else []
        forces = ([self.ply.f_fn] if self.ufl is None else []) + ([self.bend.f_b]
                                                                   if numba_bending else [])
        if numba_bending and self.bend.f_clamp is not None:
            forces.append(self.bend.f_clamp)
        return moments, forces

    def cell_forces(self) -> None:
        """Phase 1: the law over [tₙ₋₁, tₙ] at every owned point, the membrane force and (fused)
        the bending cell term of the owned cells, this rank's sums (ghost entries included);
        the moments into the bending force's carrier."""
        p = self.ply
        f = self.f_membrane
        f[:] = 0.0
        if self.bending:
            # the numba bending force takes its cell term from this pass (fused), the facet
            # terms after it; the UFL one assembles everything itself
            fused = self.fused_bending_cells
            if fused:
                self.f_bend[:] = 0.0
            shell_forces(p.x, p.cell_dofs, p.dNdX, p.d2NdX2, p.wdet, p.a1, p.a2, self.F_prev,
                         self.kappa, self.state, self.params, self.c12_data, self.dparams,
                         self.S, self.M, self.gamma, f, self.f_bend, fused, *self.fused_yarns,
                         self.law_block)
        else:
            membrane_forces(p.x, p.cell_dofs, p.dNdX, p.wdet, p.a1, p.a2, self.F_prev, self.state,
                            self.params, self.c12_data, self.S, self.gamma, f, self.law_block)
        if self.ufl is not None:
            self.ufl.set_stress(self.S)
            self.ufl.force(self.f_int)
        if self.bending:
            if isinstance(self.bend, NumbaBending):
                self.bend.store_moments(self.M)
            else:
                self.bend.set_moments(self.M)

    def facet_forces(self) -> None:
        """Phase 2 (M_ref of the ghost cells known): the bending facet terms, with the fused
        in-plane yarn terms, into the bending force (this rank's sums)."""
        if not self.bending:
            return
        if not isinstance(self.bend, NumbaBending):
            self.bend.force()                   # dolfinx assembly, summed over processes
        elif self.fused_yarns is not self.no_yarns:
            self.bend.add_forces(cells=False, in_plane=self.in_plane)
        else:
            self.bend.add_forces(cells=not self.fused_bending_cells)

    def sum_forces(self) -> None:
        """Phase 3 (the forces summed over processes): f_int = membrane + bending (+ in-plane
        yarn bending when it has its own loops)."""
        if self.ufl is None and self.bending:
            np.add(self.f_membrane, self.f_bend, out=self.f_int)      # one pass over f_int
        elif self.ufl is None:
            self.f_int[:] = self.f_membrane
        elif self.bending:
            self.f_int += self.f_bend
        if self.in_plane is not None and self.fused_yarns is self.no_yarns:
            self.f_int += self.in_plane.force()

    def external_force(self, moments) -> None:
        """f_ext(xₙ, tₙ) = gravity + edge moments (``moments``: the values m(tₙ), one per load)."""
        for c, m in zip(self.bend.moment, moments):
            c.value = m
        np.add(self.f_gravity, self.bend.moment_force(), out=self.f_ext)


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
        alpha = getattr(solver_spec, "bending_penalty", 8.0)
        self.plies = [PlyState(p, gravity, solver_spec.assembly,
                               clamp_edges=[c.facets for c in self._slope_clamps[k]],
                               moment_edges=[m.facets for m in self._moments[k]],
                               bending_penalty=alpha,
                               bending_assembly=getattr(solver_spec, "bending_assembly", "numba"))
                      for k, p in enumerate(plies)]
        # the ghost updates of a step, each one message for all plies (halo.ghost_exchange):
        # positions forward before the kernels, moments forward between the cell and facet
        # passes, forces reverse-added after them
        from fenicsx_drape.halo import ghost_exchange
        updates = [st.ghost_updates() for st in self.plies]
        self.ghost_positions = ghost_exchange(comm, [st.ply.x_fn for st in self.plies])
        self.ghost_moments = ghost_exchange(comm, [fn for m, _ in updates for fn in m])
        self.ghost_forces = ghost_exchange(comm, [fn for _, f in updates for fn in f])
        self.bending_alpha = alpha
        self.bending_work = 0.0
        self.slope_clamp_work = 0.0        # Σ f_clamp·Δ: minus the slope clamps' work on the plies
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
        weight = comm.allreduce(sum(float(np.linalg.norm(st.f_gravity[:st.n3].reshape(-1, 3),
                                                         axis=1).sum()) for st in self.plies),
                                op=MPI.SUM)
        pushed = sum(abs(t.force) for t in (tools or []) if t.motion == "force")
        # and the strain energy of a yarn strain of 1e-6 over every ply, ½ min(C11, C22) ε² A:
        # a ply lying untouched (no gravity, the punch still above it) has only round-off
        # energies (1e-18 N·mm), whose balance "error" is anything
        microstrain = comm.allreduce(sum(0.5 * min(st.ply.law.C11, st.ply.law.C22)
                                         * MICROSTRAIN ** 2 * float(st.ply.wdet.sum())
                                         for st in self.plies), op=MPI.SUM)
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
        """Stable step = min over plies of the membrane (element eigenvalues) and, for bending
        plies, the bending estimate (shell.bending_stable_time_step); says which one limits."""
        infos = [stable_time_step(s.ply, self.comm) for s in self.plies]
        binfo = [bending_stable_time_step(s.ply, self.comm, self.bending_alpha) if s.bending
                 else None for s in self.plies]
        # in-plane yarn bending acts on the membrane's dofs: its λ adds to the membrane's
        self._in_plane_lambda = [eigenvalue_bound(s.ply, self.comm, self.bending_alpha)
                                 for s in self.plies]
        for k, lam in enumerate(self._in_plane_lambda):
            if lam > 0.0:
                infos[k]["critical"] = _with_in_plane(infos[k]["critical"], lam)
        cands = []
        for k, st in enumerate(self.plies):
            what = ("membrane + in-plane bending" if self._in_plane_lambda[k] > 0.0
                    else "membrane")
            cands.append((infos[k]["critical"], f"{what} (ply '{st.ply.name}')", k))
            if binfo[k] is not None:
                cands.append((binfo[k]["critical"], f"bending (ply '{st.ply.name}')", k))
        crit, limited_by, k = min(cands, key=lambda c: c[0])
        safety = self.spec.time_step_safety
        if self.spec.time_step > 0.0:
            if self.spec.time_step > crit:
                raise SolverError(
                    f"solver.time_step = {self.spec.time_step:.4g} s is above the stable step "
                    f"{crit:.4g} s ({limited_by}); use time_step = 0 "
                    f"for the automatic step {safety * crit:.4g} s")
            dt = self.spec.time_step
        else:
            dt = safety * crit
        n_steps = max(1, int(math.ceil(self.spec.end_time / dt - 1e-9)))
        m_crit = min(i["critical"] for i in infos)
        b_crit = [b["critical"] for b in binfo if b is not None]
        self._bending_reference = [b["critical"] if b is not None else None for b in binfo]
        return {"time_step": self.spec.end_time / n_steps, "steps": n_steps, "critical": crit,
                "limited_by": limited_by, "membrane_critical": m_crit,
                "bending_critical": min(b_crit) if b_crit else None,
                "wave_speed_estimate": infos[k]["wave_speed_estimate"],
                "min_altitude": infos[k]["min_altitude"], "safety": safety,
                "initial_time_step": self.spec.end_time / n_steps, "initial_steps": n_steps,
                "changes": []}

    def current_stable_time_step(self) -> tuple:
        """(critical step, what limits it) of the current configuration, min over the plies of

        - the membrane bound of the deformed cells (shell.stable_time_step with the
          deformation gradient F of the last force evaluation), and
        - the bending estimate of the reference scaled by the thinning h/h₀ of the cells'
          shortest altitude (shell.bending_step_factor).

        Shear thins the cells across the yarns, and the bending frequency follows (measured in
        tests/test_stability.py): at 47° of shear the step is half the flat one, below the step
        a 0.9 safety had chosen there (the divergences of the stiff wrinkle scene).
        """
        cands = []
        for k, st in enumerate(self.plies):
            m = stable_time_step(st.ply, self.comm, st.F_prev)["critical"]
            lam_g = self._in_plane_lambda[k]
            if lam_g > 0.0 or self._bending_reference[k] is not None:
                f, r, at = bending_step_factor(st.ply, self.comm)
            if lam_g > 0.0:
                # the in-plane bending bound follows the thinned cells as bending does
                m = _with_in_plane(m, lam_g / f ** 2)
            cands.append((m, f"membrane{' + in-plane bending' if lam_g > 0.0 else ''} "
                             f"(ply '{st.ply.name}')"))
            if self._bending_reference[k] is not None:
                cands.append((self._bending_reference[k] * f,
                              f"bending (ply '{st.ply.name}', cells thinned to h/h0 = {r:.3f} "
                              f"near X = ({at[0]:.1f}, {at[1]:.1f}) mm)"))
        return min(cands, key=lambda c: c[0])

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
                f"{self.in_plane_stability_report()}")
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
        """A sentence for the divergence messages when some yarn is compressed beyond the
        in-plane stability limit (margin C12(|γ|) + N_yarn < 0, material.in_plane_stability_margin):
        where the margin is least (ply, place, the yarn's N, C12 there) and on how many points
        of that ply it is negative; "" when every point is within the limit."""
        worst, counts = None, {}
        for st in self.plies:
            m = in_plane_stability_margin(st.state, st.gamma, st.ply.law)
            counts[st.ply.name] = (int(np.count_nonzero(m < 0.0)), int(m.size))
            if m.size == 0:
                continue
            k = int(np.argmin(m))
            if worst is None or m[k] < worst[0]:
                yarn = "warp" if st.state[k, 0] <= st.state[k, 4] else "weft"
                worst = (float(m[k]), st.ply.name, k // st.ply.dNdX.shape[1], yarn,
                         float(min(st.state[k, 0], st.state[k, 4])), float(np.degrees(abs(st.gamma[k]))))
        found = [f for f in self.comm.allgather(None if worst is None else
                                                worst + (self._cell_centre(worst[1], worst[2]),))
                 if f is not None]
        totals = {}
        for c in self.comm.allgather(counts):
            for name, (neg, n) in c.items():
                a, b = totals.get(name, (0, 0))
                totals[name] = (a + neg, b + n)
        if not found:
            return ""
        margin, ply, _, yarn, N, gamma, where = min(found, key=lambda f: f[0])
        if margin >= 0.0:
            return ""
        neg, n = totals[ply]
        law = next(st.ply.law for st in self.plies if st.ply.name == ply)
        Dg = max(law.in_plane_bending_warp, law.in_plane_bending_weft)
        if Dg > 0.0:
            # with in-plane yarn bending, waves shorter than 2π √(D_g/|C12 + N|) stay stable
            cure = (f"with in_plane_bending = {Dg:g} N·mm only in-plane waves longer than "
                    f"2π√(D_g/|C12 + N|) = {2.0 * np.pi * np.sqrt(Dg / -margin):.3g} mm can grow")
        else:
            cure = ("a yarn compressed beyond C12 turns in plane and, with no in-plane yarn "
                    "bending (material in_plane_bending), the cells shear into a band one cell "
                    "wide")
        return (f"; in-plane stability is lost in ply '{ply}': near X = ({where[0]:.1f}, "
                f"{where[1]:.1f}) mm its {yarn} carries N = {N:.3g} N/mm against the shear "
                f"stiffness C12({gamma:.0f}°) = {margin - N:.3g} N/mm (C12 + N < 0 at "
                f"{100.0 * neg / max(n, 1):.1f} % of the ply's points): {cure} (README, "
                f"Wrinkles)")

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
        """Time-dependent data of the bending forms at t: clamp normals n̂(t), edge moments."""
        for k, st in enumerate(self.plies):
            if not st.bending:
                continue
            for c, nh in zip(self._slope_clamps[k], st.bend.n_hat):
                nh.value[:] = c.normal(t)

    def _external(self, t: float) -> None:
        for k, st in enumerate(self.plies):
            if st.has_edge_loads:
                st.external_force([m.value(t) for m in self._moments[k]])

    def internal_forces(self) -> None:
        """f_int(xₙ) of every ply (PlyState.internal_force), each ghost update once for all
        plies: x forward, the cell passes, M_ref forward, the facet passes, the forces
        reverse-added, f_int summed."""
        self.ghost_positions.forward()
        for st in self.plies:
            st.cell_forces()
        self.ghost_moments.forward()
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
                # no clamped entry: the update and the energy increments in one pass
                f_c = st.f_c if contact is not None else st.f_ext
                f_bend = st.f_bend if st.bending else st.f_ext
                w_bend, w_c = free_ply_step(st.ply.x, st.v, st.v_old, st.f_int, st.f_ext, f_c,
                                            f_bend, st.inv_mass, st.ply.mass, dt, damping, st.n3,
                                            dt_x, contact is not None, st.bending,
                                            self.energy_acc)
                if st.bending:
                    self.bending_work += w_bend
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
            if st.bending:
                self.bending_work += work_increment(st.f_bend, st.v_old, st.v, dt, st.n3)
                if st.f_clamp is not None:
                    self.slope_clamp_work += work_increment(st.f_clamp, st.v_old, st.v, dt,
                                                            st.n3)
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
        slope_clamped = any(st.f_clamp is not None for st in self.plies)
        w_sc = self.comm.allreduce(self.slope_clamp_work, op=MPI.SUM) if slope_clamped else 0.0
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
        if any(st.bending for st in self.plies):
            # the internal work split by the force that did it (hypoelastic: work, not ½M:κ)
            w_b = self.comm.allreduce(self.bending_work, op=MPI.SUM) - w_sc
            out["bending"] = w_b
            out["membrane"] = w_int - w_b
        if slope_clamped:
            out["slope_clamps"] = -w_sc
        return out

    def check_health(self) -> None:
        """Stop the run when it can no longer be trusted: non-finite positions or resultants,
        a collapsed element (area ratio J below ``solver.min_area_ratio``) or a yarn stretched or
        compressed beyond ``solver.max_fibre_strain``. The message names the quantity, the
        step, the ply and the place (reference coordinates of the worst cell)."""
        spec = self.spec
        worst = None                     # (kind, value, ply, x, y) of the first breach here
        for st in self.plies:
            p = st.ply
            finite = np.all(np.isfinite(p.x[:st.n3])) and np.all(np.isfinite(st.S))
            if st.bending:
                finite = finite and np.all(np.isfinite(st.M))
            if not finite:
                worst = ("non-finite positions or stresses", float("nan"), p.name, None)
                break
            if st.F_prev.shape[0] == 0:
                continue
            F = st.F_prev
            C = np.einsum("pia,pib->pab", F, F)
            J = np.sqrt(np.maximum(C[:, 0, 0] * C[:, 1, 1] - C[:, 0, 1] ** 2, 0.0))
            lam = np.stack([np.sqrt(np.einsum("a,pab,b->p", a, C, a)) for a in (p.a1, p.a2)], axis=1)
            strain = np.abs(lam - 1.0).max(axis=1)
            nq = p.wdet.shape[1]
            if J.min() < spec.min_area_ratio:
                k = int(np.argmin(J))
                worst = (f"collapsed element: area ratio J = {J[k]:.3g} < solver.min_area_ratio = "
                         f"{spec.min_area_ratio:g}", J[k], p.name, k // nq)
                break
            if strain.max() > spec.max_fibre_strain:
                k = int(np.argmax(strain))
                worst = (f"fibre strain {strain[k]:.3g} beyond solver.max_fibre_strain = "
                         f"{spec.max_fibre_strain:g}", strain[k], p.name, k // nq)
                break
        found = self.comm.allgather(None if worst is None else
                                    (worst[0], worst[2], self._cell_centre(worst[2], worst[3])))
        for f in found:
            if f is not None:
                what, ply, where = f
                at = f" near X = ({where[0]:.1f}, {where[1]:.1f}) mm" if where is not None else ""
                raise SolverError(f"the run diverged at step {self.step} (t = {self.time:.6g} s): "
                                  f"{what} in ply '{ply}'{at}; reduce solver.time_step_safety "
                                  f"or check the scene")

    def _cell_centre(self, ply_name, cell):
        """Reference centroid of a local cell of a ply (for messages)."""
        if cell is None:
            return None
        for st in self.plies:
            if st.ply.name == ply_name:
                nodes = compat.geometry_cell_nodes(st.ply.msh)[cell]
                return st.ply.msh.geometry.x[nodes, :2].mean(axis=0).tolist()
        return None

    def check_energy(self, e: dict) -> None:
        """Stop when the energy balance is off by more than ``solver.max_energy_error`` of the
        largest energy seen so far (external work, or kinetic + internal + damping), and at
        least of ``energy_floor``, the dead loads (weights, force-controlled tools) times the
        thinnest ply plus the strain energy of a yarn strain of 1e-6 (MICROSTRAIN) over every
        ply: a ply resting on a tool under its weight has only the energy of its contact
        springs' oscillation, ~W Δt²/α·W ≪ W h, and an untouched ply without gravity only
        round-off (1e-18 N·mm); the relative error of either says nothing.
        Not checked in the first 10 % of the run, where all energies are near zero and contact
        or clamps just start to act."""
        scale = max(abs(e["external"]), e["kinetic"] + abs(e["internal"]) + abs(e["damping"]))
        self._energy_scale = max(getattr(self, "_energy_scale", 0.0), scale, self.energy_floor)
        if self.step < 0.1 * self.dt_info["steps"] or self._energy_scale <= 0.0:
            return
        error = e["balance_error"] * scale / self._energy_scale
        if abs(error) > self.spec.max_energy_error:
            raise SolverError(f"energy balance error {100 * error:.2f} % at step {self.step} "
                              f"(t = {self.time:.6g} s) exceeds solver.max_energy_error = "
                              f"{100 * self.spec.max_energy_error:g} %: the run is not to be trusted")

    # checkpoint/restart (checkpoint.py) ------------------------------------------------------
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
