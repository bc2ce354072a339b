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

Serial: the yarn lines must be whole on the process (:func:`check_serial`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fenicsx_drape.errors import SolverError
from fenicsx_drape.model.yarn_lines import yarn_lines
from fenicsx_drape.physics.material import FabricLaw
from fenicsx_drape.physics.term import INTERNAL, Term
from fenicsx_drape.solver.yarn_tension import (ImplicitYarnTension, explicit_tension_time_step,
                                               yarn_chains)

IMPLICIT = "implicit"

#: the labels of the implicit tension in results.json "energies"
WORK_LABEL = "yarn_tension"
ENERGY_LABEL = "yarn_tension_energy"
DISSIPATION_LABEL = "yarn_tension_dissipation"


def shear_only_law(law: FabricLaw) -> FabricLaw:
    """The law of the explicit membrane when the tension is implicit: the same law with
    C11 = C22 = 0 (its frame update then adds N11 = N22 = 0, and C12(γ) unchanged)."""
    return dataclasses.replace(law, C11=0.0, C22=0.0)


def check_serial(comm) -> None:
    """The implicit yarn tension needs every yarn line whole on one process."""
    if comm.size > 1:
        raise SolverError(f"solver.yarn_tension = \"implicit\" runs on one process only (its "
                          f"yarn lines are solved whole), not on {comm.size}; run it serially "
                          f"or use yarn_tension = \"explicit\"")


class YarnTensionTerm(Term):
    """The implicit yarn tension of one P1 ply (module docstring). A ply term with no force of
    its own at xₙ (``force()`` None: the predictor leaves it out) and no bound on the step; its
    work share is the internal force ``f`` = −f_T(xₙ₊₁) of the last step."""

    name = WORK_LABEL
    adds_to = INTERNAL

    def __init__(self, state, tol: float, max_sweeps: int):
        self.state = state
        ply = state.ply
        if ply.degree != 1:
            raise SolverError(f"ply '{ply.name}': the implicit yarn tension needs degree 1")
        points = ply.X.reshape(-1, 3)[:, :2]
        cells = np.asarray(ply.cell_dofs, dtype=np.int64)
        angle = math.degrees(math.atan2(ply.a1[1], ply.a1[0]))
        warp, weft = yarn_lines(points, cells, angle)
        n_nodes = ply.x.size // 3
        chains = yarn_chains(points, cells, warp, weft, ply.law)
        self.solver = ImplicitYarnTension(chains, n_nodes, tol=tol, max_sweeps=max_sweeps)
        self.f = np.zeros(ply.x.size)
        self.works = [(WORK_LABEL, self.f)]
        # the bound the explicit tension would put on the step (reported)
        self.explicit_critical = explicit_tension_time_step(chains, ply.mass[0::3])
        self.sweeps = 0                # over the run
        self.projections = 0
        self.unconverged = 0           # projections that stopped at max_sweeps
        self.max_residual = 0.0

    def project(self, dt: float, dt_x: float, damping: float) -> None:
        """The step's tension, after the predictor and the clamps: x, v of the ply to the end
        of the step, f ← −f_T(xₙ₊₁), and f_int += f for this step's energy increments."""
        st = self.state
        solve = self.solver.project(st.ply.x, st.v, st.ply.mass, st.clamped, dt, dt_x, damping)
        np.negative(self.solver.force(), out=self.f)
        st.f_int += self.f
        self.projections += 1
        self.sweeps += solve.sweeps
        self.unconverged += not solve.converged
        self.max_residual = max(self.max_residual, solve.residual)

    def energy(self) -> float:
        """U_T = Σ ½ k_j C_j² at the current positions (N·mm)."""
        return self.solver.energy(self.state.ply.x)

    def summary(self) -> dict:
        """The solves so far, for results.json (time_step_info.yarn_tension)."""
        return {"scheme": IMPLICIT, "explicit_critical": self.explicit_critical,
                "tolerance": self.solver.tol, "max_sweeps": self.solver.max_sweeps,
                "projections": self.projections,
                "mean_sweeps": self.sweeps / max(1, self.projections),
                "unconverged": self.unconverged, "max_residual": self.max_residual}


def implicit_tension_terms(plies, spec, comm) -> list:
    """With ``spec.yarn_tension`` implicit: for every ply (their terms already set), its
    membrane's law made the shear-only one (the law's kernel parameters and the stable step),
    a :class:`YarnTensionTerm` added to its terms; the new terms. Otherwise none."""
    if getattr(spec, "yarn_tension", "explicit") != IMPLICIT:
        return []
    check_serial(comm)
    out = []
    for st in plies:
        shear = shear_only_law(st.ply.law)
        st.params = shear.params
        membrane = st.term("membrane")
        if membrane is not None:
            membrane.law = shear
        term = YarnTensionTerm(st, spec.yarn_tension_tolerance, spec.yarn_tension_max_sweeps)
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
