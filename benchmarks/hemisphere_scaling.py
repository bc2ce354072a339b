"""Strong scaling of the 4-ply hemisphere (contact on) on 1 and 2 MPI ranks.

The scene demos/hemisphere.toml at its own time step and punch speed, cut after the first
``--fraction`` of its steps (default 0.25: the punch has reached the stack and the ply–ply
contact is active), no output frames. Each rank count runs in its own ``mpirun -n N`` of this
file with ``--worker``; the solver wall time and the per-step breakdown (ns per cell-step and
core, results' ``performance``) are read back. Parallel efficiency = t₁ / (2 t₂).
Writes hemisphere_scaling.json and .png into benchmarks/results (``--output DIR``: there). The
machine (2 cores) is stated in the JSON, with the load average before and after: other jobs on
it disturb the numbers. ``--quick``: 30 mm plies, the first 0.3 % of the stroke, one pair, into a
temporary directory (seconds per run: a smoke run of every code path, the ceilings included).

The speed of this machine (a VM) changes by up to 2× from minute to minute, so
``--repeats R`` alternates R one-rank and two-rank runs and reports every pair's efficiency and
their median. Two cores busy are also slower than one: the machine's own ceiling is measured
by running two one-rank workers at the same time (plain processes, no mpirun, which would bind
both to core 0): ceiling = t(one alone) / t(two at once), the throughput two busy cores keep;
the JSON gives the efficiency against it too (``--no-ceiling`` skips it).

That ceiling leaves out what a parallel explicit solver cannot avoid: every step ends with an
exchange, so each step lasts as long as the slower rank's. On this VM the speed of each core
changes by 14–36 % (coefficient of variation) from one millisecond-long step to the next, the
two cores independently (a fixed numba loop pinned to each core, and the solver's cell passes
on a fixed state, 2026-12-20), and the slower of two such cores is slower than either on
average. The **lock-step ceiling** measures
it with the solver's own work: ``mpirun -n 2`` of the one-rank run, each rank solving the whole
scene alone (on MPI.COMM_SELF) and the two meeting at a barrier after every step. A code that
divided the work exactly in two, with one exchange per step and no other cost, would show
t(one alone) / t(lock step) here.
"""

import argparse
import json
import os
import platform
import statistics
import tempfile
from pathlib import Path

from fenicsx_drape.launch import run_script_on_ranks

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results"
QUICK = {"size": 30.0, "fraction": 0.003, "repeats": 1}


class _Barrier:
    """A solver step hook (ExplicitSolver.run): all ranks of ``comm`` meet after every step."""

    def __init__(self, comm):
        self.comm = comm

    def start(self, solver):
        self.comm.Barrier()

    def __call__(self, solver, sampled):
        self.comm.Barrier()


def worker(fraction: float, out: str, lockstep: bool = False, size=None) -> None:
    """One run on MPI.COMM_WORLD: the first ``fraction`` of the demo's steps. ``lockstep``:
    every rank runs the whole scene alone (MPI.COMM_SELF), all ranks meeting after each step.
    ``size``: every ply's lattice size (mm; None: the demo's)."""
    from mpi4py import MPI

    from fenicsx_drape.run import prepare
    from fenicsx_drape.scene import load_scene

    world = MPI.COMM_WORLD
    comm = MPI.COMM_SELF if lockstep else world
    # the run is cut by its step count, so the step is kept fixed (the demo lowers it first
    # at t = 0.113 s, after the part measured here)
    path = ROOT / "demos" / "hemisphere.toml"
    sets = ["output.frames=0", "solver.progress_interval=0.0", "solver.adaptive_time_step=false"]
    if size is not None:
        sets += [f"ply.{k}.mesh.size={size}" for k in range(len(load_scene(path).plies))]
    solver = prepare(load_scene(path, sets), comm, log=lambda *a, **k: None)
    total = solver.dt_info["steps"]
    solver.dt_info["steps"] = max(1, int(round(fraction * total)))
    r = solver.run(step_hook=_Barrier(world) if lockstep else None)
    if world.rank == 0:
        with open(out, "w") as fh:
            json.dump({"ranks": world.size, "lockstep": lockstep, "steps": r.steps, "of": total,
                       "solver_wall_time_s": r.wall_time, "performance": r.performance,
                       "energies": r.energies}, fh, indent=1, default=float)


def size_args(size) -> list:
    return [] if size is None else ["--size", size]


def launch(n: int, fraction: float, out_dir: Path, lockstep: bool = False, size=None) -> dict:
    extra, name = (["--lockstep"], "lockstep") if lockstep else ([], f"np{n}")
    return run_script_on_ranks(n, __file__, ["--worker", "--fraction", fraction, *extra,
                                             *size_args(size)],
                               out_dir / f"hemisphere_scaling_{name}.json", cwd=ROOT)


def two_at_once(fraction: float, out_dir: Path, size=None) -> list:
    """Two one-rank workers started together (plain processes, the OS puts them on the two
    cores): their results, each with ``process_wall_time_s``."""
    import subprocess
    import sys
    import time

    from fenicsx_drape.launch import mpirun_environment

    _, env = mpirun_environment()
    outs = [out_dir / f"hemisphere_scaling_pair{i}.json" for i in range(2)]
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker",
                               "--fraction", str(fraction), "--out", str(o),
                               *map(str, size_args(size))], env=env, cwd=ROOT)
             for o in outs]
    for pr in procs:
        if pr.wait() != 0:
            raise RuntimeError(f"hemisphere_scaling: a concurrent one-rank worker failed ({pr.args})")
    rows = [json.loads(o.read_text()) for o in outs]
    for r in rows:
        r["process_wall_time_s"] = time.perf_counter() - t0
    return rows


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="hemisphere_scaling_")) if args.quick else OUT


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fraction", type=float, default=None,
                   help="share of the demo's steps run (0.25; --quick 0.003)")
    p.add_argument("--repeats", type=int, default=None,
                   help="one-rank/two-rank pairs, alternating (the median efficiency is "
                        "reported; 3, --quick 1)")
    p.add_argument("--quick", action="store_true",
                   help="30 mm plies, 0.3 %% of the stroke, one pair (a smoke run)")
    p.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                    "--quick: a temporary one)")
    p.add_argument("--size", type=float, default=None,
                   help="every ply's lattice size (mm; the demo's, --quick 30)")
    p.add_argument("--no-ceiling", action="store_true",
                   help="skip the two one-rank runs at once (the machine's own ceiling)")
    p.add_argument("--worker", action="store_true")
    p.add_argument("--lockstep", action="store_true", help="(worker) the lock-step ceiling run")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    defaults = QUICK if args.quick else {"size": None, "fraction": 0.25, "repeats": 3}
    for key in defaults:
        if getattr(args, key) is None:
            setattr(args, key, defaults[key])
    if args.worker:
        worker(args.fraction, args.out, args.lockstep, args.size)
        return
    if args.repeats < 1:
        p.error("--repeats must be at least 1")
    out_dir = output_dir(args)
    out_dir.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()
    pairs = []
    for _ in range(args.repeats):
        pairs.append([launch(n, args.fraction, out_dir, size=args.size) for n in (1, 2)])
    effs = [a["solver_wall_time_s"] / (2.0 * b["solver_wall_time_s"]) for a, b in pairs]
    eff = statistics.median(effs)
    runs = pairs[effs.index(min(effs, key=lambda e: abs(e - eff)))]   # the pair nearest the median
    t1, t2 = runs[0]["solver_wall_time_s"], runs[1]["solver_wall_time_s"]
    res = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "load_before": load0},
           "scene": "demos/hemisphere.toml", "fraction": args.fraction,
           "mesh_size_mm": args.size, "quick": args.quick, "runs": runs,
           "efficiency_2_ranks": eff, "efficiency_every_pair": effs,
           "wall_time_every_pair_s": [[a["solver_wall_time_s"], b["solver_wall_time_s"]]
                                      for a, b in pairs]}
    ceiling = None
    if not args.no_ceiling:
        alone = launch(1, args.fraction, out_dir, size=args.size)
        both = two_at_once(args.fraction, out_dir, args.size)
        t_both = [r["solver_wall_time_s"] for r in both]
        ceiling = alone["solver_wall_time_s"] / (sum(t_both) / 2.0)
        res["machine_ceiling"] = {
            "one_rank_alone_s": alone["solver_wall_time_s"], "two_one_rank_runs_at_once_s": t_both,
            "ceiling": ceiling, "efficiency_against_the_ceiling": eff / ceiling}
        locked = launch(2, args.fraction, out_dir, lockstep=True, size=args.size)
        lock_ceiling = alone["solver_wall_time_s"] / locked["solver_wall_time_s"]
        res["lockstep_ceiling"] = {
            "one_rank_alone_s": alone["solver_wall_time_s"],
            "two_whole_runs_in_lock_step_s": locked["solver_wall_time_s"],
            "ceiling": lock_ceiling, "efficiency_against_the_ceiling": eff / lock_ceiling}
    res["machine"]["load_after"] = os.getloadavg()
    with open(out_dir / "hemisphere_scaling.json", "w") as fh:
        json.dump(res, fh, indent=1)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].bar(["1 rank", "2 ranks"], [t1, t2], color=["C0", "C1"])
    ax[0].set_ylabel("solver wall time [s]")
    title = (f"hemisphere, first {100 * args.fraction:.0f} % of the stroke: "
             f"efficiency {100 * eff:.0f} %")
    if args.repeats > 1:
        title += f" (median of {args.repeats})"
    if ceiling is not None:
        title += (f"\nceilings: {100 * ceiling:.0f} % (two 1-rank runs at once), "
                  f"{100 * lock_ceiling:.0f} % (the same in lock step)")
    ax[0].set_title(title, fontsize=8)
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
    fig.savefig(out_dir / "hemisphere_scaling.png", dpi=110)
    line = (f"hemisphere 1 rank {t1:.1f} s, 2 ranks {t2:.1f} s: efficiency {100 * eff:.1f} %"
            + (f" (pairs: {', '.join(f'{100 * e:.1f}' for e in effs)} %)" if len(effs) > 1 else ""))
    if ceiling is not None:
        line += (f"; machine ceiling {100 * ceiling:.1f} %, against it {100 * eff / ceiling:.1f} %"
                 f"; lock-step ceiling {100 * lock_ceiling:.1f} %, against it "
                 f"{100 * eff / lock_ceiling:.1f} %")
    print(line)


if __name__ == "__main__":
    main()
