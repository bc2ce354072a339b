"""Run-health checks, at every history sample; a breach raises :class:`errors.SolverError`
(exit 3) naming the quantity, the step and the ply or tool (or the place):

- :func:`check_health`: non-finite positions or resultants, a collapsed element, a yarn
  strained beyond ``solver.max_fibre_strain``;
- :func:`check_energy`: the energy balance off by more than ``solver.max_energy_error``;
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

from fenicsx_drape import compat
from fenicsx_drape.errors import SolverError
from fenicsx_drape.physics.material import in_plane_stability_margin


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


def check_health(solver) -> None:
    """Stop the run when it can no longer be trusted: non-finite positions or resultants,
    a collapsed element (area ratio J below ``solver.min_area_ratio``) or a yarn stretched or
    compressed beyond ``solver.max_fibre_strain``. The message names the quantity, the
    step, the ply and the place (reference coordinates of the worst cell)."""
    spec = solver.spec
    worst = None                     # (kind, value, ply, x, y) of the first breach here
    for st in solver.plies:
        p = st.ply
        finite = np.all(np.isfinite(p.x[:st.n3])) and np.all(np.isfinite(st.S))
        if st.bending:
            finite = finite and np.all(np.isfinite(st.M))
        if not finite:
            worst = ("non-finite positions or stresses", float("nan"), p.name, None)
            break
        if st.F_prev.shape[0] == 0:
            continue
        # C = FᵀF, J = √det C, the yarn stretches λ_α = √(a_α·C a_α) (written out: einsum
        # and the strided sums took 1.3 and 0.5 ms a sample on a 7200-point ply)
        F = st.F_prev
        C00 = F[:, 0, 0] ** 2 + F[:, 1, 0] ** 2 + F[:, 2, 0] ** 2
        C11 = F[:, 0, 1] ** 2 + F[:, 1, 1] ** 2 + F[:, 2, 1] ** 2
        C01 = F[:, 0, 0] * F[:, 0, 1] + F[:, 1, 0] * F[:, 1, 1] + F[:, 2, 0] * F[:, 2, 1]
        J = np.sqrt(np.maximum(C00 * C11 - C01 ** 2, 0.0))
        strain = np.maximum(*(np.abs(np.sqrt(a[0] * a[0] * C00 + 2.0 * a[0] * a[1] * C01
                                             + a[1] * a[1] * C11) - 1.0)
                              for a in (p.a1, p.a2)))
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
    found = solver.comm.allgather(None if worst is None else
                                (worst[0], worst[2], cell_centre(solver, worst[2], worst[3])))
    for f in found:
        if f is not None:
            what, ply, where = f
            at = f" near X = ({where[0]:.1f}, {where[1]:.1f}) mm" if where is not None else ""
            raise SolverError(f"the run diverged at step {solver.step} (t = {solver.time:.6g} s): "
                              f"{what} in ply '{ply}'{at}; reduce solver.time_step_safety "
                              f"or check the scene")


def cell_centre(solver, ply_name, cell):
    """Reference centroid of a local cell of a ply (for messages)."""
    if cell is None:
        return None
    for st in solver.plies:
        if st.ply.name == ply_name:
            nodes = compat.geometry_cell_nodes(st.ply.msh)[cell]
            return st.ply.msh.geometry.x[nodes, :2].mean(axis=0).tolist()
    return None


def check_energy(solver, e: dict) -> None:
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
    solver.energy_scale = max(solver.energy_scale, scale, solver.energy_floor)
    if solver.step < 0.1 * solver.dt_info["steps"] or solver.energy_scale <= 0.0:
        return
    error = e["balance_error"] * scale / solver.energy_scale
    if abs(error) > solver.spec.max_energy_error:
        raise SolverError(f"energy balance error {100 * error:.2f} % at step {solver.step} "
                          f"(t = {solver.time:.6g} s) exceeds solver.max_energy_error = "
                          f"{100 * solver.spec.max_energy_error:g} %: the run is not to be trusted")

# checkpoint/restart (checkpoint.py) ------------------------------------------------------


def in_plane_stability_report(solver) -> str:
    """A sentence for the divergence messages when some yarn is compressed beyond the
    in-plane stability limit (margin C12(|γ|) + N_yarn < 0, material.in_plane_stability_margin):
    where the margin is least (ply, place, the yarn's N, C12 there) and on how many points
    of that ply it is negative; "" when every point is within the limit."""
    worst, counts = None, {}
    for st in solver.plies:
        m = in_plane_stability_margin(st.state, st.gamma, st.ply.law)
        counts[st.ply.name] = (int(np.count_nonzero(m < 0.0)), int(m.size))
        if m.size == 0:
            continue
        k = int(np.argmin(m))
        if worst is None or m[k] < worst[0]:
            yarn = "warp" if st.state[k, 0] <= st.state[k, 4] else "weft"
            worst = (float(m[k]), st.ply.name, k // st.ply.dNdX.shape[1], yarn,
                     float(min(st.state[k, 0], st.state[k, 4])), float(np.degrees(abs(st.gamma[k]))))
    found = [f for f in solver.comm.allgather(None if worst is None else
                                            worst + (cell_centre(solver, worst[1], worst[2]),))
             if f is not None]
    totals = {}
    for c in solver.comm.allgather(counts):
        for name, (neg, n) in c.items():
            a, b = totals.get(name, (0, 0))
            totals[name] = (a + neg, b + n)
    if not found:
        return ""
    margin, ply, _, yarn, N, gamma, where = min(found, key=lambda f: f[0])
    if margin >= 0.0:
        return ""
    neg, n = totals[ply]
    law = next(st.ply.law for st in solver.plies if st.ply.name == ply)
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
            f"{100.0 * neg / max(n, 1):.1f} % of the ply's points): {cure} (docs/verification.md, "
            f"Wrinkles)")
