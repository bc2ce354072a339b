"""One scene, one run: build the model, step it, write the results (the Python API).

    from fenicsx_drape.run import run_scene
    results = run_scene("demos/bias_extension.toml", overrides=["solver.end_time=0.05"])

Returns the results.json dictionary (DESIGN §10) on every rank.
"""

from __future__ import annotations

import time
from pathlib import Path

from mpi4py import MPI

from . import compat
from .model import build_clamps, build_edge_moments, build_plies, build_probes, build_tools
from .output import FrameWriter, commit_staging, discard_staging, staging_directory, write_json_atomic
from .scene import Scene, load_scene
from .solver import ExplicitSolver


def prepare(scene: Scene, comm=MPI.COMM_WORLD, log=print, n_frames=0,
            out_dir=None) -> ExplicitSolver:
    """Mesh, distribute and set up the solver for a scene (no output, no stepping)."""
    plies = build_plies(scene, comm, log)
    clamps = build_clamps(scene, plies, comm)
    probes = build_probes(scene, plies, comm)
    moments = build_edge_moments(scene, plies, comm)
    tools = build_tools(scene, comm, out_dir, log)
    thickness = [scene.materials[p.material].thickness for p in scene.plies]
    return ExplicitSolver(comm, plies, clamps, scene.gravity, scene.solver, probes=probes,
                          n_frames=n_frames, log=log, edge_moments=moments, tools=tools,
                          contact_spec=scene.contact,
                          tool_friction=scene.tooling.tool_friction if scene.tooling else 0.2,
                          thickness=thickness)


def run_scene(scene, overrides=(), output=None, comm=MPI.COMM_WORLD, log=None) -> dict:
    """Run a scene (a path or a :class:`Scene`) and write its results; returns results.json."""
    if log is None:
        log = print if comm.rank == 0 else (lambda *a, **k: None)
    if not isinstance(scene, Scene):
        scene = load_scene(scene, overrides)
    t_start = time.perf_counter()
    out_dir = Path(output or scene.output.directory)
    if comm.rank == 0:
        stale = out_dir / "results.json"
        if stale.exists():
            stale.unlink()     # a failed run (even in prepare) must not leave an old result
    solver = prepare(scene, comm, log, n_frames=scene.output.frames, out_dir=out_dir)
    stage = staging_directory(out_dir, comm)
    writer = None
    try:
        writer = FrameWriter(comm, solver, stage, scene.output.fields) if scene.output.frames else None
        result = solver.run(writer)
        if writer is not None:
            writer.close()
            writer = None
    except BaseException:
        if writer is not None:
            writer.close()
        discard_staging(stage, comm)
        raise
    commit_staging(stage, out_dir, comm)
    data = {
        "scene": scene.name, "scene_file": scene.path, "dolfinx": compat.DOLFINX_VERSION,
        "ranks": comm.size, "steps": result.steps, "time_step": result.time_step,
        "time_step_info": result.time_step_info, "end_time": scene.solver.end_time,
        "wall_time_s": time.perf_counter() - t_start, "solver_wall_time_s": result.wall_time,
        "probes": result.probes, "reactions": result.reactions, "energies": result.energies,
        "history": result.history, "performance": result.performance,
        "plies": {st.ply.name: {"degree": st.ply.degree,
                                "cells": comm.allreduce(st.ply.cell_dofs.shape[0]),
                                "nodes": comm.allreduce(st.ply.n_owned)} for st in solver.plies},
        "outputs": [f"{st.ply.name}.xdmf" for st in solver.plies] if scene.output.frames else [],
    }
    if result.contact is not None:
        data["contact"] = result.contact
        data["tool_forces"] = {name: {"time": result.history["time"],
                                      "displacement": h["displacement"], "force": h["force"]}
                               for name, h in result.history["tools"].items()}
    if comm.rank == 0:
        write_json_atomic(out_dir / "results.json", data)
        e = result.energies
        log(f"done: {result.steps} steps in {result.wall_time:.1f} s "
            f"({result.performance['ns_per_element_step']:.0f} ns per element-step); "
            f"energy balance error {100 * e['balance_error']:.3f} %; results in {out_dir}")
        if result.contact is not None:
            c = result.contact
            ku = c["kinetic_internal_ratio_max"]
            log(f"contact: max penetration {c['max_penetration']:.3g} mm, active nodes "
                f"{c['active_tool_nodes']} (tools) {c['active_ply_nodes']} (ply-ply), friction "
                f"dissipation {c['friction_dissipation']:.4g} N·mm; max K/U (second half) "
                + (f"{100 * ku:.2f} %" if ku is not None else "n/a")
                + (" WARNING: above 5 %, inertia pollutes the result" if ku and ku > 0.05 else ""))
    return data
