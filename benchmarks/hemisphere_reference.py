"""The 1-ply hemisphere at the seed's yarn stiffness (no tension scaling): a stored reference.

demos/hemisphere_1ply.toml runs with ``solver.tension_stiffness_scaling = 0.01`` (C11 = C22
used at 100 N/mm, so that the yarn-tension wave does not set the step). This benchmark runs the
same scene with the scaling at 1 (C11 = C22 = 10⁴ N/mm, the plain explicit scheme: the
tension explicit, ``solver.yarn_tension = "explicit"``, at the scene's time-step safety 0.9,
the adaptive step, 75 mm in 0.2 s, mass scaling 1), once per element:

- P2 10 mm (the scene's mesh, C0 interior-penalty bending, docs/method.md §4b),
- P1 5 mm (``mesh.degree = 1``, rotation-free yarn bending, §4c): the same nodes.

Both plies bend (D11 = 10.5, D22 = 4.3 N·mm): the bending is the element's own. Each run is
also repeated at the scene's scaling 0.01 on the same mesh, to measure what the demo's scaling
costs in shear against the unscaled model.

Recorded per run (benchmarks/reference/hemisphere_1ply_unscaled_<elem>.json): the final signed
shear angle at the 22 meridian points of benchmarks/hemisphere_pareto.py (its MeanProbe: the
mean of γ(F) over the cells that contain the point, and the least in-plane stability margin
C12(|γ|) + min(N_warp, N_weft) over the run), the shear field and position of the formed ply
at the last step on a 10 mm grid of reference-plane material points (31 × 31, the same
MeanProbe mean), the energies, steps, time step, wall time, the commit (git rev-parse HEAD,
and whether the tree had local changes), the exact scene overrides, settings and machine. The
``row`` entry has the layout of hemisphere_pareto's cached reference, so that
``hemisphere_pareto.py --unscaled-reference P2`` scores its sweep against it
(:func:`hemisphere_pareto.stored_reference`).

A summary (hemisphere_reference.json, .png next to them): P1 against P2 (max / RMS of
|γ_P1 − γ_P2| over the 22 points and over the points stable in both, as
hemisphere_pareto.errors counts them, and the RMS over the grid), and each element's scaled
run against its unscaled one.

Each unscaled run writes a checkpoint every ``--checkpoint-interval`` seconds of wall time
(and on SIGINT/SIGTERM) to ``hemisphere_reference_<elem>.checkpoint.h5`` in the output
directory; the same command continues from it (same settings, serial) and removes it at the
end. Serial: ``python benchmarks/hemisphere_reference.py`` (both elements, a few minutes each
here, 261 269 and 216 869 steps at the first step), ``--elements P2`` one of them,
``--summary`` only the comparison of the stored files. ``--quick``: the pipeline (checkpoint
write and restart included) on P2 30 mm and P1 15 mm over the full stroke, into a temporary
directory; a smoke run, not the physics.
"""

import argparse
import json
import math
import os
import platform
import subprocess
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

from fenicsx_drape import compat  # noqa: E402
from fenicsx_drape.model.build import cells_containing, shape_functions_at  # noqa: E402
from fenicsx_drape.output import checkpoint  # noqa: E402
from fenicsx_drape.physics.material import shear_angle  # noqa: E402
from fenicsx_drape.run import prepare  # noqa: E402
from fenicsx_drape.scene import load_scene  # noqa: E402

SCENE = hemisphere_pareto.SCENE
OUT = ROOT / "benchmarks" / "reference"
END_TIME = 0.2
ELEMENTS = {"P2": {"mesh_size_mm": 10.0, "degree": 2}, "P1": {"mesh_size_mm": 5.0, "degree": 1}}
QUICK_ELEMENTS = {"P2": {"mesh_size_mm": 30.0, "degree": 2},
                  "P1": {"mesh_size_mm": 15.0, "degree": 1}}
DEMO_SCALING = load_scene(SCENE).solver.tension_stiffness_scaling       # 0.01
GRID_SPACING = 10.0                                                     # mm
CHECKPOINT_INTERVAL = 300.0                                             # s of wall time
QUICK_STOP_AT = 2000                   # --quick: stop there, write the checkpoint, restart


def reference_path(elem: str, out_dir: Path = OUT) -> Path:
    return out_dir / f"hemisphere_1ply_unscaled_{elem}.json"


def grid_points(spacing: float = GRID_SPACING):
    """Reference-plane material points of the 300 × 300 mm blank (centred on the punch axis)
    every ``spacing`` mm, edges included: [(X, Y), ...] row by row (Y outer)."""
    v = np.arange(-150.0, 150.0 + 0.5 * spacing, spacing)
    return [(float(x), float(y)) for y in v for x in v]


def field_at(state, points, comm):
    """Shear angle (deg) and position (mm) of the formed ply at reference-plane points: each
    the mean over the cells containing the point of γ(F), F = Σ x_i ⊗ ∇φ_i, and of
    x = Σ φ_i x_i (hemisphere_pareto.MeanProbe's sampling). Rank-collective."""
    ply = state.ply
    x = ply.x.reshape(-1, 3)
    gamma, position = [], []
    for p in points:
        inside, xi, J, _ = cells_containing(ply, p, 1e-8)
        acc = np.zeros(5)                     # Σγ, Σx (3), number of cells
        for c in inside:
            N, B = shape_functions_at(ply, xi[c], J[c])
            xd = x[ply.cell_dofs[c]]
            acc[0] += float(np.degrees(shear_angle((xd.T @ B)[None], ply.a1[None],
                                                   ply.a2[None])[0]))
            acc[1:4] += N @ xd
            acc[4] += 1.0
        acc = comm.allreduce(acc)
        gamma.append(acc[0] / acc[4])
        position.append((acc[1:4] / acc[4]).tolist())
    return gamma, position


def git_state() -> dict:
    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True,
                                  check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return None
    dirty = git("status", "--porcelain", "--untracked-files=no", "--", "fenicsx_drape", "demos",
                "benchmarks/hemisphere_pareto.py", "benchmarks/hemisphere_reference.py")
    return {"commit": git("rev-parse", "HEAD"),
            "local_changes": None if dirty is None else dirty.splitlines()}


class TimedHook(checkpoint.StepHook):
    """checkpoint.StepHook that also writes, next to each checkpoint, the wall time spent on
    the run up to it (over every restart), so the stored wall time is the whole run's."""

    def __init__(self, *a, wall_before=0.0, **k):
        super().__init__(*a, **k)
        self.wall_before, self.t0 = wall_before, time.perf_counter()
        self.sidecar = Path(str(self.path) + ".json")

    def save(self, solver, path=None):
        p = super().save(solver, path)
        if self.comm.rank == 0:
            self.sidecar.write_text(json.dumps({
                "step": int(solver.step),
                "wall_time_s": self.wall_before + time.perf_counter() - self.t0}))
        return p


def overrides(size, degree, tension_scaling, end_time):
    return [f"ply.0.mesh.size={size}", f"ply.0.mesh.degree={degree}",
            f"solver.end_time={end_time}", "solver.mass_scaling=1.0",
            f"solver.tension_stiffness_scaling={tension_scaling}",
            'solver.yarn_tension="explicit"', "output.frames=0",
            "solver.progress_interval=60.0"]


def run(elem, size, degree, tension_scaling, out_dir, end_time=END_TIME,
        interval=CHECKPOINT_INTERVAL, stop_at=0, comm=MPI.COMM_WORLD, log=print):
    """One run of the 1-ply hemisphere (serial or rank-collective); the row of
    hemisphere_pareto.run's layout plus energies, the grid field and the scene overrides.
    Continues from, then removes, ``<out_dir>/hemisphere_reference_<elem>[_scaled].checkpoint.h5``.
    Raises checkpoint.RunInterrupted after a signal or at ``stop_at``."""
    over = overrides(size, degree, tension_scaling, end_time)
    scene = load_scene(SCENE, over)
    tag = elem + ("" if tension_scaling == 1.0 else "_scaled")
    ck_path = out_dir / f"hemisphere_reference_{tag}.checkpoint.h5"
    t0 = time.perf_counter()
    solver = prepare(scene, comm=comm, log=lambda *a, **k: None)
    setup = time.perf_counter() - t0
    solver.log = log if comm.rank == 0 else (lambda *a, **k: None)
    solver.probes = {n: hemisphere_pareto.MeanProbe(n, solver.plies[0], xy, solver.comm)
                     for n, (_, _, xy) in hemisphere_pareto.probe_points().items()}
    scene_id = checkpoint.scene_hash(scene)
    ckpt, wall_before = None, 0.0
    if ck_path.exists():
        ckpt = checkpoint.read(ck_path, comm, solver, scene_id)
        side = Path(str(ck_path) + ".json")
        if side.exists():
            wall_before = json.loads(side.read_text())["wall_time_s"]
        log(f"{tag}: restart from step {ckpt.meta['step']} ({wall_before:.0f} s before)")
    flag = checkpoint.SignalFlag()
    hook = TimedHook(comm, solver, scene_id, ck_path, 0, None, flag, stop_at, interval, log,
                     wall_before=wall_before)
    with checkpoint.signals_to_flag(flag):
        r = solver.run(step_hook=hook, restart=ckpt)
    pts = hemisphere_pareto.probe_points()
    gamma, position = field_at(solver.plies[0], grid_points(), comm)
    c = r.contact or {}
    row = {"element": elem, "mesh_size_mm": size, "degree": degree, "end_time_s": end_time,
           "mass_scaling": 1.0, "time_step_safety": scene.solver.time_step_safety,
           "tension_stiffness_scaling": tension_scaling,
           "yarn_tension": scene.solver.yarn_tension,
           "in_plane_bending_Nmm": list(scene.materials["G1151"].in_plane_bending),
           "setup_time_s": setup, "cells": int(comm.allreduce(solver.plies[0].ply.cell_dofs.shape[0])),
           "ranks": comm.size, "steps": r.steps, "time_step_s": r.time_step,
           "time_step_changes": len(r.time_step_info.get("changes", [])),
           "wall_time_s": wall_before + r.wall_time,
           "restarted_from_step": int(ckpt.meta["step"]) if ckpt is not None else 0,
           "kinetic_internal_ratio_max": c.get("kinetic_internal_ratio_max"),
           "energy_balance_error": r.energies["balance_error"],
           "energies": r.energies, "max_penetration_mm": c.get("max_penetration"),
           "performance": r.performance,
           "shear_deg": {n: r.probes[n]["shear_angle_deg"] for n in pts},
           "margin_min": {n: min(h["in_plane_stability_margin"]
                                 for h in solver.history["probes"][n]) for n in pts}}
    if comm.rank == 0:
        ck_path.unlink(missing_ok=True)
        Path(str(ck_path) + ".json").unlink(missing_ok=True)
    field = {"spacing_mm": GRID_SPACING, "points": "X, Y = -150 ... 150 mm, X inner",
             "shear_deg": [round(g, 4) for g in gamma],
             "position_mm": [[round(v, 3) for v in p] for p in position]}
    return row, field, over


def compare(a, b) -> dict:
    """|γ_a − γ_b| over the 22 points (hemisphere_pareto.errors with ``b`` as the reference:
    stable = stable in ``b``), over the points stable in both, over r < 100 mm, and the RMS
    over the grid."""
    e = hemisphere_pareto.errors(a["row"], b["row"])
    pts = hemisphere_pareto.probe_points()
    both = [n for n in pts if a["row"]["margin_min"][n] >= 0.0 and b["row"]["margin_min"][n] >= 0.0]
    d = {n: abs(a["row"]["shear_deg"][n] - b["row"]["shear_deg"][n]) for n in pts}
    inner = [n for n, (_, r, _) in pts.items() if r < 100.0]
    e["shear_error_max_deg_r_below_100"] = max(d[n] for n in inner)
    e["shear_error_rms_deg_r_below_100"] = float(np.sqrt(np.mean([d[n] ** 2 for n in inner])))
    e["stable_in_both"] = both
    e["shear_error_max_deg_stable_in_both"] = max((d[n] for n in both), default=None)
    e["shear_error_rms_deg_stable_in_both"] = (float(np.sqrt(np.mean([d[n] ** 2 for n in both])))
                                               if both else None)
    ga, gb = np.array(a["shear_field"]["shear_deg"]), np.array(b["shear_field"]["shear_deg"])
    e["grid_rms_deg"] = float(np.sqrt(np.mean((ga - gb) ** 2)))
    e["grid_max_deg"] = float(np.max(np.abs(ga - gb)))
    e["difference_deg"] = d
    return e


def summary(stored: dict, out_dir: Path, quick: bool) -> dict:
    """P1 against P2 and scaled against unscaled, from the stored runs."""
    out = {"scene": str(SCENE.relative_to(ROOT)), "quick": quick, "runs": {}}
    for elem, data in stored.items():
        row = data["row"]
        out["runs"][elem] = {k: row[k] for k in ("mesh_size_mm", "degree", "cells", "steps",
                                                 "wall_time_s", "kinetic_internal_ratio_max",
                                                 "energy_balance_error")}
        if data.get("demo_scaling"):
            s = data["demo_scaling"]
            out["runs"][elem]["demo_scaling"] = {k: s["row"][k] for k in ("steps", "wall_time_s")}
            out[f"{elem}_scaled_{DEMO_SCALING:g}_vs_unscaled"] = compare(s, data)
    if "P1" in stored and "P2" in stored:
        # the same differences; the stable points those of the second run
        out["P1_vs_P2_unscaled"] = compare(stored["P1"], stored["P2"])
        out["P2_vs_P1_unscaled"] = compare(stored["P2"], stored["P1"])
        s1, s2 = stored["P1"].get("demo_scaling"), stored["P2"].get("demo_scaling")
        if s1 and s2:
            out[f"P1_vs_P2_scaled_{DEMO_SCALING:g}"] = compare(s1, s2)
    path = out_dir / "hemisphere_reference.json"
    path.write_text(json.dumps(out, indent=1))
    plot(stored, out_dir / "hemisphere_reference.png", quick)
    return out


def plot(stored, path, quick):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = hemisphere_pareto.probe_points()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True)
    styles = {"P2": "s-", "P1": "o-"}
    for ax, ang in zip(axes, hemisphere_pareto.MERIDIANS):
        names = [n for n, (a, _, _) in pts.items() if a == ang]
        r = [pts[n][1] for n in names]
        for elem, data in stored.items():
            for d, lab, ls in ((data, "C11 unscaled", styles.get(elem, "^-")),
                               (data.get("demo_scaling"), f"C11 × {DEMO_SCALING:g}", None)):
                if not d:
                    continue
                row = d["row"]
                g = [row["shear_deg"][n] for n in names]
                line, = ax.plot(r, g, ls or styles.get(elem, "^-"), ms=5,
                                mfc=None if ls else "none", alpha=1.0 if ls else 0.7,
                                label=f"{elem} {row['mesh_size_mm']:g} mm, {lab}")
                bad = [k for k, n in enumerate(names) if row["margin_min"][n] < 0.0]
                ax.plot([r[k] for k in bad], [g[k] for k in bad], "x", color=line.get_color(),
                        ms=9)
        ax.set_title(f"{ang:g}° meridian", fontsize=10)
        ax.set_xlabel("reference-plane radius r [mm]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("shear angle γ at t = end [°]")
    axes[1].legend(fontsize=8)
    fig.suptitle("1-ply hemisphere, G1151 0/90: P1 against P2 at the seed's C11 (× : in-plane "
                 "margin < 0 in the run)" + (" — quick smoke run" if quick else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def machine() -> dict:
    return {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "dolfinx": compat.DOLFINX_VERSION, "python": platform.python_version(),
            "nice": os.nice(0), "load_average": list(os.getloadavg()),
            "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def reference_run(elem, spec, out_dir, args, log):
    """The unscaled run of ``elem`` and, unless --no-scaled, the demo-scaled one; written to
    :func:`reference_path`."""
    stop_at = QUICK_STOP_AT if args.quick else 0
    log(f"{elem} {spec['mesh_size_mm']:g} mm, C11 unscaled ...")
    try:
        row, field, over = run(elem, spec["mesh_size_mm"], spec["degree"], 1.0, out_dir,
                               interval=args.checkpoint_interval, stop_at=stop_at, log=log)
    except checkpoint.RunInterrupted as exc:
        if not args.quick or exc.signum:
            raise
        log(f"{elem}: {exc}; restarting from it")       # --quick: the restart path
        row, field, over = run(elem, spec["mesh_size_mm"], spec["degree"], 1.0, out_dir,
                               interval=args.checkpoint_interval, log=log)
    log(f"{elem}: {row['cells']} cells, {row['steps']} steps, {row['wall_time_s']:.0f} s, K/U "
        f"{100 * (row['kinetic_internal_ratio_max'] or 0):.2f} %, energy balance "
        f"{100 * row['energy_balance_error']:.3f} %")
    data = {"description": f"1-ply hemisphere (demos/hemisphere_1ply.toml), {elem} "
                           f"{spec['mesh_size_mm']:g} mm, C11 = C22 unscaled (tension scaling 1), "
                           "plain explicit scheme; made by benchmarks/hemisphere_reference.py",
            "git": git_state(), "machine": machine(), "scene": str(SCENE.relative_to(ROOT)),
            "overrides": over,
            "settings": hemisphere_pareto.settings_key(
                {"mesh_size_mm": spec["mesh_size_mm"], "degree": spec["degree"],
                 "end_time_s": END_TIME, "mass_scaling": 1.0,
                 "time_step_safety": row["time_step_safety"], "tension_stiffness_scaling": 1.0}),
            "row": row, "shear_field": field}
    if not args.no_scaled:
        log(f"{elem}: the same at the demo's tension scaling {DEMO_SCALING:g} ...")
        srow, sfield, sover = run(elem, spec["mesh_size_mm"], spec["degree"], DEMO_SCALING,
                                  out_dir, interval=args.checkpoint_interval, log=log)
        data["demo_scaling"] = {"overrides": sover, "row": srow, "shear_field": sfield}
        e = compare(data["demo_scaling"], data)
        log(f"{elem}: scaled {DEMO_SCALING:g} vs unscaled: max {e['shear_error_max_deg']:.2f}°, "
            f"RMS {e['shear_error_rms_deg']:.2f}°, grid RMS {e['grid_rms_deg']:.2f}°")
    path = reference_path(elem, out_dir)
    path.write_text(json.dumps(data, indent=1, default=float))
    log(f"wrote {path} ({path.stat().st_size / 1024:.0f} KB)")
    return data


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="P2 30 mm / P1 15 mm, with a checkpoint restart (a smoke run)")
    p.add_argument("--output", help="directory of the JSON files, PNG and checkpoints "
                                    "(benchmarks/reference; --quick: a temporary one)")
    p.add_argument("--elements", nargs="+", choices=tuple(ELEMENTS), default=["P2", "P1"],
                   help="which runs, in this order (one at a time)")
    p.add_argument("--no-scaled", action="store_true",
                   help="no run at the demo's tension scaling")
    p.add_argument("--summary", action="store_true",
                   help="no runs: compare the stored files of the output directory")
    p.add_argument("--checkpoint-interval", type=float, default=CHECKPOINT_INTERVAL,
                   help="seconds of wall time between checkpoints (0: none)")
    args = p.parse_args(argv)
    if MPI.COMM_WORLD.size != 1:
        raise SystemExit("hemisphere_reference.py runs serially")
    out_dir = (Path(args.output) if args.output else
               Path(tempfile.mkdtemp(prefix="hemisphere_reference_")) if args.quick else OUT)
    out_dir.mkdir(parents=True, exist_ok=True)

    def log(*a, **k):
        print(*a, flush=True)

    specs = QUICK_ELEMENTS if args.quick else ELEMENTS
    if not args.summary:
        for elem in args.elements:
            reference_run(elem, specs[elem], out_dir, args, log)
    stored = {e: json.loads(reference_path(e, out_dir).read_text())
              for e in ELEMENTS if reference_path(e, out_dir).exists()}
    out = summary(stored, out_dir, args.quick)
    for key, e in out.items():
        if isinstance(e, dict) and "shear_error_max_deg" in e:
            st, sb = e.get("shear_error_max_deg_stable"), e.get("shear_error_max_deg_stable_in_both")
            log(f"{key}: max {e['shear_error_max_deg']:.2f}°, RMS {e['shear_error_rms_deg']:.2f}° "
                f"over the 22 points; r < 100 mm max {e['shear_error_max_deg_r_below_100']:.2f}°, "
                f"RMS {e['shear_error_rms_deg_r_below_100']:.2f}°; stable in the second "
                f"({len(e.get('stable_points', []))}): " + ("n/a" if st is None else f"max {st:.2f}°")
                + f"; stable in both ({len(e['stable_in_both'])}): "
                + ("n/a" if sb is None else f"max {sb:.2f}°, "
                   f"RMS {e['shear_error_rms_deg_stable_in_both']:.2f}°")
                + f"; grid RMS {e['grid_rms_deg']:.2f}°")
    log(f"wrote {out_dir / 'hemisphere_reference.json'} and .png")


if __name__ == "__main__":
    main()
