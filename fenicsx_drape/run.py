"""One scene, one run: build the model, step it, write the results (the Python API).

    from fenicsx_drape.run import run_scene
    results = run_scene("demos/bias_extension.toml", overrides=["solver.end_time=0.05"])

Returns the results.json dictionary (docs/scene-format.md) on every rank.

Checkpoints (checkpoint.py): every ``output.checkpoint_every`` steps, every
``output.checkpoint_interval`` seconds of wall time and on SIGINT/SIGTERM
(then :class:`checkpoint.RunInterrupted` is raised) the state goes to DIR/checkpoint.h5;
``run_scene(..., restart=PATH)`` continues from one. A finished run removes DIR/checkpoint.h5.
On a health breach (SolverError in the step loop) the last good state is written to
DIR.failed/ (checkpoint.h5, one XDMF frame per ply, failure.txt) before the error goes on.
"""

from __future__ import annotations

import time
from pathlib import Path

import os
import shutil

from mpi4py import MPI

from fenicsx_drape.output import checkpoint

from fenicsx_drape import compat
from fenicsx_drape.model.build import (build_clamps, build_edge_moments, build_plies, build_probes, build_tools,
                    check_tool_clearance)
from fenicsx_drape.model.placement import place_plies
from fenicsx_drape.output.frames import FrameWriter, commit_staging, discard_staging, staging_directory
from fenicsx_drape.output.jsonfile import write_json_atomic
from fenicsx_drape.scene import Scene, ToolingSpec, load_scene
from fenicsx_drape.errors import SolverError
from fenicsx_drape.solver.loop import ExplicitSolver
from fenicsx_drape.solver.tension_step import with_tension_in_state


def prepare(scene: Scene, comm=MPI.COMM_WORLD, log=print, n_frames=0,
            out_dir=None) -> ExplicitSolver:
    """Mesh, distribute and set up the solver for a scene (no output, no stepping)."""
    scene = place_plies(scene)
    plies = build_plies(scene, comm, log)
    clamps = build_clamps(scene, plies, comm)
    probes = build_probes(scene, plies, comm)
    moments = build_edge_moments(scene, plies, comm)
    tools = build_tools(scene, comm, out_dir, log)
    check_tool_clearance(scene, plies, tools, comm)
    thickness = [scene.materials[p.material].thickness for p in scene.plies]
    return ExplicitSolver(comm, plies, clamps, scene.gravity, scene.solver, probes=probes,
                          n_frames=n_frames, log=log, edge_moments=moments, tools=tools,
                          contact_spec=scene.contact,
                          tool_friction=(scene.tooling or ToolingSpec).tool_friction,
                          thickness=thickness)


def run_scene(scene, overrides=(), output=None, comm=MPI.COMM_WORLD, log=None,
              restart=None, stop_at=0) -> dict:
    """Run a scene (a path or a :class:`Scene`) and write its results; returns results.json.
    ``restart``: a checkpoint file of this scene to continue from (same number of ranks);
    ``stop_at``: write a checkpoint after this step and stop (RunInterrupted; 0: never)."""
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
    flag = checkpoint.SignalFlag()
    with checkpoint.signals_to_flag(flag):
        solver = prepare(scene, comm, log, n_frames=scene.output.frames, out_dir=out_dir)
        scene_id = checkpoint.scene_hash(scene)
        ckpt = checkpoint.read(restart, comm, solver, scene_id) if restart else None
        if ckpt is not None:
            log(f"restart from {restart}: step {ckpt.meta['step']} of {ckpt.meta['steps']}, "
                f"t = {ckpt.meta['time']:.6g} s, {len(ckpt.frame_times)} frame(s) so far")
        stage = staging_directory(out_dir, comm)
        writer = None
        try:
            if scene.output.frames:
                replay = zip(ckpt.frame_times, ckpt.frames) if ckpt is not None else ()
                writer = FrameWriter(comm, solver, stage, scene.output.fields, replay=replay)
            hook = checkpoint.StepHook(comm, solver, scene_id, out_dir / checkpoint.CHECKPOINT_NAME,
                                       scene.output.checkpoint_every, writer, flag, stop_at,
                                       scene.output.checkpoint_interval, log)
            try:
                result = solver.run(writer, step_hook=hook, restart=ckpt)
            except SolverError as exc:
                if writer is not None:
                    writer.close()
                    writer = None
                try:
                    where = save_failure(solver, hook, out_dir, scene, exc, comm)
                except (OSError, checkpoint.CheckpointError) as exc2:
                    raise SolverError(f"{exc}\n(the last good state could not be saved: "
                                      f"{exc2})") from None
                raise SolverError(f"{exc}\nthe last good state (step {hook.snapshot.step}) is in "
                                  f"{where}/ (checkpoint.h5, XDMF frame, failure.txt)") from None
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
    data.update(result.terms)          # the terms' own entries ("contact")
    if result.contact is not None:
        data["tool_forces"] = {name: {"time": result.history["time"],
                                      "displacement": h["displacement"], "force": h["force"]}
                               for name, h in result.history["tools"].items()}
    if comm.rank == 0:
        write_json_atomic(out_dir / "results.json", data)
        # a finished run needs no checkpoint (and the directory looks like an uninterrupted run's)
        (out_dir / checkpoint.CHECKPOINT_NAME).unlink(missing_ok=True)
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


def save_failure(solver, hook, out_dir: Path, scene: Scene, exc, comm) -> Path:
    """After a health breach: the last good state (checkpoint.h5), its XDMF frame and the
    message into ``DIR.failed/`` (staged, then renamed: never half-written). Returns the path."""
    failed = out_dir.with_name(out_dir.name + ".failed")
    stage = failed.with_name(failed.name + ".partial")
    if comm.rank == 0:
        shutil.rmtree(stage, ignore_errors=True)
        stage.mkdir(parents=True)
    comm.barrier()
    step = hook.save_last_good(solver, stage / checkpoint.CHECKPOINT_NAME)
    frame = FrameWriter(comm, solver, stage, scene.output.fields)
    with_tension_in_state(frame, solver.implicit)(solver, solver.time)
    frame.close()
    if comm.rank == 0:
        (stage / "failure.txt").write_text(
            f"{exc}\n\nlast good state: step {step}, t = {solver.time:.9g} s "
            f"(checkpoint.h5, one XDMF frame per ply)\n"
            f"continue from it (e.g. with a relaxed limit: the health limits are not part of "
            f"the scene hash): fenicsx-drape run {scene.path} --restart "
            f"{failed / checkpoint.CHECKPOINT_NAME}\n")
        shutil.rmtree(failed, ignore_errors=True)
        os.replace(stage, failed)
    comm.barrier()
    return failed
