"""Run-health monitors beyond solver.check_health/check_energy (issue 6), checked at every
history sample; a breach raises :class:`solver.SolverError` (exit 3) naming the quantity, the
step and the ply or tool:

- ``solver.max_kinetic_ratio`` (0: off): the kinetic over the internal energy K/U, a run meant
  to be quasi-static whose inertia dominates. Not checked in the first 10 % of the run (U is
  still ~0 there, as for solver.max_energy_error) nor while U ≤ 0.
- ``contact.max_penetration`` (0: off): the largest penetration of a ply into a tool or into
  its neighbouring ply as a fraction of the ply thickness (ply–ply: of the mean thickness of
  the two), i.e. the penalty is too soft for the pressure.

All checks are collective (every rank raises the same error).
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from fenicsx_drape.errors import SolverError


def _error(msg):
    return SolverError(msg)


def check_kinetic_ratio(solver, e: dict) -> None:
    """K/U above ``solver.max_kinetic_ratio`` after the first 10 % of the run, once the plies
    deform: an internal energy at round-off level (U ≤ 1e-12 K, a ply still moving rigidly, e.g.
    falling onto a tool) has no ratio to speak of."""
    limit = getattr(solver.spec, "max_kinetic_ratio", 0.0)
    if (limit <= 0.0 or solver.step < 0.1 * solver.dt_info["steps"]
            or e["internal"] <= 1e-12 * e["kinetic"]):
        return
    ratio = e["kinetic"] / e["internal"]
    if ratio <= limit:
        return
    k = [0.5 * float(np.dot(st.ply.mass[:st.n3], st.v[:st.n3] ** 2)) for st in solver.plies]
    k = solver.comm.allreduce(np.array(k), op=MPI.SUM)
    ply = solver.plies[int(np.argmax(k))].ply.name
    raise _error(f"kinetic/internal energy ratio K/U = {ratio:.3g} at step {solver.step} "
                 f"(t = {solver.time:.6g} s) exceeds solver.max_kinetic_ratio = {limit:g} "
                 f"(largest kinetic energy in ply '{ply}'): inertia dominates the run; lengthen "
                 f"solver.end_time (slower tools or loads) or add solver.damping")


def check_penetration(solver) -> None:
    """Penetration / ply thickness above ``contact.max_penetration`` (last contact evaluation)."""
    c = solver.contact
    limit = getattr(c.spec, "max_penetration", 0.0) if c is not None else 0.0
    if limit <= 0.0:
        return
    worst = (0.0, 0.0, "")
    for tool, k, tc in c.tool_pairs:
        pen = float(tc.stats[1])
        frac = pen / (2.0 * tc.offset)
        if frac > worst[0]:
            worst = (frac, pen, f"ply '{solver.plies[k].ply.name}' into tool '{tool.name}'")
    for pair in c.pairs:
        pen = float(pair.stats[1])
        frac = pen / pair.offset
        if frac > worst[0]:
            worst = (frac, pen, f"ply '{solver.plies[pair.a].ply.name}' into ply "
                                f"'{solver.plies[pair.b].ply.name}'")
    frac, pen, where = max(solver.comm.allgather(worst), key=lambda w: w[0])
    if frac > limit:
        raise _error(f"contact penetration {pen:.3g} mm = {frac:.3g} of the ply thickness, "
                     f"{where}, at step {solver.step} (t = {solver.time:.6g} s) exceeds "
                     f"contact.max_penetration = {limit:g}: the penalty is too soft for the "
                     f"pressure; raise contact.alpha_tool / alpha_ply or slow the tools down")


def check_monitors(solver, e: dict) -> None:
    """Every monitor of this module, at a history sample with its energies ``e``."""
    check_kinetic_ratio(solver, e)
    check_penetration(solver)
