"""What a run returns (:class:`RunResult`, the solver's part of results.json) and its cost per
element and step (results.json "performance")."""

from __future__ import annotations

from dataclasses import dataclass, field

from mpi4py import MPI

#: the parts of "breakdown_ns" results.json always has (docs/scene-format.md), 0 for a run
#: without them
DOCUMENTED_PARTS = ("contact_search", "contact")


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


def performance(comm, plies, steps: int, wall: float, kernel: float, output: float,
                timings: dict) -> dict:
    """Nanoseconds per element and step per core of ``steps`` steps taking ``wall`` seconds,
    and its parts: the force kernels and assembly (``kernel`` s), the output (``output`` s),
    the terms' own (``timings``, name → s) and the update (the rest)."""
    n_cells = comm.allreduce(sum(st.ply.cell_dofs.shape[0] for st in plies), op=MPI.SUM)
    per = 1e9 * comm.size / max(steps * n_cells, 1)
    update = wall - kernel - output
    for seconds in timings.values():
        update -= seconds
    breakdown = {"kernel_and_assembly": per * kernel, "update": per * update,
                 "output": per * output}
    breakdown.update({name: 0.0 for name in DOCUMENTED_PARTS})
    breakdown.update({name: per * seconds for name, seconds in timings.items()})
    return {"elements": int(n_cells), "ns_per_element_step": per * wall,
            "breakdown_ns": breakdown}
