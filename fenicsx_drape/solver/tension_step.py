r"""The implicit yarn tension in the time loop (docs/implicit-tension.md): a scene with
``[solver] yarn_tension = "implicit"`` leaves the yarn tension out of the explicit membrane
and resolves it after the explicit predictor, ply by ply.

The explicit part. The membrane's law keeps its shear and loses its tension,
C11 = C22 = 0 (:func:`shear_only_law`): its force is the shear resultant alone, and its stable
step (docs/method.md §6b) is that of the shear, so the step is set by shear, bending and
contact; the tension's own explicit bound (:func:`~fenicsx_drape.solver.yarn_tension.
explicit_tension_time_step`) is reported, not used.

The implicit part. After the predictor of every other force and the clamps' prescribed motion,
:meth:`YarnTensionTerm.project` solves the step's tension at its end,
x = x* + h² M⁻¹ f_T(x), v = v* + (x − x*)/Δt_x (:class:`~fenicsx_drape.solver.yarn_tension.
ImplicitYarnTension`), which is the damped leapfrog of solver.integrator with the force
f_T(xₙ₊₁) added:

    m (v_{n+½} − v_{n−½})/Δt = f_ext + f_c − f_int(xₙ) + f_T(xₙ₊₁) − c m v̄ .

Energy. The step's work is then accumulated as every other force's (docs/method.md §6d) with
the internal force −f_T(xₙ₊₁) added to f_int for that step (:meth:`project` adds it; the forces
at tₙ₊₁ make f_int again), so the balance W_ext = W_int + K + W_damp holds to round-off, and
the reaction of a clamp includes the tension on its nodes. The tension's share of W_int,
W_T = Σ −f_T·Δₙ, is reported as ``yarn_tension`` (the term's ``works``), its stored energy
U_T = Σ ½ k_j C_j² as ``yarn_tension_energy``, and W_T − U_T as ``yarn_tension_dissipation``:
the energy backward Euler in the tension removes (docs/implicit-tension.md: nothing of an
elastic spring's in an exact integration), part of W_int, not a term of its own in the balance.

Outputs. The explicit membrane's law keeps N11 = N22 = 0 in its state; for what reads N
there (the XDMF frames, the in-plane stability margin and its report) :func:`tension_in_state`
writes the tension of each triangle's warp and weft edge into those components and puts the
zeros back after (the membrane's force would otherwise count the tension twice).

The stable step. With the step followed (``adaptive_time_step``), the membrane's bound is that
of the shear with the largest C12 the ply has reached, max C12(|γ'|) over 0 ≤ |γ'| ≤ the
largest |γ| so far (:func:`step_law`, :func:`reach_shear`), so the step starts at the shear
stiffness of the flat ply and is lowered as the shear stiffens; otherwise C12's largest over
0..60°, as for the explicit membrane.

Parallel: every yarn line is solved whole on rank 0, its node values gathered there and the
results sent back each step (:mod:`fenicsx_drape.solver.yarn_gather`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from fenicsx_drape.errors import SolverError
from fenicsx_drape.model.yarn_lines import unheld_report, yarn_lines
from fenicsx_drape.physics.material import C12_POLYNOMIAL, FabricLaw
from fenicsx_drape.physics.term import INTERNAL, Term
from fenicsx_drape.solver.yarn_gather import LatticeGather
from fenicsx_drape.solver.yarn_tension import (ImplicitYarnTension, cell_segments, cell_tension,
                                               explicit_tension_time_step, yarn_chains)

IMPLICIT = "implicit"

#: the labels of the implicit tension in results.json "energies"
WORK_LABEL = "yarn_tension"
ENERGY_LABEL = "yarn_tension_energy"
DISSIPATION_LABEL = "yarn_tension_dissipation"


def shear_only_law(law: FabricLaw) -> FabricLaw:
    """The law of the explicit membrane when the tension is implicit: the same law with
    C11 = C22 = 0 (its frame update then adds N11 = N22 = 0, and C12(γ) unchanged)."""
    return dataclasses.replace(law, C11=0.0, C22=0.0)


class YarnTensionTerm(Term):
    """The implicit yarn tension of one P1 ply (module docstring). A ply term with no force of
    its own at xₙ (``force()`` None: the predictor leaves it out) and no bound on the step; its
    work share is the internal force ``f`` = −f_T(xₙ₊₁) of the last step.

    The lines are solved whole on rank 0 (:class:`~fenicsx_drape.solver.yarn_gather.
    LatticeGather`): ``solver`` (the :class:`~fenicsx_drape.solver.yarn_tension.
    ImplicitYarnTension` of the whole ply) exists there only. The arrays a restart needs are
    attributes of the term, so the checkpoint keeps them (output.checkpoint): ``multipliers``
    and ``last_h2`` (the warm start of the next solve; rank 0's, empty elsewhere), ``f`` and
    ``gamma_reached`` (the largest |γ| so far, for the stable step)."""

    name = WORK_LABEL
    adds_to = INTERNAL

    def __init__(self, state, tol: float, max_sweeps: int, comm):
        self.state = state
        ply = state.ply
        if ply.degree != 1:
            raise SolverError(f"ply '{ply.name}': the implicit yarn tension needs degree 1")
        self.comm = comm
        self.lattice = LatticeGather(comm, ply.X.reshape(-1, 3)[:, :2], ply.n_owned,
                                     ply.cell_dofs)
        lat = self.lattice
        n3 = 3 * lat.n_nodes
        self.work = TensionWork(np.zeros(n3) if lat.root else None,
                                np.zeros(n3) if lat.root else None, np.zeros(3 * ply.n_owned),
                                np.zeros(n3) if lat.root else None)
        self.tolerance, self.max_sweeps = float(tol), int(max_sweeps)
        lat.gather(ply.mass, self.work.mass)
        self.solver = None
        explicit_critical = None
        if lat.root:
            angle = math.degrees(math.atan2(ply.a1[1], ply.a1[0]))
            warp, weft = yarn_lines(lat.points, lat.cells, angle)
            unheld = unheld_report(lat.points, lat.cells, warp, weft)
            chains = yarn_chains(lat.points, lat.cells, warp, weft, ply.law)
            self.solver = ImplicitYarnTension(chains, lat.n_nodes, tol=tol,
                                              max_sweeps=max_sweeps)
            self.work.segments = cell_segments(lat.cells, chains)
            owner = np.repeat(np.arange(comm.size), lat.counts)
            lines = [owner[c.nodes[c.offsets[k]:c.offsets[k + 1]]] for c in chains
                     for k in range(c.n_lines)]
            self.work.lines = (len(lines), sum(int(o.min() != o.max()) for o in lines))
            explicit_critical = explicit_tension_time_step(chains, self.work.mass[0::3])
        # the bound the explicit tension would put on the step (reported)
        self.explicit_critical = comm.bcast(explicit_critical, root=0)
        unheld = comm.bcast(unheld if lat.root else None, root=0)
        if unheld:  # only the shear would resist such a triangle's stretch along that yarn
            raise SolverError(f"ply '{ply.name}': the implicit yarn tension needs a warp and a "
                              f"weft yarn edge in every triangle (the aligned lattice at 0°, 90° "
                              f"or 45° with sides fitting its step, docs/method.md §5): {unheld}")
        self.multipliers = self.solver.multipliers if lat.root else np.zeros(0)
        self.last_h2 = self.solver.last_h2 if lat.root else np.zeros(1)
        self.f = np.zeros(ply.x.size)
        self.works = [(WORK_LABEL, self.f)]
        self.gamma_reached = 0.0       # the largest |γ| of the ply so far (reach_shear)
        self.sweeps = 0                # over the run (counted on rank 0)
        self.projections = 0
        self.unconverged = 0           # projections that stopped at max_sweeps
        self.max_residual = 0.0
        self.saved = None              # the law's N11, N22 while the tension is in the state
        # solved with the kinematic contact (CoupledProjection): steps, rounds, the most rounds
        # of a step, steps stopped at the cap and the largest residual they left (a dict: not
        # in the checkpoint, whose format stays; a restarted run counts its own steps)
        self.coupled = {"steps": 0, "rounds": 0, "most_rounds": 0, "unconverged": 0,
                        "max_residual": 0.0}
        # this rank's seconds in the solves and residuals (results.json performance)
        self.solve_time = 0.0

    def project(self, dt: float, dt_x: float, damping: float) -> None:
        """The step's tension, after the predictor and the clamps (collective): x, v of the
        ply's owned entries to the end of the step, f ← −f_T(xₙ₊₁) on them, and f_int += f
        for this step's energy increments."""
        self.solve(dt, dt_x, damping)
        self.add_force()

    def solve(self, dt: float, dt_x: float, damping: float) -> None:
        """The tension solve of :meth:`project` without f_int += f (collective)."""
        t0 = time.perf_counter()
        st, lat, w = self.state, self.lattice, self.work
        if not w.gathered:
            w.held = lat.gather_bool(st.clamped)
            w.gathered = True
        lat.gather(st.ply.x, w.x)
        if lat.root:
            self.count(self.solver.solve(w.x, w.mass, w.held, dt, dt_x, damping))
            np.divide(self.solver.q, self.solver.h2, out=w.f)      # −f_T = ∇Cᵀλ/h²
        self.move(dt_x)
        self.solve_time += time.perf_counter() - t0

    def count(self, solve) -> None:
        """A solve's sweeps into the run's counts (rank 0)."""
        self.projections += 1
        self.sweeps += solve.sweeps
        self.unconverged += not solve.converged
        self.max_residual = max(self.max_residual, solve.residual)

    def move(self, dt_x: float) -> None:
        """Rank 0's solved positions and −f_T to the owned entries: v += (x_new − x)/Δt_x,
        x ← x_new, f ← −f_T (collective)."""
        st, w = self.state, self.work
        n3 = st.n3
        self.lattice.scatter_two(w.x, w.f, w.owned, self.f)
        x, v = st.ply.x, st.v
        v[:n3] += (w.owned - x[:n3]) / dt_x
        x[:n3] = w.owned

    def add_force(self) -> None:
        """f_int += f = −f_T(xₙ₊₁) for this step's energy increments (once a step)."""
        self.state.f_int += self.f

    def moved_residual(self) -> float:
        """The residual of the step's tension (max(r_c, r_g), as strains) after another
        projection moved the nodes, its impulses taken into the predictor
        (ImplicitYarnTension.moved_by), and f ← −f_T at the moved positions (collective)."""
        t0 = time.perf_counter()
        lat, w = self.lattice, self.work
        lat.gather(self.state.ply.x, w.x)
        r = 0.0
        if lat.root:
            r = self.solver.moved_by(w.x, w.mass, w.held)
            np.divide(self.solver.q, self.solver.h2, out=w.f)
        lat.scatter(w.f, self.f)
        r = self.comm.bcast(r, root=0)
        self.solve_time += time.perf_counter() - t0
        return r

    def solve_again(self, dt_x: float) -> None:
        """The step's tension solved again from the moved positions (after
        :meth:`moved_residual`), the multipliers as they are: x, v, f of the owned entries
        (collective)."""
        t0 = time.perf_counter()
        lat, w = self.lattice, self.work
        if lat.root:
            solve = self.solver.iterate(w.x, w.mass, w.held)
            self.sweeps += solve.sweeps
            np.divide(self.solver.q, self.solver.h2, out=w.f)
        self.move(dt_x)
        self.solve_time += time.perf_counter() - t0

    def energy(self) -> float:
        """U_T = Σ ½ k_j C_j² at the current positions (N·mm; rank 0's, 0 elsewhere;
        collective)."""
        self.lattice.gather(self.state.ply.x, self.work.x)
        return self.solver.energy(self.work.x) if self.lattice.root else 0.0

    def cell_tension(self) -> np.ndarray:
        """(this rank's owned cells, 2): N_warp, N_weft of every triangle (N/mm), the
        N_j = T_j/w_j of its warp and weft edge (yarn_tension.cell_tension; collective)."""
        values = None
        if self.lattice.root:
            s = self.solver
            N = [s.tension(c.family) if s.h2 > 0.0 else np.zeros(c.n_segments)
                 for c in s.chains]
            values = cell_tension(self.lattice.cells, self.work.segments, s.chains, N)
        return self.lattice.scatter_cells(values)

    def fill_state(self) -> None:
        """The law's warp and weft frame components (``state[:, 0]``, ``state[:, 4]``, what
        the outputs read as N11, N22) ← the implicit tension of each cell, the shear-only
        values kept for :meth:`restore_state` (collective)."""
        st = self.state
        nc, nq = st.ply.wdet.shape
        N = self.cell_tension()
        s = st.state.reshape(nc, nq, -1)
        self.saved = (s[:, :, 0].copy(), s[:, :, 4].copy())
        s[:, :, 0] = N[:, 0, None]
        s[:, :, 4] = N[:, 1, None]

    def restore_state(self) -> None:
        """The explicit membrane's own N11, N22 back (they stay out of its force)."""
        if self.saved is None:
            return
        st = self.state
        nc, nq = st.ply.wdet.shape
        s = st.state.reshape(nc, nq, -1)
        s[:, :, 0], s[:, :, 4] = self.saved
        self.saved = None

    def summary(self) -> dict:
        """The solves so far and the tension now, for results.json (time_step_info.
        yarn_tension; collective)."""
        N = self.cell_tension()
        rng = {}
        for k, name in enumerate(("warp", "weft")):
            lo = self.comm.allreduce(float(N[:, k].min(initial=np.inf)), op=MPI.MIN)
            hi = self.comm.allreduce(float(N[:, k].max(initial=-np.inf)), op=MPI.MAX)
            rng[name] = [lo, hi]
        counts = self.comm.bcast((self.projections, self.sweeps, self.unconverged,
                                  self.max_residual, self.work.lines), root=0)
        projections, sweeps, unconverged, residual, (lines, across) = counts
        out = {"scheme": IMPLICIT, "explicit_critical": self.explicit_critical,
                "tolerance": self.tolerance, "max_sweeps": self.max_sweeps,
                "projections": projections, "mean_sweeps": sweeps / max(1, projections),
                "unconverged": unconverged, "max_residual": residual,
                "tension_range": rng, "gamma_reached_deg": math.degrees(self.gamma_reached),
                "lines": lines, "lines_across_ranks": across}
        c = self.coupled
        if c["steps"]:
            out["coupled_contact"] = {
                "steps": c["steps"], "mean_rounds": c["rounds"] / c["steps"],
                "max_rounds": c["most_rounds"], "round_cap": self.max_sweeps,
                "unconverged": c["unconverged"], "max_residual": c["max_residual"]}
        return out


#: the most rounds (tension solve, contact pass) of one step of :class:`CoupledProjection`
#: by default (the time loop gives it the scene's ``yarn_tension_max_sweeps``)
MAX_COUPLED_ROUNDS = 50


class CoupledProjection:
    r"""The implicit tension and the kinematic contact of a step solved together
    (docs/implicit-tension.md, "With kinematic contact"): a projection of the step's end
    (solver.integrator ``implicit``) in place of the two one after the other.

    One after the other, the contact's projection moves nodes onto the tools after the
    tension has been solved, and the yarns it stretches so have no tension in that step: the
    stored U_T grows beyond the tension's work (energy made, which backward Euler cannot
    make). Here the two constraint sets are iterated by block Gauss–Seidel, each round

        the tension solved (from the positions reached, its multipliers as they are), with
            the contact's impulses of the step so far in its predictor, x* ← x* + d
            (d = h² M⁻¹ f_k: the contact's displacement since the last solve,
            ImplicitYarnTension.moved_by);
        the contact's pass from there (ContactModel.projection_pass, the Coulomb cone on the
            step's whole impulse: contact.kinematic.kinematic_tool_contact_accumulated);
        the tension's residual max(r_c, r_g) (strains) at the positions the contact left,

    until that residual is ≤ the tension's tolerance (``yarn_tension_tolerance``), at most
    ``max_rounds`` rounds (``yarn_tension_max_sweeps``, the cap of each solve's sweeps too;
    then the step goes on with what it has; the rounds, the steps that
    stopped at the cap and the largest residual they left are reported in
    ``time_step_info.yarn_tension.<ply>.coupled_contact``). The step ends after a contact pass:
    no penetration, and the yarn constraints within the tolerance there, so the tension force
    of the step −f_T(xₙ₊₁) (its share of f_int, with the final multipliers at the final
    positions) and the contact's force (f_c, the sum of its passes' impulses) are those of one
    end state, and the contact's friction acts on the final tension."""

    def __init__(self, tensions, contact, tol: float, max_rounds: int = MAX_COUPLED_ROUNDS):
        self.tensions = list(tensions)
        self.contact = contact
        self.tol = float(tol)
        self.max_rounds = int(max_rounds)

    def project(self, dt: float, dt_x: float, damping: float) -> None:
        """The step's end (class docstring; collective)."""
        for t in self.tensions:
            t.solve(dt, dt_x, damping)
        solved = sum(t.solve_time for t in self.tensions)
        step = self.contact.begin_projection(dt, dt_x, damping)
        step.accumulate = True
        rounds = 0
        while True:
            self.contact.projection_pass(step)
            rounds += 1
            r = max(t.moved_residual() for t in self.tensions)
            if r <= self.tol or rounds >= self.max_rounds:
                break
            for t in self.tensions:
                t.solve_again(dt_x)
        # the tension's rounds within the projection are the tension's time, not the
        # contact's (results.json performance)
        step.elsewhere += sum(t.solve_time for t in self.tensions) - solved
        self.contact.finish_projection(step)
        for t in self.tensions:
            t.add_force()
            c = t.coupled
            c["steps"] += 1
            c["rounds"] += rounds
            c["most_rounds"] = max(c["most_rounds"], rounds)
            if r > self.tol:
                c["unconverged"] += 1
                c["max_residual"] = max(c["max_residual"], r)


@dataclass
class TensionWork:
    """What :class:`YarnTensionTerm` keeps besides its state (not checkpointed: made again by
    a restarted run): rank 0's gathered positions ``x`` and masses ``mass`` (3N; None
    elsewhere), this rank's owned entries ``owned``; on rank 0 the warp and weft edge of every
    cell (``segments``, yarn_tension.cell_segments) and the clamped entries ``held`` (gathered
    at the first step: the clamps are set after the terms)."""

    x: np.ndarray | None
    mass: np.ndarray | None
    owned: np.ndarray
    f: np.ndarray | None             # rank 0: −f_T of the step (3N)
    segments: np.ndarray | None = None
    held: np.ndarray | None = None
    gathered: bool = False
    lines: tuple = (0, 0)            # rank 0: (yarn lines, lines with nodes on several ranks)


@contextmanager
def tension_in_state(terms):
    """Within it, the law's state of every implicit ply holds the implicit tension in its warp
    and weft components (YarnTensionTerm.fill_state), for what reads N there: the output
    frames, the in-plane stability margin and report (solver.health). Outside it the explicit
    membrane's force must not see it (it would count the tension twice). Collective."""
    for t in terms:
        t.fill_state()
    try:
        yield
    finally:
        for t in terms:
            t.restore_state()


def with_tension_in_state(writer, terms):
    """The frame writer ``writer(solver, t)`` called within :func:`tension_in_state`
    (``writer`` itself without implicit terms or without a writer)."""
    if writer is None or not terms:
        return writer

    def write(solver, t):
        with tension_in_state(terms):
            writer(solver, t)
    return write


def step_law(law: FabricLaw, gamma: float | None) -> FabricLaw:
    """The law of the explicit part's stable step: the shear-only law
    (:func:`shear_only_law`) with C12 the largest value of C12(|γ'|) over 0 ≤ |γ'| ≤ ``gamma``
    (the largest C12 the ply has reached), as a constant; ``gamma`` None: the shear-only law
    itself (the membrane bound then takes C12's largest over 0..60°, for a run whose step is
    not followed)."""
    shear = shear_only_law(law)
    if gamma is None:
        return shear
    g = np.append(np.linspace(0.0, float(gamma), 61), float(gamma))
    c12 = max(float(np.max(law.c12(g))), 0.0)
    return dataclasses.replace(shear, c12_kind=C12_POLYNOMIAL, c12_coeffs=np.array([c12]))


def reach_shear(terms, comm) -> None:
    """Before the stable step is taken again (time_step.follow_stable_step): each implicit
    ply's largest |γ| so far (over its points and ranks) and its membrane's step law for the
    C12 reached there (:func:`step_law`). Collective."""
    for t in terms:
        st = t.state
        g = float(np.max(np.abs(st.gamma), initial=0.0))
        t.gamma_reached = max(t.gamma_reached, comm.allreduce(g, op=MPI.MAX))
        membrane = st.term("membrane")
        if membrane is not None:
            membrane.law = step_law(st.ply.law, t.gamma_reached)


def implicit_tension_terms(plies, spec, comm) -> list:
    """With ``spec.yarn_tension`` implicit: for every ply (their terms already set), its
    membrane's law made the shear-only one (the law's kernel parameters) and the law of its
    stable step that of the C12 at the reference (:func:`step_law`; with
    ``adaptive_time_step`` off, C12's largest over 0..60°), a :class:`YarnTensionTerm` added to
    its terms; the new terms. Otherwise none. Collective."""
    if getattr(spec, "yarn_tension", "explicit") != IMPLICIT:
        return []
    adaptive = getattr(spec, "adaptive_time_step", True)
    out = []
    for st in plies:
        law = st.ply.law
        st.params = shear_only_law(law).params
        membrane = st.term("membrane")
        if membrane is not None:
            membrane.law = step_law(law, 0.0 if adaptive else None)
        term = YarnTensionTerm(st, spec.yarn_tension_tolerance, spec.yarn_tension_max_sweeps,
                               comm)
        st.set_terms(st.terms + [term])
        st.f_implicit = term.f
        out.append(term)
    return out


def add_tension_energies(energies: dict, terms, comm) -> dict:
    """The implicit tension's stored energy and the scheme's dissipation W_T − U_T
    (module docstring) added to a balance's ``energies`` (collective)."""
    if terms:
        stored = comm.allreduce(sum(t.energy() for t in terms))
        energies[ENERGY_LABEL] = stored
        energies[DISSIPATION_LABEL] = energies.get(WORK_LABEL, 0.0) - stored
    return energies
