"""Command line: ``fenicsx-drape run SCENE.toml``, ``check SCENE.toml``, ``post RESULT_DIR``.

    fenicsx-drape run SCENE.toml [--output DIR] [--set key=value ...]
    fenicsx-drape check SCENE.toml [--set key=value ...]
    fenicsx-drape post RESULT_DIR [--output DIR] [--wrinkle-radius MM] [--wrinkle-threshold MM]
    mpirun -n 2 fenicsx-drape run SCENE.toml

``post`` reads a finished result directory (results.json + ply XDMF/HDF5) and writes PNGs
(shear maps, draw-in, punch force, meridians, wrinkles) and postprocess.json into
RESULT_DIR/post (fenicsx_drape/postprocess.py); serial, no dolfinx needed.

Exit codes: 0 done, 2 bad scene or input, 3 the run failed (unstable, diverged).
"""

from __future__ import annotations

import argparse
import sys

from mpi4py import MPI


def _parser():
    p = argparse.ArgumentParser(prog="fenicsx-drape", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    for name, helptext in (("run", "run a scene and write its results"),
                           ("check", "validate a scene, mesh it and report the time step")):
        s = sub.add_parser(name, help=helptext)
        s.add_argument("scene", help="scene file (TOML, shared/DESIGN.md §10)")
        s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scene key by its dotted path, e.g. solver.end_time=0.01")
        if name == "run":
            s.add_argument("--output", "-o", default=None, help="output directory")
            s.add_argument("--quiet", "-q", action="store_true", help="no progress lines")
    s = sub.add_parser("post", help="plots and summary of a finished run (RESULT_DIR/post)")
    s.add_argument("result_dir", help="directory with results.json and the ply XDMF files")
    s.add_argument("--output", "-o", default=None, help="output directory (default RESULT_DIR/post)")
    s.add_argument("--wrinkle-radius", type=float, default=None, metavar="MM",
                   help="fit radius of the wrinkle indicator (default 4 mesh steps)")
    s.add_argument("--wrinkle-threshold", type=float, default=0.5, metavar="MM",
                   help="amplitude above which the wrinkled area is counted (default 0.5 mm)")
    s.add_argument("--quiet", "-q", action="store_true", help="no summary line")
    return p


def _post(args, log) -> int:
    from .postprocess import ResultError, postprocess
    try:
        postprocess(args.result_dir, out_dir=args.output, wrinkle_radius=args.wrinkle_radius,
                    wrinkle_threshold=args.wrinkle_threshold, log=log)
    except (ResultError, OSError) as exc:
        print(f"fenicsx-drape: error: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    comm = MPI.COMM_WORLD
    rank0 = comm.rank == 0
    quiet = getattr(args, "quiet", False)

    def log(*a, **k):
        if rank0 and not quiet:
            print(*a, **k)
            sys.stdout.flush()

    if args.command == "post":
        return _post(args, log) if rank0 else 0
    from .scene import SceneError, load_scene
    from .solver import SolverError
    try:
        scene = load_scene(args.scene, args.overrides)
        if args.command == "check":
            from .run import prepare
            solver = prepare(scene, comm, log)
            info = solver.dt_info
            cells = sum(comm.allreduce(st.ply.cell_dofs.shape[0]) for st in solver.plies)
            log(f"{scene.path}: ok — {len(scene.plies)} ply(ies), {cells} cells, "
                f"{len(scene.clamps)} clamp(s), {len(scene.probes)} probe(s); time step "
                f"{info['time_step']:.4g} s ({info['steps']} steps, critical {info['critical']:.4g} s)")
            return 0
        from .run import run_scene
        run_scene(scene, output=args.output, comm=comm, log=log)
        return 0
    except (SceneError, FileNotFoundError) as exc:
        if rank0:
            print(f"fenicsx-drape: error: {exc}", file=sys.stderr)
        return 2
    except SolverError as exc:
        if rank0:
            print(f"fenicsx-drape: run failed: {exc}", file=sys.stderr)
        return 3
    except (ValueError, OSError) as exc:
        if rank0:
            print(f"fenicsx-drape: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
