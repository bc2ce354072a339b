"""What a run returns (:class:`RunResult`, the solver's part of results.json) and its cost per
element and step (results.json "performance")."""

from __future__ import annotations

from dataclasses import dataclass, field

from mpi4py import MPI

#: the parts of "breakdown_ns" results.json always has (docs/scene-format.md), 0 for a run
#: without them
DOCUMENTED_PARTS = ("contact_search", "contact", "monitoring", "yarn_tension")

#: the plies' terms whose passes are "law" (the membrane pass: the fibre-frame law and the
#: membrane force it is fused with) and "bending" (every bending term's passes) in
#: "breakdown_ns"; "forces" is the rest of "kernel_and_assembly"
LAW_TERMS = ("membrane",)
BENDING_TERMS = ("bending", "in-plane bending")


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
    terms: dict = field(default_factory=dict)     # results.json entries of the terms, by name

    @property
    def contact(self) -> dict | None:
        """results.json "contact" (None without tools and ply–ply contact)."""
        return self.terms.get("contact")


def kernel_parts(plies, kernel: float) -> dict:
    """``kernel`` s (the plies' forces) split by the plies' own pass timers
    (PlyState.pass_times): "law" the :data:`LAW_TERMS`' passes, "bending" the
    :data:`BENDING_TERMS`', "forces" the rest (the other terms' passes, the ghost exchanges,
    the sums into f_int and f_ext), in seconds."""
    law = bending = 0.0
    for st in plies:
        for name, seconds in st.pass_times().items():
            if name in LAW_TERMS:
                law += seconds
            elif name in BENDING_TERMS:
                bending += seconds
    return {"law": law, "bending": bending, "forces": kernel - law - bending}


def performance(comm, plies, steps: int, wall: float, kernel: float, output: float,
                timings: dict) -> dict:
    """Nanoseconds per element and step per core of ``steps`` steps taking ``wall`` seconds,
    and its parts: the force kernels and assembly (``kernel`` s; split into law, bending and
    forces, :func:`kernel_parts`), the output (``output`` s), the terms' own (``timings``,
    name → s) and the update (the rest)."""
    n_cells = comm.allreduce(sum(st.ply.cell_dofs.shape[0] for st in plies), op=MPI.SUM)
    per = 1e9 * comm.size / max(steps * n_cells, 1)
    update = wall - kernel - output
    for seconds in timings.values():
        update -= seconds
    breakdown = {"kernel_and_assembly": per * kernel, "update": per * update,
                 "output": per * output}
    breakdown.update({name: per * s for name, s in kernel_parts(plies, kernel).items()})
    breakdown.update({name: 0.0 for name in DOCUMENTED_PARTS})
    breakdown.update({name: per * seconds for name, seconds in timings.items()})
    return {"elements": int(n_cells), "ns_per_element_step": per * wall,
            "breakdown_ns": breakdown}
