"""Bias extension: error against the references versus wall time, over mesh size and degree.

For every mesh (aligned lattice, P1 and P2, several sizes) the G1151 specimen of
demos/bias_extension.toml is pulled 25 mm; recorded:
- force error: max |F/F_ref − 1| over 3° ≤ γ_A ≤ 30°, F_ref the three-zone energy method
  (tests/references.py);
- centre-shear error: max |γ_centre − γ_centre,fine| over the same window against the finest
  P2 run (the mesh-converged reference: the exact centre shear is not γ_A, docs/verification.md);
- wall time of the solver (1 rank).

Writes bias_extension.json and .png (a Pareto plot) into benchmarks/results (``--output DIR``:
there). Long: ~20 minutes. ``--quick``: two coarse meshes (P1 10 mm, P2 20 mm) pulled in a fifth of the time,
into a temporary directory (seconds: a smoke run of every code path). Speed is never asserted in a test.
"""

import argparse
import json
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from references import bias_extension_force, bias_extension_gamma_A, c12_polynomial  # noqa: E402

from fenicsx_drape import compat  # noqa: E402
from fenicsx_drape.run import prepare  # noqa: E402
from fenicsx_drape.scene import load_scene  # noqa: E402

H, W = 150.0, 50.0
LAW = c12_polynomial([0.088, -0.83, 2.92, -4.01, 2.03])
OUT = ROOT / "benchmarks" / "results"
MESHES = [(1, 5.0), (1, 3.5), (1, 2.5), (1, 1.25), (2, 10.0), (2, 5.0), (2, 2.5)]
QUICK_MESHES = [(1, 10.0), (2, 20.0)]
QUICK_END_TIME = 0.02                 # s (the scene's 0.1: the same pull, 5x faster)


def run(degree, size, end_time=None):
    """The demo's specimen on one mesh; ``end_time`` None: the scene's."""
    scene = load_scene(ROOT / "demos" / "bias_extension.toml",
                       [f"ply.0.mesh.size={size}", f"ply.0.mesh.degree={degree}",
                        "output.frames=0", "solver.progress_interval=0.0",
                        "solver.history_points=200"]
                       + ([f"solver.end_time={end_time}"] if end_time else []))
    solver = prepare(scene, log=lambda *a, **k: None)
    r = solver.run()
    h = r.history
    d = np.array([u[0] for u in h["clamp_displacement"]["moving"]])
    f = 0.5 * (np.array([x[0] for x in h["reactions"]["moving"]])
               - np.array([x[0] for x in h["reactions"]["fixed"]]))
    centre = np.array([abs(p["shear_angle_deg"]) for p in h["probes"]["centre"]])
    return {"degree": degree, "mesh_size_mm": size, "cells": int(solver.plies[0].ply.cell_dofs.shape[0]),
            "steps": r.steps, "wall_time_s": r.wall_time, "d": d.tolist(), "force": f.tolist(),
            "centre_shear_deg": centre.tolist()}


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="bias_extension_")) if args.quick else OUT


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="two coarse meshes (a smoke run)")
    p.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                    "--quick: a temporary one)")
    args = p.parse_args()
    out_dir = output_dir(args)
    meshes = QUICK_MESHES if args.quick else MESHES
    rows = []
    for degree, size in meshes:
        rows.append(run(degree, size, QUICK_END_TIME if args.quick else None))
        print(f"P{degree} {size} mm: {rows[-1]['cells']} cells, {rows[-1]['wall_time_s']:.0f} s", flush=True)
    fine = max(rows, key=lambda r: (r["degree"], r["cells"]))
    for r in rows:
        d = np.array(r["d"])
        gA = np.degrees(bias_extension_gamma_A(d, H, W))
        sel = (gA >= 3.0) & (gA <= 30.0)
        ref = bias_extension_force(d[sel], H, W, LAW)
        r["force_error"] = float(np.max(np.abs(np.array(r["force"])[sel] / ref - 1)))
        centre_fine = np.interp(d[sel], fine["d"], fine["centre_shear_deg"])
        r["centre_shear_error_deg"] = float(np.max(np.abs(np.array(r["centre_shear_deg"])[sel] - centre_fine)))
    info = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "dolfinx": compat.DOLFINX_VERSION, "ranks": 1, "quick": args.quick}
    out_dir.mkdir(parents=True, exist_ok=True)
    slim = [{k: v for k, v in r.items() if k not in ("d", "force", "centre_shear_deg")} for r in rows]
    (out_dir / "bias_extension.json").write_text(json.dumps({"machine": info, "reference": "finest P2",
                                                         "rows": slim}, indent=1))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for degree, m in ((1, "o-"), (2, "s-")):
        sel = [r for r in slim if r["degree"] == degree]
        ax[0].loglog([r["wall_time_s"] for r in sel], [r["force_error"] for r in sel], m, label=f"P{degree}")
        ax[1].loglog([r["wall_time_s"] for r in sel if r is not fine],
                     [max(r["centre_shear_error_deg"], 1e-4) for r in sel if r is not fine], m,
                     label=f"P{degree}")
        for r in sel:
            ax[0].annotate(f"{r['mesh_size_mm']}", (r["wall_time_s"], r["force_error"]), fontsize=7)
    ax[0].set_ylabel("max |F/F_ref − 1|, 3°–30°")
    ax[1].set_ylabel("max |γ_centre − γ_fine| [°]")
    for a in ax:
        a.set_xlabel("wall time [s] (1 core)")
        a.grid(alpha=0.3, which="both")
        a.legend()
    fig.suptitle(f"bias extension, G1151, aligned lattice (dolfinx {compat.DOLFINX_VERSION})")
    fig.tight_layout()
    fig.savefig(out_dir / "bias_extension.png", dpi=110)
    print(json.dumps(slim, indent=1))


if __name__ == "__main__":
    main()
