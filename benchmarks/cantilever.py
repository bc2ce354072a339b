"""Cantilever (G1151 under its own weight): tip error against wall time over mesh size.

For demos/cantilever_warp.toml and demos/cantilever_weft.toml (L = 150 mm, clamped at X = 0,
damped to static equilibrium), each mesh (fibre-aligned lattice and unstructured gmsh, P2 with
the C0 interior-penalty bending of docs/method.md §4b) records
- tip error: |δ/δ_ref − 1|, δ the tip deflection, δ_ref the heavy elastica
  (tests/references.py, solved with scipy);
- wall time of the run (1 rank), steps and the limiting stable step.
The no-bending baseline is the P1 membrane-only strip (D11 = D22 = 0 on the same aligned
lattice): what the cantilever gives without the independent bending (it just hangs).

Writes cantilever.json and .png (error against wall time, log–log) into benchmarks/results
(``--output DIR``: there). The full sweep (20, 10, 5, 2.5 mm) is long: the cost grows like h⁻⁴
(cells ∝ h⁻², the bending-limited step ∝ h²), ≈ 2–5 min per 5 mm run and ≈ 1 h per 2.5 mm run.
``--quick``: 25 mm aligned and unstructured per direction plus the baseline at 25 mm, each run
over a twelfth of the scene's time (not yet static: a smoke run of every code path in seconds),
into a temporary directory. Speed is never asserted in a test.
"""

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from references import heavy_elastica  # noqa: E402

from fenicsx_drape import compat  # noqa: E402
from fenicsx_drape.run import run_scene  # noqa: E402
from fenicsx_drape.scene import load_scene  # noqa: E402

G = 9810.0
OUT = ROOT / "benchmarks" / "results"
SIZES = {"aligned": [20.0, 10.0, 5.0, 2.5], "unstructured": [20.0, 10.0, 5.0]}
BASELINE_SIZE = 10.0
QUICK_SIZES = {"aligned": [25.0], "unstructured": [25.0]}
QUICK_BASELINE_SIZE = 25.0
QUICK_END_TIME = 0.05                 # s (the scenes': 0.6)


def run(direction, kind, size, degree=2, bending=True, end_time=None):
    """One cantilever; ``end_time`` None: the scene's."""
    ov = ["output.frames=0", "solver.progress_interval=0", f"ply.0.mesh.size={size}",
          f'ply.0.mesh.kind="{kind}"'] + ([f"solver.end_time={end_time}"] if end_time else [])
    path = ROOT / "demos" / f"cantilever_{direction}.toml"
    scene0 = load_scene(path, ov)
    ov.append(f"ply.0.mesh.degree={degree}")
    ply = scene0.plies[0]
    m = scene0.materials[ply.material]
    D = m.D11 if abs(ply.warp_angle) < 1e-9 else m.D22
    if not bending:
        ov += [f"material.{ply.material}.D11=0.0", f"material.{ply.material}.D22=0.0"]
    scene = load_scene(path, ov)
    L = ply.size[0]
    ref = heavy_elastica(L, m.areal_density * G / D, n=1001)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        r = run_scene(scene, output=tmp, log=lambda *a, **k: None)
    wall = time.perf_counter() - t0
    probe = r["probes"]["tip"]
    delta = -probe["displacement"][2] / L
    delta_ref = float(ref["delta_over_L"])
    return {"direction": direction, "kind": kind, "size": size, "degree": degree,
            "bending": bending, "tip_deflection": delta, "tip_deflection_ref": delta_ref,
            "tip_error": abs(delta / delta_ref - 1.0), "wall_time_s": wall, "steps": r["steps"],
            "time_step": r["time_step"],
            "limited_by": r["time_step_info"].get("limited_by"),
            "cells": sum(p["cells"] for p in r["plies"].values())}


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="cantilever_")) if args.quick else OUT


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="25 mm meshes, short runs (a smoke run)")
    ap.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                     "--quick: a temporary one)")
    args = ap.parse_args(argv)
    out_dir = output_dir(args)
    sizes = QUICK_SIZES if args.quick else SIZES
    base = QUICK_BASELINE_SIZE if args.quick else BASELINE_SIZE
    end_time = QUICK_END_TIME if args.quick else None
    rows = []
    for direction in ("warp", "weft"):
        for kind, hs in sizes.items():
            for h in hs:
                rows.append(run(direction, kind, h, end_time=end_time))
                print(json.dumps(rows[-1]), flush=True)
        rows.append(run(direction, "aligned", base, degree=1, bending=False, end_time=end_time))
        print(json.dumps(rows[-1]), flush=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    name = "cantilever"
    meta = {"dolfinx": compat.DOLFINX_VERSION, "machine": platform.machine(),
            "python": platform.python_version(), "quick": args.quick}
    (out_dir / f"{name}.json").write_text(json.dumps({"meta": meta, "runs": rows}, indent=1))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for direction, colour in (("warp", "C0"), ("weft", "C1")):
        for kind, marker in (("aligned", "o"), ("unstructured", "s")):
            sel = [r for r in rows if r["direction"] == direction and r["kind"] == kind
                   and r["bending"]]
            if sel:
                ax.loglog([r["wall_time_s"] for r in sel], [max(r["tip_error"], 1e-8) for r in sel],
                          marker=marker, color=colour, label=f"{direction}, {kind} P2")
        base = [r for r in rows if r["direction"] == direction and not r["bending"]]
        ax.loglog([r["wall_time_s"] for r in base], [r["tip_error"] for r in base], "x",
                  color=colour, ms=10, label=f"{direction}, P1 membrane only")
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("tip deflection error |δ/δ_ref − 1|")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / f"{name}.png", dpi=120)
    print(f"wrote {out_dir / (name + '.json')} and .png")


if __name__ == "__main__":
    main()
