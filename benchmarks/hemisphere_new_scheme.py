"""The forming demos on the implicit yarn tension and the kinematic contact, against the
unscaled model.

The hemisphere demos have run on P2 10 mm lattices with the yarn tension scaled down
(``solver.tension_stiffness_scaling`` 0.01 for one ply, 0.03 for four, so that the tension wave
does not set the step) and penalty contact. The new scheme keeps the seed's C11 = C22 = 10⁴
N/mm: P1 on the same nodes (5 mm), ``solver.yarn_tension = "implicit"`` (docs/
implicit-tension.md) and ``[contact] method = "kinematic"`` (docs/method.md §7), so that the
step is set by the shear, the bending and nothing of the contact. Each run is scored at the 22
meridian points of benchmarks/hemisphere_pareto.py (its MeanProbe, ``probe_points()``: r = 0,
10, …, 100 mm on the 0° and 45° meridians of the reference plane) against the stored unscaled
explicit runs of benchmarks/hemisphere_reference.py (benchmarks/reference/
hemisphere_1ply_unscaled_<P1|P2>.json: the same scene at C11 unscaled, P1 5 mm and P2 10 mm).

Cases (``--cases``; each stored in ``<output>/hemisphere_new_scheme_<case>.json`` and reused
while its overrides and the scene files are unchanged, ``--fresh`` reruns):

- ``1ply_old``: demos/hemisphere_1ply.toml as it ran before (P2 10 mm, tension scaling 0.01,
  explicit tension, penalty contact), given by explicit overrides;
- ``1ply_new``: P1 5 mm, tension unscaled, implicit tension, kinematic contact;
- ``1ply_new_safety_<s>``: the same at time-step safety s (0.45 and 1.0; the scene's is 0.9,
  and the safety cannot exceed 1: the upward sensitivity is 1.0/0.9);
- ``1ply_new_tol_<t>``: the same at yarn-tension tolerance t (1e-6; the default was 1e-8 when the stored cases ran, it is 1e-7 now);
- ``1ply_new_friction_<mu>``: tool friction 0.1 and 0.3 (the scene's 0.2), the contact's only
  parameter besides the method;
- ``1ply_implicit_scene``: demos/hemisphere_1ply_implicit.toml as shipped (the new scheme at
  time-step safety 0.45 and yarn-tension tolerance 1e-6);
- ``4ply_old``: demos/hemisphere_penalty.toml, the former demo (P2 10 mm, tension scaling 0.03,
  penalty); every 4-ply case is that scene with its overrides;
- ``4ply_new``: P1 5 mm, unscaled, implicit, kinematic (ply–ply too);
- ``4ply_unscaled``: the 4-ply reference, the plain explicit scheme on 4ply_new's meshes with
  C11 unscaled (explicit tension, penalty contact at the scene's factors and step safety);
  not among the default cases (about an hour here): ``--cases 4ply_unscaled``;
- ``4ply_new_10mm``: the new scheme on P1 10 mm lattices (a quarter of the cells, a quarter
  of the steps: the bending step grows as h²);
- ``4ply_unscaled_10mm``: the 4-ply reference on those 10 mm lattices (about 10 min here);
- ``4ply_p1_scaled_10mm``: the plain explicit scheme there with the scene's C11 × 0.03 and
  penalty contact (the old demo's scheme on P1);
- ``4ply_new_10mm_inplane_<setting>_<value>``: the demo's scheme with the step safety halved
  and the kinematic contact's most sweeps a step and Verlet skin halved and doubled, and its
  support fraction raised to 0.75 and 0.9 (the ``sensitivity`` of the summary: how far the
  cap's shear moves);
- ``<each of the three 10 mm cases>_inplane``: the same with in-plane yarn bending
  D_g = 10 N·mm (:data:`IN_PLANE`): without it a yarn compressed beyond C12/C11 ≈ 1e-5 has no
  in-plane stability at the real C11, and the reference's margin is negative at most probes.

The 4-ply rows are scored against each reference of :data:`REFERENCES_4PLY` that is stored and
whose energy balance is within :data:`REFERENCE_BALANCE` (``4ply_vs_unscaled``, per reference:
the largest |γ − γ_ref| over the 22 points of every ply, the cap's, r ≤ 40 mm, the RMS, and
whether the row ran on the reference's mesh); a reference scores only the rows of its own
model (with or without in-plane bending). A rejected reference is named with its balance in
``4ply_references_rejected``. The 5 mm run stored on 2026-12-25 is rejected (−47.8 %): the
penalty ply–ply contact kept a slave's triangle while the slave projected inside it, so the
gap jumped at every change of facet over a valley of the lower ply, energy without work (fixed
since; the 10 mm references close to 0.02 %). Each ply's shear range (the least and largest γ
of its cells' quadrature points at the end) is recorded. Every row has steps, the step and what limits it, wall time,
energies and balance, K/U, the penetration, the implicit tension's sweep counts.

Writes ``hemisphere_new_scheme.json`` and ``.png`` (``--quick``: ``*_quick.*``; into
benchmarks/results, ``--quick`` into a temporary directory unless ``--output``): the probe shear
of old scheme / new scheme / unscaled references along both meridians, and the wall times.
``--quick``: P1 15 mm / P2 30 mm over a 30 mm stroke of the 1-ply scene, the 4-ply one at P1
15 mm over a 10 mm stroke; a smoke run of every code path, not the physics. ``--summary``: no
runs, the stored cases only. Serial (``mpirun -n N`` runs every case on N ranks).
"""

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import hemisphere_pareto  # noqa: E402

from fenicsx_drape.errors import SolverError  # noqa: E402
from fenicsx_drape.output import checkpoint  # noqa: E402
from fenicsx_drape.run import prepare  # noqa: E402
from fenicsx_drape.scene import load_scene  # noqa: E402

SCENE_1PLY = ROOT / "demos" / "hemisphere_1ply.toml"
SCENE_4PLY = ROOT / "demos" / "hemisphere_penalty.toml"   # the cases override it
SCENE_1PLY_IMPLICIT = ROOT / "demos" / "hemisphere_1ply_implicit.toml"
OUT = ROOT / "benchmarks" / "results"
REFERENCE_DIR = ROOT / "benchmarks" / "reference"
N_PLIES = {"1ply": 1, "4ply": 4, "1ply_implicit": 1}

#: the schemes, as scene overrides of every ply (``{k}``: the ply index)
OLD_1PLY = {"ply.{k}.mesh.size": "10.0", "ply.{k}.mesh.degree": "2",
            "solver.tension_stiffness_scaling": "0.01", "solver.yarn_tension": '"explicit"',
            "contact.method": '"penalty"'}
OLD_4PLY = dict(OLD_1PLY, **{"solver.tension_stiffness_scaling": "0.03"})
NEW = {"ply.{k}.mesh.size": "5.0", "ply.{k}.mesh.degree": "1",
       "solver.tension_stiffness_scaling": "1.0", "solver.yarn_tension": '"implicit"',
       "contact.method": '"kinematic"'}
#: the ±45° plies of the 4-ply stack on the P1 lattice at 5.05 mm: 84 diamond steps per side
#: (an even number), the P2 10 mm demo's nodes. At 5.0 mm (85 steps) the two odd corners were
#: quarter pieces with one yarn edge, which the implicit tension held by nothing (the run
#: stopped at t = 0.061 s on a fibre strain of 0.2); the lattice now drops those pieces
#: (model/plies.py), and 5.0 mm runs too, but the stored cases keep their meshes
NEW_4PLY = dict(NEW, **{"ply.{k}.mesh.size": ("5.0", "5.05", "5.0", "5.05")})
#: the 4-ply reference: the plain explicit scheme on the new scheme's P1 meshes at the seed's
#: C11 (tension explicit and unscaled, penalty contact) with the scene's contact factors and
#: step safety (α_tool 0.5, α_ply 0.35 at s = 0.7; at Δt ≈ 1 µs the penalty is ~10 times
#: stiffer than in the scaled demo). At the default factors and s = 0.9 the energy balance
#: drifted to −10 % by t = 0.16 s (measured 2026-12-25); the energy check is left to the row
#: (max_energy_error 100 %) so that the run ends and its balance is recorded, not trusted blindly
UNSCALED_4PLY = dict(NEW_4PLY, **{"solver.yarn_tension": '"explicit"',
                                  "contact.method": '"penalty"',
                                  "solver.max_energy_error": "1.0"})
#: the largest |energy balance error| of a run that may serve as the reference (the new scheme's
#: own target)
REFERENCE_BALANCE = 0.01
COMMON = {"output.frames": "0", "solver.progress_interval": "0.0"}

CASES = {
    "1ply_old": ("1ply", OLD_1PLY),
    "1ply_new": ("1ply", NEW),
    "1ply_new_safety_0.45": ("1ply", dict(NEW, **{"solver.time_step_safety": "0.45"})),
    "1ply_new_safety_1": ("1ply", dict(NEW, **{"solver.time_step_safety": "1.0"})),
    "1ply_new_tol_1e-6": ("1ply", dict(NEW, **{"solver.yarn_tension_tolerance": "1e-6"})),
    "1ply_new_friction_0.1": ("1ply", dict(NEW, **{"tooling.tool_friction": "0.1"})),
    "1ply_new_friction_0.3": ("1ply", dict(NEW, **{"tooling.tool_friction": "0.3"})),
    "1ply_implicit_scene": ("1ply_implicit", {}),
    "4ply_old": ("4ply", OLD_4PLY),
    "4ply_new": ("4ply", NEW_4PLY),
    "4ply_unscaled": ("4ply", UNSCALED_4PLY),
    "4ply_new_10mm": ("4ply", dict(NEW, **{"ply.{k}.mesh.size": "10.0"})),
    "4ply_unscaled_10mm": ("4ply", dict(UNSCALED_4PLY, **{"ply.{k}.mesh.size": "10.0"})),
    "4ply_p1_scaled_10mm": ("4ply", {"ply.{k}.mesh.size": "10.0", "ply.{k}.mesh.degree": "1",
                                     "solver.yarn_tension": '"explicit"',
                                     "contact.method": '"penalty"'}),
}
#: the 10 mm cases again with in-plane yarn bending D_g = 10 N·mm (docs/method.md §4c): at the
#: real C11 a yarn compressed beyond C12/C11 ≈ 1e-5 has no in-plane stability without it, and
#: the unscaled reference's margin C12 + min N is negative at 69 of its 88 probe points
IN_PLANE = {"material.G1151.in_plane_bending": "10.0"}
for _case in ("4ply_new_10mm", "4ply_unscaled_10mm", "4ply_p1_scaled_10mm"):
    CASES[_case + "_inplane"] = ("4ply", dict(CASES[_case][1], **IN_PLANE))
#: the sensitivity of both to their numerical settings: the new scheme at half the step
#: safety, the reference with half the contact penalties
CASES["4ply_new_10mm_inplane_safety_0.35"] = (
    "4ply", dict(CASES["4ply_new_10mm_inplane"][1], **{"solver.time_step_safety": "0.35"}))
#: and to the kinematic contact's own settings, halved and doubled: the most sweeps a step
#: (60 by default) and the Verlet skin (the 4-ply scene's 0.25 mm)
#: and the weight of supported nodes under a slave for it to count as supported (½ by default)
for _key, _values in (("contact.max_sweeps", ("30", "120")), ("contact.skin", ("0.125", "0.5")),
                      ("contact.support_fraction", ("0.75", "0.9"))):
    for _value in _values:
        CASES[f"4ply_new_10mm_inplane_{_key.split('.')[1]}_{_value}"] = (
            "4ply", dict(CASES["4ply_new_10mm_inplane"][1], **{_key: _value}))
CASES["4ply_unscaled_10mm_inplane_half_penalty"] = (
    "4ply", dict(CASES["4ply_unscaled_10mm_inplane"][1],
                 **{"contact.alpha_tool": "0.25", "contact.alpha_ply": "0.175"}))
#: the 4-ply references, per lattice size (mm): the unscaled explicit runs on those meshes
REFERENCES_4PLY = {"4ply_unscaled": 5.0, "4ply_unscaled_10mm": 10.0,
                   "4ply_unscaled_10mm_inplane": 10.0}
DEFAULT_CASES = ("1ply_old", "1ply_new", "1ply_new_safety_0.45", "1ply_new_safety_1",
                 "1ply_new_tol_1e-6", "1ply_new_friction_0.1", "1ply_new_friction_0.3",
                 "1ply_implicit_scene", "4ply_old", "4ply_new",
                 # the demo's scheme and its reference on the demo's 10 mm lattices (≈ 15 min)
                 "4ply_unscaled_10mm_inplane", "4ply_new_10mm_inplane",
                 "4ply_p1_scaled_10mm_inplane",
                 # the demo's scheme with its settings varied (≈ 8 min)
                 "4ply_new_10mm_inplane_safety_0.35", "4ply_new_10mm_inplane_max_sweeps_30",
                 "4ply_new_10mm_inplane_max_sweeps_120", "4ply_new_10mm_inplane_skin_0.125",
                 "4ply_new_10mm_inplane_skin_0.5", "4ply_new_10mm_inplane_support_fraction_0.75",
                 "4ply_new_10mm_inplane_support_fraction_0.9")
QUICK_CASES = ("1ply_old", "1ply_new", "4ply_new")
#: --quick: coarser lattices, shorter strokes (a smoke run)
QUICK = {"1ply": {"10.0": "30.0", "5.0": "15.0", "stroke": 30.0},
         "1ply_implicit": {"stroke": 30.0},
         "4ply": {"10.0": "30.0", "5.0": "15.0", "5.05": "15.15", "stroke": 10.0}}


def scene_path(kind: str) -> Path:
    return {"1ply": SCENE_1PLY, "4ply": SCENE_4PLY, "1ply_implicit": SCENE_1PLY_IMPLICIT}[kind]


def overrides(case: str, quick: bool = False) -> list:
    """The ``key=value`` scene overrides of a case (every ply's mesh keys expanded)."""
    kind, spec = CASES[case]
    out = []
    for key, value in {**spec, **COMMON}.items():
        n = N_PLIES[kind] if "{k}" in key else 1
        values = list(value[:n]) if isinstance(value, tuple) else [value] * n
        if quick and key.startswith("ply.") and key.endswith(".size"):
            values = [QUICK[kind][v] for v in values]
        out += [f"{key.format(k=k)}={v}" for k, v in enumerate(values)]
    if quick:
        stroke = QUICK[kind]["stroke"]
        end = load_scene(scene_path(kind)).solver.end_time * stroke / 75.0
        out += [f"tooling.punch_stroke={stroke}", f"solver.end_time={end:.6g}"]
    return out


def shear_range(state, comm) -> list:
    """The least and largest shear angle (deg) of a ply's quadrature points."""
    g = np.degrees(state.gamma)
    lo = comm.allreduce(float(g.min()) if g.size else math.inf, op=MPI.MIN)
    hi = comm.allreduce(float(g.max()) if g.size else -math.inf, op=MPI.MAX)
    return [lo, hi]


def run_case(case: str, quick: bool = False, comm=MPI.COMM_WORLD, progress: float = 0.0) -> dict:
    """One case on ``comm``: its row (probes at the 22 meridian points of every ply, steps,
    step, wall time, energies, contact and tension summaries); ``progress``: seconds between
    progress lines (0: none). Rank-collective."""
    kind, _ = CASES[case]
    return run_scene(case, scene_path(kind), overrides(case, quick), comm, progress)


def run_scene(case: str, path: Path, over: list, comm=MPI.COMM_WORLD,
              progress: float = 0.0) -> dict:
    """The row of :func:`run_case` for the scene file ``path`` with the ``key=value``
    overrides ``over``, named ``case``. Rank-collective."""
    scene = load_scene(path, over)
    row = {"case": case, "scene": str(Path(path).resolve().relative_to(ROOT)), "overrides": over,
           "ranks": comm.size, "time_step_safety": scene.solver.time_step_safety,
           "yarn_tension": scene.solver.yarn_tension,
           "contact_method": scene.contact.method,
           "tension_stiffness_scaling": scene.solver.tension_stiffness_scaling,
           "mesh_size_mm": scene.plies[0].mesh.size, "degree": scene.plies[0].mesh.degree,
           "git_commit_at_start": hemisphere_pareto.machine()["git_commit"]}
    t0 = time.perf_counter()
    solver = prepare(scene, comm=comm, log=lambda *a, **k: None)
    row["setup_time_s"] = time.perf_counter() - t0
    if progress > 0.0:
        solver.spec = dataclasses.replace(solver.spec, progress_interval=progress)
        solver.log = print if comm.rank == 0 else (lambda *a, **k: None)
    row["cells"] = int(comm.allreduce(sum(st.ply.cell_dofs.shape[0] for st in solver.plies)))
    pts = hemisphere_pareto.probe_points()
    probes = {}
    for st in solver.plies:
        for n, (_, _, xy) in pts.items():
            name = n if len(solver.plies) == 1 else f"{st.ply.name}:{n}"
            probes[name] = hemisphere_pareto.MeanProbe(name, st, xy, comm)
    solver.probes = probes
    try:
        r = solver.run()
    except SolverError as exc:
        row.update({"failed": str(exc).splitlines()[0],
                    "wall_time_s": time.perf_counter() - t0 - row["setup_time_s"],
                    "steps": int(getattr(solver, "step", 0))})
        return row
    c = r.contact or {}
    info = r.time_step_info
    row.update({
        "steps": r.steps, "time_step_s": r.time_step, "wall_time_s": r.wall_time,
        "critical_s": info.get("critical"), "limited_by": info.get("limited_by"),
        "time_step_changes": [{k: ch.get(k) for k in ("step", "time", "time_step", "limited_by")}
                              for ch in info.get("changes", [])],
        "explicit_tension_critical_s": (info.get("yarn_tension") or {}).get("explicit_critical"),
        "yarn_tension": {k: v for k, v in (info.get("yarn_tension") or {}).items()
                         if isinstance(v, dict)},
        "energies": r.energies, "energy_balance_error": r.energies["balance_error"],
        "kinetic_internal_ratio_max": c.get("kinetic_internal_ratio_max"),
        "max_penetration_mm": c.get("max_penetration"),
        "max_penetration_tool_mm": c.get("max_penetration_tool"),
        "max_penetration_ply_mm": c.get("max_penetration_ply"),
        "friction_dissipation": c.get("friction_dissipation"),
        "tool_max_force_z_N": {n: t["max_force_z"] for n, t in (c.get("tools") or {}).items()},
        "performance": r.performance,
        "shear_range_deg": {st.ply.name: shear_range(st, comm) for st in solver.plies},
        "shear_deg": {n: r.probes[n]["shear_angle_deg"] for n in probes},
        "margin_min": {n: min(h["in_plane_stability_margin"] for h in solver.history["probes"][n])
                       for n in probes}})
    return row


def scene_hash(scene_file: Path, over: list) -> str:
    """SHA-256 of a scene as run (its keys after the overrides: a comment or a key the
    overrides set anyway changes nothing)."""
    return checkpoint.scene_hash(load_scene(scene_file, over))


def store_row(path: Path, scene_file: Path, over: list, row: dict) -> None:
    """A run's row into ``path`` with the hash of its scene as run and the machine."""
    path.write_text(json.dumps({"scene_sha256": scene_hash(scene_file, over),
                                "machine": hemisphere_pareto.machine(), "row": row},
                               indent=1, default=float))


def stored_row(path: Path, scene_file: Path, over: list):
    """The row :func:`store_row` wrote into ``path`` when its overrides and its scene as run
    are those of now; else None."""
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except ValueError:
        return None
    if (data.get("scene_sha256") != scene_hash(scene_file, over)
            or data["row"]["overrides"] != over):
        return None
    return data["row"]


def case_path(out_dir: Path, case: str) -> Path:
    return out_dir / f"hemisphere_new_scheme_{case}.json"


def stored_case(out_dir: Path, case: str, quick: bool):
    """The stored row of a case when its overrides and the scenes are those of now."""
    return stored_row(case_path(out_dir, case), scene_path(CASES[case][0]),
                      overrides(case, quick))


def references(quick: bool) -> dict:
    """The stored unscaled runs (benchmarks/hemisphere_reference.py) present: elem → row."""
    if quick:
        return {}
    out = {}
    for elem in ("P1", "P2"):
        path = REFERENCE_DIR / f"hemisphere_1ply_unscaled_{elem}.json"
        if path.exists():
            data = json.loads(path.read_text())
            out[elem] = dict(data["row"], commit=(data.get("git") or {}).get("commit"),
                             date_utc=(data.get("machine") or {}).get("date_utc"))
    return out


def score(row: dict, ref: dict) -> dict:
    """|γ − γ_ref| at the 22 points (hemisphere_pareto.errors: max, RMS, per meridian, and
    the max over the points stable in the reference) and the cap's (r ≤ 40 mm) largest."""
    e = hemisphere_pareto.errors(row, ref)
    pts = hemisphere_pareto.probe_points()
    e["difference_deg"] = {n: row["shear_deg"][n] - ref["shear_deg"][n] for n in pts}
    e["cap_error_max_deg"] = max(abs(e["difference_deg"][n]) for n, (_, r, _) in pts.items()
                                 if r <= 40.0)
    return e


def ply_rows(row: dict, ply: str) -> dict:
    """The 22 points of one ply of a 4-ply row in a 1-ply row's naming."""
    return {"shear_deg": {n.split(":", 1)[1]: v for n, v in row["shear_deg"].items()
                          if n.startswith(ply + ":")},
            "margin_min": {n.split(":", 1)[1]: v for n, v in row["margin_min"].items()
                           if n.startswith(ply + ":")}}


def sensitivity(rows: dict) -> dict:
    """The largest change of the cap's shear (r ≤ 40 mm) and of all the points (22 per ply)
    from 1ply_new in each of its varied cases, and from 4ply_new_10mm_inplane in each of
    its."""
    pts = hemisphere_pareto.probe_points()
    out = {}
    for base_case in ("1ply_new", "4ply_new_10mm_inplane"):
        base = rows.get(base_case)
        if not base or "failed" in base:
            continue
        for case, row in rows.items():
            if not case.startswith(base_case + "_") or "failed" in row:
                continue
            d = {n: row["shear_deg"][n] - base["shear_deg"][n] for n in base["shear_deg"]}
            cap = [abs(v) for n, v in d.items() if pts[n.split(":")[-1]][1] <= 40.0]
            out[case] = {"cap_change_max_deg": max(cap),
                         "change_max_deg": max(abs(v) for v in d.values()),
                         "steps": row["steps"], "wall_time_s": row["wall_time_s"]}
    return out


def summarise(rows: dict, refs: dict, quick: bool) -> dict:
    out = {"quick": quick, "machine": hemisphere_pareto.machine(),
           "references": {e: {k: r.get(k) for k in ("mesh_size_mm", "degree", "steps",
                                                     "wall_time_s", "commit", "date_utc")}
                          for e, r in refs.items()},
           "rows": rows, "scores": {}, "sensitivity": sensitivity(rows)}
    for case, row in rows.items():
        if "failed" in row or not case.startswith("1ply"):
            continue
        out["scores"][case] = {f"vs_unscaled_{e}": score(row, ref) for e, ref in refs.items()}
    old, new = rows.get("4ply_old"), rows.get("4ply_new")
    if old and new and "failed" not in old and "failed" not in new:
        out["4ply_new_vs_old"] = {
            ply: hemisphere_pareto.errors(ply_rows(new, ply), ply_rows(old, ply))
            for ply in new["shear_range_deg"]}
    for name, size in REFERENCES_4PLY.items():
        ref = rows.get(name)
        if not ref or "failed" in ref:
            continue
        if abs(ref["energy_balance_error"]) > REFERENCE_BALANCE:
            out.setdefault("4ply_references_rejected", {})[name] = (
                f"energy balance {100 * ref['energy_balance_error']:.1f} % (more than "
                f"{100 * REFERENCE_BALANCE:g} %): not a reference; no 4-ply row is scored "
                f"against it")
            continue
        scored = out.setdefault("4ply_vs_unscaled", {}).setdefault(name, {})
        for case, row in rows.items():
            if (case in REFERENCES_4PLY or not case.startswith("4ply") or "failed" in row
                    or ("_inplane" in case) != ("_inplane" in name)):
                continue                        # the same model only (in-plane bending or not)
            per_ply = {ply: score(ply_rows(row, ply), ply_rows(ref, ply))
                       for ply in ref["shear_range_deg"]}
            scored[case] = {
                "same_mesh": abs(row["mesh_size_mm"] - size) < 0.1,
                "shear_error_max_deg": max(e["shear_error_max_deg"] for e in per_ply.values()),
                "cap_error_max_deg": max(e["cap_error_max_deg"] for e in per_ply.values()),
                "shear_error_rms_deg": float(np.sqrt(np.mean(
                    [e["shear_error_rms_deg"] ** 2 for e in per_ply.values()]))),
                "wall_time_s": row["wall_time_s"], "ranks": row["ranks"], "plies": per_ply}
    return out


def scheme(row: dict) -> str:
    """The row's yarn tension scheme (its "yarn_tension" entry is the implicit tension's summary,
    empty with the explicit one)."""
    return "implicit" if row.get("yarn_tension") else "explicit"


def plot(summary: dict, refs: dict, path: Path, quick: bool) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = hemisphere_pareto.probe_points()
    rows = summary["rows"]
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    curves = [(f"unscaled {e} {r['mesh_size_mm']:g} mm (explicit tension, penalty)", r, style)
              for (e, r), style in zip(refs.items(), ("k-", "k--"))]
    for case, style in (("1ply_old", "s-"), ("1ply_new", "o-"), ("1ply_implicit_scene", "^:")):
        r = rows.get(case)
        if r and "failed" not in r:
            curves.append((f"{case}: P{r['degree']} {r['mesh_size_mm']:g} mm, C11 × "
                           f"{r['tension_stiffness_scaling']:g}, {scheme(r)} tension, "
                           f"{r['contact_method']}, safety {r['time_step_safety']:g}", r, style))
    for ax, ang in zip(axes[0], hemisphere_pareto.MERIDIANS):
        names = [n for n, (a, _, _) in pts.items() if a == ang]
        radius = [pts[n][1] for n in names]
        for lab, r, style in curves:
            ax.plot(radius, [r["shear_deg"][n] for n in names], style, ms=4, label=lab)
        ax.set_title(f"1 ply, {ang:g}° meridian", fontsize=10)
        ax.set_xlabel("reference-plane radius r [mm]")
        ax.set_ylabel("shear angle γ at the end [°]")
        ax.grid(alpha=0.3)
    axes[0][1].legend(fontsize=7)
    ax = axes[1][0]
    ref = refs.get("P1")
    if ref:
        for case, r in rows.items():
            if "failed" in r or not case.startswith("1ply"):
                continue
            names = [n for n, (a, _, _) in pts.items() if a == 45.0]
            ax.plot([pts[n][1] for n in names],
                    [abs(r["shear_deg"][n] - ref["shear_deg"][n]) for n in names], "o-", ms=3,
                    label=case)
        ax.axhline(0.3, color="r", lw=0.8)
        ax.set_yscale("log")
        ax.legend(fontsize=7)
    ax.set_title("45° meridian: |γ − γ of the unscaled P1 reference| (red: 0.3°)", fontsize=10)
    ax.set_xlabel("reference-plane radius r [mm]")
    ax.set_ylabel("[°]")
    ax.grid(alpha=0.3)
    ax = axes[1][1]
    bars = [(f"{c} ({r['ranks']} rank{'s' if r['ranks'] > 1 else ''})", r["wall_time_s"])
            for c, r in rows.items() if "failed" not in r]
    bars += [(f"unscaled {e} (1 rank)", r["wall_time_s"]) for e, r in refs.items()]
    ax.barh([b for b, _ in bars], [w for _, w in bars],
            color=["tab:blue"] * (len(bars) - len(refs)) + ["0.5"] * len(refs))
    ax.set_xscale("log")
    ax.set_xlabel("solver wall time [s]")
    ax.tick_params(axis="y", labelsize=7)
    ax.grid(alpha=0.3, axis="x")
    fig.suptitle("Hemisphere: the new scheme (P1, implicit tension, kinematic contact) against "
                 "the old demo and the unscaled model" + (" — quick smoke run" if quick else ""),
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def log_row(row: dict) -> None:
    if "failed" in row:
        print(f"{row['case']}: FAILED after {row['steps']} steps, {row['wall_time_s']:.0f} s: "
              f"{row['failed']}", flush=True)
        return
    ku = row["kinetic_internal_ratio_max"]
    print(f"{row['case']}: {row['cells']} cells, {row['steps']} steps of {row['time_step_s']:.3g} s "
          f"(limited by {row['limited_by']}), {row['wall_time_s']:.1f} s, energy balance "
          f"{100 * row['energy_balance_error']:.3f} %, K/U "
          + (f"{100 * ku:.2f} %" if ku is not None else "n/a")
          + f", penetration {row['max_penetration_mm']:.3g} mm", flush=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="coarse, short runs (a smoke run)")
    p.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                    "--quick: a temporary one)")
    p.add_argument("--cases", nargs="+", choices=tuple(CASES), help="which cases to run")
    p.add_argument("--fresh", action="store_true", help="rerun the stored cases")
    p.add_argument("--summary", action="store_true", help="no runs: the stored cases only")
    p.add_argument("--progress", type=float, default=0.0,
                   help="seconds of wall time between progress lines (0: none)")
    args = p.parse_args(argv)
    comm = MPI.COMM_WORLD
    out_dir = (Path(args.output) if args.output else
               Path(tempfile.mkdtemp(prefix="hemisphere_new_scheme_")) if args.quick else OUT)
    if comm.rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
    cases = args.cases or (QUICK_CASES if args.quick else DEFAULT_CASES)
    rows = {}
    for case in cases:
        row = None if args.fresh else stored_case(out_dir, case, args.quick)
        if row is None and not args.summary:
            row = run_case(case, args.quick, comm, args.progress)
            if comm.rank == 0:
                store_row(case_path(out_dir, case), scene_path(CASES[case][0]),
                          overrides(case, args.quick), row)
        if row is not None:
            rows[case] = row
            if comm.rank == 0:
                log_row(row)
    if comm.rank != 0:
        return
    for case in CASES:                          # every stored case into the summary
        if case not in rows:
            row = stored_case(out_dir, case, args.quick)
            if row is not None:
                rows[case] = row
    refs = references(args.quick)
    summary = summarise(rows, refs, args.quick)
    suffix = "_quick" if args.quick else ""
    (out_dir / f"hemisphere_new_scheme{suffix}.json").write_text(
        json.dumps(summary, indent=1, default=float))
    plot(summary, refs, out_dir / f"hemisphere_new_scheme{suffix}.png", args.quick)
    for case, s in summary["scores"].items():
        for key, e in s.items():
            print(f"{case} {key}: max {e['shear_error_max_deg']:.2f}° (cap r ≤ 40 mm "
                  f"{e['cap_error_max_deg']:.2f}°), RMS {e['shear_error_rms_deg']:.2f}°",
                  flush=True)
    for name, why in summary.get("4ply_references_rejected", {}).items():
        print(f"{name}: {why}", flush=True)
    for name, scored in summary.get("4ply_vs_unscaled", {}).items():
        for case, e in scored.items():
            print(f"{case} vs {name}{'' if e['same_mesh'] else ' (other mesh)'}: max "
                  f"{e['shear_error_max_deg']:.2f}° (cap {e['cap_error_max_deg']:.2f}°), RMS "
                  f"{e['shear_error_rms_deg']:.2f}°, {e['wall_time_s']:.0f} s", flush=True)
    for case, s in summary["sensitivity"].items():
        print(f"{case}: cap shear moves {s['cap_change_max_deg']:.3f}° (all points "
              f"{s['change_max_deg']:.3f}°)", flush=True)
    print(f"wrote {out_dir / f'hemisphere_new_scheme{suffix}.json'} and .png", flush=True)


if __name__ == "__main__":
    main()
