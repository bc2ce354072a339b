"""Command line: ``fenicsx-drape run | check | post | export | flat-pattern | fit`` (README).

    fenicsx-drape run SCENE.toml [--output DIR] [--set key=value ...] [--restart CHECKPOINT.h5]
                             [--stop-at STEP]
    fenicsx-drape check SCENE.toml [--set key=value ...]
    fenicsx-drape post RESULT_DIR [--output DIR] [--wrinkle-radius MM] [--wrinkle-threshold MM]
    fenicsx-drape export RESULT_DIR --format F [--output DIR]
                         [--onto PART_MESH [--tolerance MM] [--allow-unmapped]]
    fenicsx-drape flat-pattern RESULT_DIR (--radius R [--centre X Y] | --trim OUTLINE.dxf|CSV)
                         [--ply NAME] [--output DIR]
    fenicsx-drape fit shear --bias-extension CSV --length H --width W [--degree N | --table]
    fenicsx-drape fit bending --peirce CSV | --profile CSV --areal-density RHO
    mpirun -n 2 fenicsx-drape run SCENE.toml

``post`` reads a finished result directory (results.json + ply XDMF/HDF5) and writes PNGs
(shear maps, draw-in, punch force, meridians, wrinkles) and postprocess.json into
RESULT_DIR/post (fenicsx_drape/post/); serial, no dolfinx needed.

Exit codes: 0 done, 2 bad scene or input (also: a checkpoint that does not fit the run,
unmapped elements of ``export --onto`` without --allow-unmapped),
3 the run failed (unstable, diverged, a health limit; the last good state is in DIR.failed/),
130 / 143 stopped by SIGINT / SIGTERM after writing DIR/checkpoint.h5 (128 + signal number),
4 stopped at --stop-at STEP after writing DIR/checkpoint.h5.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import warnings

from mpi4py import MPI

from fenicsx_drape.fit.arguments import add_fit_parser


def _parser():
    p = argparse.ArgumentParser(prog="fenicsx-drape", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    for name, helptext in (("run", "run a scene and write its results"),
                           ("check", "validate a scene, mesh it and report the time step")):
        s = sub.add_parser(name, help=helptext)
        s.add_argument("scene", help="scene file (TOML, docs/scene-format.md)")
        s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scene key by its dotted path, e.g. solver.end_time=0.01")
        if name == "run":
            s.add_argument("--output", "-o", default=None, help="output directory")
            s.add_argument("--quiet", "-q", action="store_true", help="no progress lines")
            s.add_argument("--restart", default=None, metavar="CHECKPOINT.h5",
                           help="continue from a checkpoint of this scene (same number of "
                                "ranks); the result equals the uninterrupted run's")
            s.add_argument("--stop-at", type=int, default=0, metavar="STEP",
                           help="write a checkpoint after this step and stop (exit 4): run a "
                                "long scene in chunks")
    s = sub.add_parser("post", help="plots and summary of a finished run (RESULT_DIR/post)")
    s.add_argument("result_dir", help="directory with results.json and the ply XDMF files")
    s.add_argument("--output", "-o", default=None, help="output directory (default RESULT_DIR/post)")
    s.add_argument("--wrinkle-radius", type=float, default=None, metavar="MM",
                   help="fit radius of the wrinkle indicator (default 4 mesh steps)")
    s.add_argument("--wrinkle-threshold", type=float, default=0.5, metavar="MM",
                   help="amplitude above which the wrinkled area is counted (default 0.5 mm)")
    s.add_argument("--quiet", "-q", action="store_true", help="no summary line")
    s = sub.add_parser("export", help="draped fibre orientations of the last frame for a "
                                      "structural solver (docs/export.md)")
    s.add_argument("result_dir", help="directory with results.json and the ply XDMF files")
    s.add_argument("--format", "-f", required=True, dest="file_format",
                   choices=("abaqus", "calculix", "lsdyna", "radioss", "nastran", "vtu", "xdmf"))
    s.add_argument("--output", "-o", default=None, help="output directory (default RESULT_DIR/export)")
    s.add_argument("--onto", default=None, metavar="PART_MESH",
                   help="map the plies onto this structural mesh of the part's mid-surface "
                        "(.inp, .msh, .vtu or NASTRAN .bdf/.nas/.dat)")
    s.add_argument("--tolerance", type=float, default=None, metavar="MM",
                   help="largest distance from an element to its ply (default: the stack's "
                        "thickness); farther elements are unmapped (exit 2)")
    s.add_argument("--composite", action="store_true",
                   help="with --onto: one composite section of every ply per element of that "
                        "mesh, its numbers kept (abaqus, calculix, lsdyna, nastran)")
    s.add_argument("--allow-unmapped", action="store_true",
                   help="write the mapped elements and warn about the others instead of exit 2")
    s.add_argument("--quiet", "-q", action="store_true", help="no list of written files")
    s = sub.add_parser("flat-pattern", help="reference outline (DXF, SVG) of the material whose "
                                            "formed xy-projection lies inside a trim circle "
                                            "or polygon (docs/export.md)")
    s.add_argument("result_dir", help="directory with results.json and the ply XDMF files")
    trim = s.add_mutually_exclusive_group(required=True)
    trim.add_argument("--radius", "-r", type=float, default=None, metavar="MM",
                      help="trim radius R: keep |(x, y) - centre| <= R on the formed ply")
    trim.add_argument("--trim", default=None, metavar="OUTLINE.dxf|POINTS.csv",
                      help="trim polygon of the xy-plane (e.g. the part's edge seen along the "
                           "punch axis): one closed outline in a DXF (mm), or a CSV of x, y "
                           "rows (mm) in order around it; keep what lies inside it")
    s.add_argument("--centre", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="with --radius: trim centre in the xy-plane (default 0 0, the punch axis)")
    s.add_argument("--ply", action="append", default=None, metavar="NAME",
                   help="only this ply (repeatable; default every ply)")
    s.add_argument("--output", "-o", default=None, help="output directory (default RESULT_DIR/export)")
    s.add_argument("--quiet", "-q", action="store_true", help="no list of written files")
    add_fit_parser(sub)
    return p


def _flat_pattern(args, log) -> int:
    from fenicsx_drape.export.flat_pattern import TrimCircle, flat_pattern_result, read_trim
    from fenicsx_drape.post.reading import ResultError
    try:
        if args.trim is not None:
            if args.centre is not None:
                raise ValueError("--centre goes with --radius (a --trim polygon is placed by "
                                 "its own coordinates)")
            trim = read_trim(args.trim)
        else:
            trim = TrimCircle(args.radius, tuple(args.centre or (0.0, 0.0)))
        paths = flat_pattern_result(args.result_dir, trim, output=args.output, plies=args.ply)
    except (ResultError, OSError, ValueError) as exc:
        print(f"fenicsx-drape: error: {exc}", file=sys.stderr)
        return 2
    for path in paths:
        log(f"wrote {path}")
    return 0


def _export(args, log) -> int:
    from fenicsx_drape.export.formats import export_result
    from fenicsx_drape.post.reading import ResultError
    from fenicsx_drape.export.mapping import UnmappedWarning
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", UnmappedWarning)
            paths = export_result(args.result_dir, args.file_format, output=args.output,
                                  onto=args.onto, tolerance=args.tolerance,
                                  allow_unmapped=args.allow_unmapped,
                                  composite=args.composite)
    except (ResultError, OSError, ValueError) as exc:
        print(f"fenicsx-drape: error: {exc}", file=sys.stderr)
        return 2
    for w in caught:
        if issubclass(w.category, UnmappedWarning):
            print(f"fenicsx-drape: warning: {w.message}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    for path in paths:
        log(f"wrote {path}")
    return 0


def _fit(args, log) -> int:
    from fenicsx_drape.fit.command import fit_main
    return fit_main(args, log)


def _post(args, log) -> int:
    from fenicsx_drape.post.reading import ResultError
    from fenicsx_drape.post.report import postprocess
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
    if args.command == "export":
        return _export(args, log) if rank0 else 0
    if args.command == "flat-pattern":
        return _flat_pattern(args, log) if rank0 else 0
    if args.command == "fit":
        return _fit(args, log) if rank0 else 0
    from fenicsx_drape.output.checkpoint import RunInterrupted
    from fenicsx_drape.scene import SceneError, load_scene
    from fenicsx_drape.errors import SolverError
    try:
        scene = load_scene(args.scene, args.overrides)
        if args.command == "check":
            from fenicsx_drape.run import prepare
            solver = prepare(scene, comm, log)
            info = solver.dt_info
            cells = sum(comm.allreduce(st.ply.cell_dofs.shape[0]) for st in solver.plies)
            log(f"{scene.path}: ok — {len(scene.plies)} ply(ies), {cells} cells, "
                f"{len(scene.clamps)} clamp(s), {len(scene.probes)} probe(s), "
                f"{len(solver.contact.tools) if solver.contact else 0} tool(s); time step "
                f"{info['time_step']:.4g} s ({info['steps']} steps, critical {info['critical']:.4g} s)")
            return 0
        from fenicsx_drape.run import run_scene
        run_scene(scene, output=args.output, comm=comm, log=log, restart=args.restart,
                  stop_at=args.stop_at)
        return 0
    except RunInterrupted as exc:
        if rank0:
            print(f"fenicsx-drape: {exc}\ncontinue with: {_restart_command(argv, exc.path, comm.size)}",
                  file=sys.stderr)
            sys.stderr.flush()
        return exc.exit_code
    except KeyboardInterrupt:
        # a second SIGINT/SIGTERM before the end of the step: no checkpoint
        if rank0:
            print("fenicsx-drape: stopped at once (second signal): no checkpoint written",
                  file=sys.stderr)
        return 130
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


def _restart_command(argv, path, ranks: int) -> str:
    """The command line that continues an interrupted run from ``path``."""
    args = list(sys.argv[1:] if argv is None else argv)
    for opt in ("--restart", "--stop-at"):
        if opt in args:
            i = args.index(opt)
            del args[i:i + 2]
        args = [a for a in args if not a.startswith(opt + "=")]
    prefix = f"mpirun -n {ranks} " if ranks > 1 else ""
    return prefix + shlex.join(["fenicsx-drape", *args, "--restart", str(path)])


if __name__ == "__main__":
    sys.exit(main())
