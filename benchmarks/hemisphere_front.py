"""Run time against error on the single ply: the front of benchmarks/hemisphere_pareto.py drawn
again, old scheme next to new, against the unscaled model.

benchmarks/hemisphere_pareto.py scores the old scheme (P2, yarn tension scaled by 0.01, penalty
contact) against a 5 mm run of the same scaled model. Here every run is scored against the
seed's model instead: the stored unscaled explicit P1 5 mm run of
benchmarks/hemisphere_reference.py (benchmarks/reference/hemisphere_1ply_unscaled_P1.json,
C11 = C22 = 10⁴ N/mm, 221 388 steps), at the same 22 material points (r = 0, 10, …, 100 mm on the
0° and 45° meridians; hemisphere_pareto's ``MeanProbe``), with its end time (0.2 s). The scene is
demos/hemisphere_1ply.toml; each scheme is a set of overrides of it (:data:`SCHEMES`), run on
several lattices:

- ``old``: P2, C11 × 0.01, explicit tension, penalty contact, P2 lattices 20 / 15 / 10 / 7.5 mm
  (the demo until 2026-12-25, and the Pareto sweep's scheme);
- ``p1_scaled``: P1 (rotation-free yarn bending), the same C11 × 0.01, explicit tension and
  penalty contact, lattices 15 / 10 / 7.5 / 5 mm (the scene as shipped is the 5 mm run);
- ``new``: P1 at the real C11, implicit yarn tension and kinematic contact (the scheme of
  demos/hemisphere.toml and demos/hemisphere_1ply_implicit.toml), at the scene's step safety
  and the default yarn-tension tolerance, lattices 15 / 10 / 7.5 / 5 mm.

The 5 mm P1 runs are on the reference's own mesh, so their error is the scheme's alone (tension
scaling, contact method, implicit tension); on the coarser lattices it includes the
discretisation. Error: max and RMS of |γ − γ_ref| over the 22 points, and the max over the
points where the reference's in-plane margin C12 + min N stayed ≥ 0 (14 of 22: elsewhere the
shear localises on the lattice and has no converged value, docs/verification.md). Wall time: the
solver's, one process.

Each run is stored in ``<output>/hemisphere_front_<scheme>_<size>mm.json`` and reused while the
scene (after its overrides) is unchanged (``--fresh`` reruns); ``--schemes`` picks schemes.
Writes ``hemisphere_front.json`` and ``.png`` (``--quick``: ``*_quick.*``, a 30 mm P2 and 15 mm P1
lattice over a 10 mm stroke from the ply, scored against the last quick run: a smoke run
of every code path, not a measurement). About 20 minutes on one core, most of it the new
scheme's 5 mm run.
"""

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
from mpi4py import MPI

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import hemisphere_new_scheme  # noqa: E402
import hemisphere_pareto  # noqa: E402

from fenicsx_drape.scene import load_scene  # noqa: E402

SCENE = ROOT / "demos" / "hemisphere_1ply.toml"
OUT = ROOT / "benchmarks" / "results"
REFERENCE = ROOT / "benchmarks" / "reference" / "hemisphere_1ply_unscaled_P1.json"

#: scheme → (label, overrides of the scene, lattice sizes in mm, quick sizes)
SCHEMES = {
    "old": ("P2, C11 × 0.01, explicit tension, penalty contact",
            {"ply.0.mesh.degree": "2", "solver.tension_stiffness_scaling": "0.01",
             "solver.yarn_tension": '"explicit"', "contact.method": '"penalty"'},
            (20.0, 15.0, 10.0, 7.5), (30.0,)),
    "p1_scaled": ("P1, C11 × 0.01, explicit tension, penalty contact",
                  {"ply.0.mesh.degree": "1", "solver.tension_stiffness_scaling": "0.01",
                   "solver.yarn_tension": '"explicit"', "contact.method": '"penalty"'},
                  (15.0, 10.0, 7.5, 5.0), (15.0,)),
    "new": ("P1, C11 unscaled, implicit tension, kinematic contact",
            {"ply.0.mesh.degree": "1", "solver.tension_stiffness_scaling": "1.0",
             "solver.yarn_tension": '"implicit"', "contact.method": '"kinematic"'},
            (15.0, 10.0, 7.5, 5.0), (15.0,)),
}
COMMON = {"output.frames": "0", "solver.progress_interval": "0.0"}
QUICK_STROKE = 10.0                     # mm, of the scene's 75


def reference() -> dict:
    """The stored unscaled P1 5 mm run (its row: shear and margins at the 22 points, wall time,
    end time)."""
    return json.loads(REFERENCE.read_text())["row"]


def overrides(scheme: str, size: float, end_time: float, quick: bool) -> list:
    """The ``key=value`` overrides of one run: the scheme's, the lattice, the end time."""
    _, spec, _, _ = SCHEMES[scheme]
    out = [f"{k}={v}" for k, v in {**spec, **COMMON}.items()]
    out += [f"ply.0.mesh.size={size:g}", f"solver.end_time={end_time:.6g}"]
    if quick:
        # from the scene's 1 mm gap the short stroke's punch hits the coarse ply at speed
        out += [f"tooling.punch_stroke={QUICK_STROKE:g}", "tooling.punch_gap=0.0"]
    return out


def run_path(out_dir: Path, scheme: str, size: float) -> Path:
    return out_dir / f"hemisphere_front_{scheme}_{size:g}mm.json"


def stored(out_dir: Path, scheme: str, size: float, over: list):
    """The stored row of a run when its overrides and its scene as run are those of now."""
    return hemisphere_new_scheme.stored_row(run_path(out_dir, scheme, size), SCENE, over)


def score(row: dict, ref: dict) -> dict:
    """|γ − γ_ref| at the 22 points: max, RMS, max at the reference's stable points, cap."""
    e = hemisphere_new_scheme.score(row, ref)
    return {k: e.get(k) for k in ("shear_error_max_deg", "shear_error_rms_deg",
                                  "shear_error_max_deg_stable", "cap_error_max_deg")}


def front(points: list) -> list:
    """The Pareto front of (wall time, error) pairs: the runs no other run beats in both."""
    best, out = math.inf, []
    for w, e, name in sorted(points):
        if e < best:
            best = e
            out.append((w, e, name))
    return out


def plot(summary: dict, path: Path, quick: bool) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2))
    keys = (("shear_error_max_deg", "max |γ − γ_ref| over the 22 points [°]"),
            ("shear_error_max_deg_stable", "max over the reference's stable points [°]"))
    markers = {"old": "s", "p1_scaled": "o", "new": "^"}
    for ax, (key, ylabel) in zip(axes, keys):
        for scheme, runs in summary["runs"].items():
            pts = [(r["wall_time_s"], r["score"][key], r["mesh_size_mm"]) for r in runs
                   if "failed" not in r and r["score"].get(key) is not None]
            if not pts:
                continue
            pts.sort()
            ax.plot([p[0] for p in pts], [max(p[1], 1e-3) for p in pts],
                    markers[scheme] + "-", label=f"{scheme}: {SCHEMES[scheme][0]}")
            for w, e, h in pts:
                ax.annotate(f"{h:g}", (w, max(e, 1e-3)), textcoords="offset points",
                            xytext=(4, 4), fontsize=7)
        ref = summary["reference"]
        ax.axvline(ref["wall_time_s"], color="0.5", lw=0.8, ls="--")
        ax.annotate("the reference: unscaled\nexplicit P1 5 mm", (ref["wall_time_s"], 0.03),
                    xycoords=ax.get_xaxis_transform(), fontsize=7, color="0.4", ha="right")
        ax.axhline(1.0, color="r", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("solver wall time, one core [s]")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8)
    fig.suptitle("1-ply hemisphere: run time against error with respect to the unscaled model "
                 "(labels: lattice size, mm)" + (" — quick smoke run" if quick else ""),
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="coarse, short runs (a smoke run)")
    p.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                    "--quick: a temporary one)")
    p.add_argument("--schemes", nargs="+", choices=tuple(SCHEMES), default=tuple(SCHEMES))
    p.add_argument("--fresh", action="store_true", help="rerun the stored runs")
    p.add_argument("--progress", type=float, default=0.0,
                   help="seconds of wall time between progress lines (0: none)")
    args = p.parse_args(argv)
    comm = MPI.COMM_WORLD
    out_dir = (Path(args.output) if args.output else
               Path(tempfile.mkdtemp(prefix="hemisphere_front_")) if args.quick else OUT)
    if comm.rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
    ref = reference()
    end_time = ref["end_time_s"]
    if args.quick:
        end_time *= QUICK_STROKE / load_scene(SCENE).tooling.punch_stroke
    runs = {}
    for scheme in args.schemes:
        sizes = SCHEMES[scheme][3] if args.quick else SCHEMES[scheme][2]
        for size in sizes:
            over = overrides(scheme, size, end_time, args.quick)
            row = None if args.fresh else stored(out_dir, scheme, size, over)
            if row is None:
                row = hemisphere_new_scheme.run_scene(f"{scheme}_{size:g}mm", SCENE, over, comm,
                                                      args.progress)
                if comm.rank == 0:
                    hemisphere_new_scheme.store_row(run_path(out_dir, scheme, size), SCENE,
                                                    over, row)
            if comm.rank == 0:
                hemisphere_new_scheme.log_row(row)
            runs.setdefault(scheme, []).append(row)
    if comm.rank != 0:
        return
    if args.quick:                              # the quick runs against the finest of them
        done = [r for rows in runs.values() for r in rows if "failed" not in r]
        if not done:
            print("every quick run failed", flush=True)
            sys.exit(1)
        ref = dict(done[-1])
    summary = {"quick": args.quick, "machine": hemisphere_pareto.machine(),
               "reference": {"file": str(REFERENCE.relative_to(ROOT)) if not args.quick
                             else "the last quick run",
                             "wall_time_s": ref["wall_time_s"], "steps": ref["steps"],
                             "end_time_s": ref.get("end_time_s", end_time)},
               "runs": {}}
    points = []
    for scheme, rows in runs.items():
        for row in rows:
            entry = {k: row.get(k) for k in ("case", "mesh_size_mm", "degree", "cells", "steps",
                                              "time_step_s", "limited_by", "wall_time_s",
                                              "energy_balance_error",
                                              "kinetic_internal_ratio_max",
                                              "max_penetration_mm", "overrides", "failed")
                     if k in row}
            if "failed" not in row:
                entry["score"] = score(row, ref)
                points.append((row["wall_time_s"], entry["score"]["shear_error_max_deg"],
                               row["case"]))
            summary["runs"].setdefault(scheme, []).append(entry)
    summary["front"] = [{"case": n, "wall_time_s": w, "shear_error_max_deg": e}
                        for w, e, n in front(points)]
    suffix = "_quick" if args.quick else ""
    (out_dir / f"hemisphere_front{suffix}.json").write_text(json.dumps(summary, indent=1,
                                                                         default=float))
    plot(summary, out_dir / f"hemisphere_front{suffix}.png", args.quick)
    for scheme, rows in summary["runs"].items():
        for r in rows:
            if "score" in r:
                s = r["score"]
                stable = s["shear_error_max_deg_stable"]
                print(f"{r['case']}: {r['steps']} steps, {r['wall_time_s']:.1f} s, max "
                      f"{s['shear_error_max_deg']:.2f}°, RMS {s['shear_error_rms_deg']:.2f}°, "
                      f"stable points {'n/a' if stable is None else f'{stable:.2f}°'}, cap "
                      f"{s['cap_error_max_deg']:.2f}°", flush=True)
    print("front: " + " → ".join(f"{f['case']} ({f['wall_time_s']:.0f} s, "
                                 f"{f['shear_error_max_deg']:.2f}°)" for f in summary["front"]))
    print(f"wrote {out_dir / f'hemisphere_front{suffix}.json'} and .png", flush=True)


if __name__ == "__main__":
    main()
