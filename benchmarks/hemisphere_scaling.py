"""Strong scaling of the 4-ply hemisphere (contact on) on 1 and 2 MPI ranks.

The scene demos/hemisphere.toml at its own time step and punch speed, cut after the first
``--fraction`` of its steps (default 0.25: the punch has reached the stack and the ply–ply
contact is active), no output frames. Each rank count runs in its own ``mpirun -n N`` of this
file with ``--worker``; the solver wall time and the per-step breakdown (ns per cell-step and
core, results' ``performance``) are read back. Parallel efficiency = t₁ / (2 t₂).
Writes benchmarks/results/hemisphere_scaling.json and .png. The machine (2 cores) is stated in
the JSON, with the load average before and after: other jobs on it disturb the numbers.
"""

import argparse
import json
import os
import platform
from pathlib import Path

from fenicsx_drape.launch import run_script_on_ranks

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results"


def worker(fraction: float, out: str) -> None:
    """One run on MPI.COMM_WORLD: the first ``fraction`` of the demo's steps."""
    from mpi4py import MPI

    from fenicsx_drape.run import prepare
    from fenicsx_drape.scene import load_scene

    comm = MPI.COMM_WORLD
    # the run is cut by its step count, so the step is kept fixed (the demo lowers it first
    # at t = 0.113 s, after the part measured here)
    scene = load_scene(ROOT / "demos" / "hemisphere.toml",
                       ["output.frames=0", "solver.progress_interval=0.0",
                        "solver.adaptive_time_step=false"])
    solver = prepare(scene, comm, log=lambda *a, **k: None)
    total = solver.dt_info["steps"]
    solver.dt_info["steps"] = int(round(fraction * total))
    r = solver.run()
    if comm.rank == 0:
        with open(out, "w") as fh:
            json.dump({"ranks": comm.size, "steps": r.steps, "of": total,
                       "solver_wall_time_s": r.wall_time, "performance": r.performance,
                       "energies": r.energies}, fh, indent=1, default=float)


def launch(n: int, fraction: float) -> dict:
    return run_script_on_ranks(n, __file__, ["--worker", "--fraction", fraction],
                               OUT / f"hemisphere_scaling_np{n}.json", cwd=ROOT)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--fraction", type=float, default=0.25)
    p.add_argument("--worker", action="store_true")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    if args.worker:
        worker(args.fraction, args.out)
        return
    load0 = os.getloadavg()
    runs = [launch(n, args.fraction) for n in (1, 2)]
    t1, t2 = runs[0]["solver_wall_time_s"], runs[1]["solver_wall_time_s"]
    eff = t1 / (2.0 * t2)
    res = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "load_before": load0, "load_after": os.getloadavg()},
           "scene": "demos/hemisphere.toml", "fraction": args.fraction, "runs": runs,
           "efficiency_2_ranks": eff}
    with open(OUT / "hemisphere_scaling.json", "w") as fh:
        json.dump(res, fh, indent=1)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].bar(["1 rank", "2 ranks"], [t1, t2], color=["C0", "C1"])
    ax[0].set_ylabel("solver wall time [s]")
    ax[0].set_title(f"hemisphere, first {100 * args.fraction:.0f} % of the stroke: "
                    f"efficiency {100 * eff:.0f} %", fontsize=9)
    keys = sorted(runs[0]["performance"]["breakdown_ns"])
    for i, r in enumerate(runs):
        b = r["performance"]["breakdown_ns"]
        ax[1].bar([k + 0.4 * i for k in range(len(keys))], [b[k] for k in keys], width=0.4,
                  label=f"{r['ranks']} rank(s)")
    ax[1].set_xticks(range(len(keys)))
    ax[1].set_xticklabels(keys, rotation=30, fontsize=7)
    ax[1].set_ylabel("ns per cell-step and core")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(OUT / "hemisphere_scaling.png", dpi=110)
    print(f"hemisphere 1 rank {t1:.1f} s, 2 ranks {t2:.1f} s: efficiency {100 * eff:.1f} %")


if __name__ == "__main__":
    main()
