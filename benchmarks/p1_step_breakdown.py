"""Where one explicit step of the P1 single-ply hemisphere goes, part by part, in ns per
triangle-step.

The scene is demos/hemisphere_1ply.toml on the P1 lattice at 5 mm (7200 triangles) with the
rotation-free yarn bending (docs/method.md §4c) and tool contact on. It is run to the state after
its first ``--fraction`` of steps (default 0.25: the punch in the ply, the holder and die
contact active), one rank; then, in ``--rounds`` interleaved rounds of ``--repeats`` calls
(CPU time of this process, time.process_time; the median over the rounds is reported, its
spread too), each part is timed **alone**, on that state (put back after each part, so that
every round starts from the same state):

- ``law``: the fibre-frame law alone (:func:`material.update_block` over as many blocks of 48
  points as the ply has points; docs/method.md §3);
- ``membrane force alone``: the P1 internal force without the law, f_i += w (F S) ∇φ_i with F
  gathered from the nodes and the stored S (a loop of this file, the same arithmetic and
  scatter as the membrane pass less the law);
- ``membrane pass``: the membrane term's cell pass as the solver calls it (the law and the
  force fused, physics/membrane.py), and its array zeroed;
- ``yarn bending pass``: the bending term's pass over the hinges (physics/yarn_bending.py:
  curvature, moment update, force) with its arrays zeroed and its halo exchanges;
- ``ghost exchanges``: the step's three ghost updates (solver.loop), no-ops on one rank;
- ``sum of the forces``: f_int = membrane + bending, and the external forces;
- ``contact``: the contact term's passes at the state (tool–ply penalty and friction), its
  search counted apart; ``contact search, one rebuild``: the tool lists rebuilt once;
- ``tools' motion``: the contact term's ``advance_time``;
- ``update``: the integrator (central differences, clamps, energy and work increments);
- ``empty-term step``: the solver's own step (:meth:`ExplicitSolver.advance`) with every
  term's calls and the integrator replaced by functions that return at once: the Python of
  the loop itself;
- ``step``: the solver's own step, whole; ``sample``: one history sample (health checks, the
  sample, the stable-step re-estimate), and it per step at the run's sampling density;
- ``output``: one XDMF frame, per frame, and per step at the demo's 10 frames.

Besides, the solver's own steps are timed call by call (every call through the term interface,
as benchmarks/hemisphere_step_breakdown.py does), so that those parts add up to the step.

Writes p1_step_breakdown.json and .png into benchmarks/results (``--output DIR``: there).
Run: ``.venv/bin/python benchmarks/p1_step_breakdown.py`` (≈ 2 min on one core);
``--quick``: a 15 mm lattice, 2 % of the stroke, 2 rounds of 3 calls, into a temporary
directory (seconds: a smoke run of every code path). Speed is measured here, never asserted in
a test. After an edit of physics/material.py, remove benchmarks/__pycache__: ``law_passes``
(hemisphere_step_breakdown.py) has the law compiled into it, and numba's cache of it is not
renewed when the law's file changes (the ``law`` row would time the law before the edit).
"""

import argparse
import copy
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hemisphere_step_breakdown import (CallTimer, contact_state, instrument,  # noqa: E402
                                       law_block_of, law_passes, put_back)

from fenicsx_drape import compat  # noqa: E402
from fenicsx_drape.output.checkpoint import collect_state, restore_state  # noqa: E402
from fenicsx_drape.physics.material import LAW_BLOCK  # noqa: E402
from fenicsx_drape.solver import loop  # noqa: E402
from fenicsx_drape.solver.history import History, sample_interval  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results"
SCENE = ROOT / "demos" / "hemisphere_1ply.toml"
TARGET_NS = 100.0           # the project's target: whole step ≤ 100 ns per triangle-step
FULL = {"size": 5.0, "fraction": 0.25, "repeats": 50, "rounds": 7}
QUICK = {"size": 15.0, "fraction": 0.02, "repeats": 3, "rounds": 2}


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def membrane_force_alone(x, cell_dofs, dNdX, wdet, S, f):
    """f_i += w (F S) ∇φ_i at every point of the owned cells, F = Σ_i x_i ⊗ ∇φ_i from the
    nodes and S the stored resultant (the membrane pass less the law)."""
    n_cells, n_q, n_dofs = dNdX.shape[0], dNdX.shape[1], dNdX.shape[2]
    loc = np.zeros(3 * n_dofs)
    for c in range(n_cells):
        for q in range(n_q):
            f00 = f01 = f10 = f11 = f20 = f21 = 0.0
            for i in range(n_dofs):
                d = 3 * cell_dofs[c, i]
                gx = dNdX[c, q, i, 0]
                gy = dNdX[c, q, i, 1]
                f00 += x[d] * gx
                f01 += x[d] * gy
                f10 += x[d + 1] * gx
                f11 += x[d + 1] * gy
                f20 += x[d + 2] * gx
                f21 += x[d + 2] * gy
            p = c * n_q + q
            w = wdet[c, q]
            s11, s22, s12 = S[p, 0], S[p, 1], S[p, 2]
            q00 = w * (f00 * s11 + f01 * s12)
            q01 = w * (f00 * s12 + f01 * s22)
            q10 = w * (f10 * s11 + f11 * s12)
            q11 = w * (f10 * s12 + f11 * s22)
            q20 = w * (f20 * s11 + f21 * s12)
            q21 = w * (f20 * s12 + f21 * s22)
            for i in range(n_dofs):
                gx = dNdX[c, q, i, 0]
                gy = dNdX[c, q, i, 1]
                loc[3 * i] += q00 * gx + q01 * gy
                loc[3 * i + 1] += q10 * gx + q11 * gy
                loc[3 * i + 2] += q20 * gx + q21 * gy
        for i in range(n_dofs):
            d = 3 * cell_dofs[c, i]
            for j in range(3):
                f[d + j] += loc[3 * i + j]
                loc[3 * i + j] = 0.0


def snapshot(solver):
    """A copy of the solver's state between two steps (checkpoint.collect_state)."""
    return {k: copy.deepcopy(np.asarray(v)) for k, v in collect_state(solver).items()}


class Quiet:
    """Replace methods of objects by functions returning a fixed value (the empty-term step);
    :meth:`undo` puts them back."""

    def __init__(self):
        self.done = []

    def set(self, obj, name, value=None):
        had = name in vars(obj)
        self.done.append((obj, name, getattr(obj, name), had))
        setattr(obj, name, lambda *a, **k: value)

    def undo(self):
        for obj, name, fn, had in reversed(self.done):
            if had:
                setattr(obj, name, fn)
            else:
                delattr(obj, name)
        self.done = []


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="p1_step_breakdown_")) if args.quick else OUT


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fraction", type=float, default=None,
                   help="run this share of the stroke's steps first (0.25; --quick 0.02)")
    p.add_argument("--repeats", type=int, default=None, help="calls per round (50; --quick 3)")
    p.add_argument("--rounds", type=int, default=None, help="rounds (7; --quick 2)")
    p.add_argument("--size", type=float, default=None, help="lattice spacing, mm (5; --quick 15)")
    p.add_argument("--quick", action="store_true",
                   help="15 mm lattice, 2 %% of the stroke, 2 rounds of 3 calls (a smoke run)")
    p.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                     "--quick: a temporary one)")
    args = p.parse_args()
    d = QUICK if args.quick else FULL
    size = d["size"] if args.size is None else args.size
    fraction = d["fraction"] if args.fraction is None else args.fraction
    repeats = d["repeats"] if args.repeats is None else args.repeats
    rounds = d["rounds"] if args.rounds is None else args.rounds
    out = output_dir(args)

    from mpi4py import MPI

    from fenicsx_drape.output.frames import FrameWriter
    from fenicsx_drape.run import prepare
    from fenicsx_drape.scene import load_scene

    comm = MPI.COMM_SELF
    demo_output = load_scene(SCENE).output
    frames_demo, fields = demo_output.frames, demo_output.fields
    sets = [f"ply.0.mesh.size={size}", "ply.0.mesh.degree=1", "output.frames=0",
            "solver.progress_interval=0.0", "solver.adaptive_time_step=false"]
    scene = load_scene(SCENE, sets)
    solver = prepare(scene, comm, log=lambda *a, **k: None)
    total = solver.dt_info["steps"]
    history_points = scene.solver.history_points
    solver.dt_info["steps"] = max(1, int(round(fraction * total)))
    t0 = time.perf_counter()
    r = solver.run()
    run_wall = time.perf_counter() - t0
    st = solver.plies[0]
    contact = solver.contact
    membrane, bending = st.term("membrane"), st.term("bending")
    n_cells = st.ply.cell_dofs.shape[0]
    per = 1e9 / n_cells                                       # s per call → ns per cell-step
    print(f"state after {r.steps} of {total} steps ({run_wall:.0f} s), {n_cells} triangles, "
          f"{len(bending.hinges) if bending is not None else 0} hinges", flush=True)

    blocks = [(law_block_of(s), -(-s.ply.n_points // LAW_BLOCK), s) for s in solver.plies]

    def law():
        for b, n, s in blocks:
            law_passes(b, n, s.ply.a1[0], s.ply.a1[1], s.ply.a2[0], s.ply.a2[1], s.params,
                       s.c12_data, 0.0, 0.0, 0.0)

    f_alone = np.zeros_like(st.f_int)

    def force_alone():
        f_alone[:] = 0.0
        membrane_force_alone(st.ply.x, st.ply.cell_dofs, st.ply.dNdX, st.ply.wdet, st.S, f_alone)

    def ghosts():
        solver.ghost_positions.forward()
        solver.ghost_fields.forward()
        solver.ghost_forces.reverse_add()

    def sums():
        st.sum_forces()
        st.external_force()

    def contact_passes():
        for call in ("set_time", "cell_pass", "facet_pass", "force"):
            getattr(contact, call)(*((solver.time,) if call == "set_time" else ()))

    def rebuild():
        contact.tool_lists = [None] * len(solver.plies)
        contact.evaluate()

    def tools_motion():
        contact.advance_time(solver.time, solver.dt)

    def update():
        loop.advance_plies(solver.plies, solver.clamps, solver.time + solver.dt, solver.dt,
                           solver.dt, solver.spec.damping, solver.energy_acc, solver.work,
                           solver.projections)

    alone = {"law": law, "membrane force alone": force_alone,
             "membrane pass": membrane.cell_pass, "ghost exchanges": ghosts,
             "sum of the forces": sums, "update": update}
    if bending is not None:
        alone["yarn bending pass"] = bending.cell_pass
    if contact is not None:
        alone["contact"] = contact_passes
        alone["tools' motion"] = tools_motion

    for fn in alone.values():                                # compile, warm
        fn()
    solver.advance()
    state = snapshot(solver)
    saved_contact = (contact_state(contact), contact.step) if contact is not None else None

    def put_state_back():
        restore_state(solver, copy.deepcopy(state))
        if saved_contact is not None:
            put_back(saved_contact[0], contact, saved_contact[1])

    times = defaultdict(list)
    timer = CallTimer()
    quiet = Quiet()
    for _ in range(rounds):
        # each part alone, on the same state
        for name, fn in alone.items():
            put_state_back()
            search = contact.search_time if contact is not None else 0.0
            t = time.process_time()
            for _ in range(repeats):
                fn()
            spent = time.process_time() - t
            if name == "contact":
                searched = contact.search_time - search
                spent -= searched
                times["contact search (in the passes)"].append(searched / repeats * per)
            times[name].append(spent / repeats * per)
        if contact is not None:
            put_state_back()
            search = contact.search_time
            rebuild()
            times["contact search, one rebuild"].append((contact.search_time - search) * per)
        # the empty-term step: every term's calls and the integrator return at once
        put_state_back()
        for s in solver.plies:
            for term in s.terms:
                for call in ("set_time", "cell_pass", "facet_pass"):
                    quiet.set(term, call)
                quiet.set(term, "force", term.force())
        for term in solver.terms:
            for call in ("advance_time", "set_time", "cell_pass", "facet_pass", "force"):
                quiet.set(term, call)
        quiet.set(loop, "advance_plies")
        t = time.process_time()
        for _ in range(repeats):
            solver.advance()
        times["empty-term step"].append((time.process_time() - t) / repeats * per)
        quiet.undo()
        # the solver's own steps, call by call
        put_state_back()
        instrument(solver, timer)
        timer.spent.clear()
        search = contact.search_time if contact is not None else 0.0
        t = time.process_time()
        for _ in range(repeats):
            solver.advance()
        step = time.process_time() - t
        timer.unwrap()
        parts = dict(timer.spent)
        if contact is not None:
            searched = contact.search_time - search
            parts[f"{contact.name}: cell pass"] -= searched
            parts["contact search (in the steps)"] = searched
        parts["the rest"] = step - sum(parts.values())
        for name, s in parts.items():
            times[f"in the step: {name}"].append(s / repeats * per)
        times["step"].append(step / repeats * per)
    # one history sample (health, the sample, the stable-step re-estimate)
    put_state_back()
    every = sample_interval(total, history_points)
    history = History(solver, every)
    sample_s = []
    for _ in range(3):
        history.before_step(solver)
        solver.advance()
        t = time.process_time()
        solver.check_sample(history)
        sample_s.append(time.process_time() - t)
    sample_ns = statistics.median(sample_s) * per
    med = {k: statistics.median(v) for k, v in times.items()}
    spread = {k: [min(v), max(v)] for k, v in times.items()}

    with tempfile.TemporaryDirectory() as tmp:
        writer = FrameWriter(comm, solver, Path(tmp), fields)
        writer(solver, solver.time)
        frame_s = []
        for k in range(3):
            t = time.process_time()
            writer(solver, solver.time + (k + 1) * 1e-3)
            frame_s.append(time.process_time() - t)
        writer.close()
    frame_ns = statistics.median(frame_s) * per
    output_ns = frame_ns * (frames_demo + 1) / total
    sample_per_step = sample_ns / every

    # the table: the parts alone, the membrane pass split into the law and the rest
    table = {"law": med["law"],
             "membrane pass less the law (P1 internal force)": med["membrane pass"] - med["law"],
             "membrane force alone (no law)": med["membrane force alone"]}
    for k in ("yarn bending pass", "contact", "contact search (in the passes)", "tools' motion",
              "ghost exchanges", "sum of the forces", "update", "empty-term step"):
        if k in med:
            table[k] = med[k]
    table["samples (per step)"] = sample_per_step
    table["output (per step, the demo's frames)"] = output_ns
    table["step (the solver's own)"] = med["step"]
    in_step = {k[len("in the step: "):]: v for k, v in med.items() if k.startswith("in the step: ")}
    whole = med["step"] + sample_per_step + output_ns
    result = {
        "machine": {"node": platform.node(),
                    "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "python": platform.python_version(),
                    "dolfinx": compat.DOLFINX_VERSION, "numba": numba.__version__,
                    "load_average": os.getloadavg()},
        "scene": "demos/hemisphere_1ply.toml, P1", "quick": args.quick, "mesh_size_mm": size,
        "triangles": n_cells, "hinges": len(bending.hinges) if bending is not None else 0,
        "steps_run": r.steps, "steps_whole_stroke": total, "fraction": fraction,
        "rounds": rounds, "repeats": repeats,
        "timer": "time.process_time (one rank); each part alone on the same state, and the "
                 "solver's own steps call by call",
        "ns_per_triangle_step": table, "in_the_step_ns": in_step,
        "whole_step_ns": whole, "median_ns": med, "min_max_ns": spread,
        "sample_ns": sample_ns, "sample_every_steps": every,
        "output_frame_ns": frame_ns, "output_frames_demo": frames_demo + 1,
        "run_breakdown_ns": r.performance["breakdown_ns"],
        "run_ns_per_triangle_step": r.performance["ns_per_element_step"],
        "target_ns_per_triangle_step": TARGET_NS,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "p1_step_breakdown.json").write_text(json.dumps(result, indent=1, default=float))
    for k, v in table.items():
        print(f"{k:48s} {v:8.1f} ns per triangle-step", flush=True)
    print("the solver's own step, call by call:")
    for k, v in sorted(in_step.items(), key=lambda kv: -kv[1]):
        print(f"  {k:46s} {v:8.1f}", flush=True)
    print(f"{'whole step (step + samples + output)':48s} {whole:8.1f} ns per triangle-step "
          f"(the run to the state: {r.performance['ns_per_element_step']:.0f})", flush=True)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4.6))
    big = sorted(((k, v) for k, v in in_step.items() if v >= 1.0), key=lambda kv: -kv[1])
    bars = big + [("the other calls", sum(v for k, v in in_step.items() if v < 1.0)),
                  ("samples", sample_per_step), ("output", output_ns)]
    left = 0.0
    colours = plt.cm.tab20(np.arange(len(bars)) % 20)
    for (name, v), c in zip(bars, colours):
        ax.barh([1], [max(v, 0.0)], left=left, color=c, label=f"{name}: {v:.0f}")
        left += max(v, 0.0)
    alone_bars = [(k, table[k]) for k in ("law", "membrane pass less the law (P1 internal force)",
                                          "yarn bending pass", "contact", "update",
                                          "empty-term step") if k in table]
    left = 0.0
    for (name, v), c in zip(alone_bars, plt.cm.Set2(np.arange(len(alone_bars)))):
        ax.barh([0], [max(v, 0.0)], left=left, color=c, hatch="//", label=f"alone: {name}: {v:.0f}")
        left += max(v, 0.0)
    ax.axvline(TARGET_NS, color="k", ls="--", lw=1)
    ax.set_ylim(-0.6, 1.85)
    ax.text(TARGET_NS, 1.5, " target: 100 ns per triangle", va="bottom", fontsize=8)
    ax.set_yticks([0, 1], ["parts alone", "in the step"])
    ax.set_xlabel("ns per P1 triangle-step, one core")
    ax.set_title(f"1-ply hemisphere, P1 {size:g} mm ({n_cells} triangles, yarn bending, contact "
                 f"on), after {100 * fraction:.0f} % of the stroke:\n{whole:.0f} ns per "
                 f"triangle-step (step, samples, output)", fontsize=9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.32), ncol=3)
    fig.tight_layout()
    fig.savefig(out / "p1_step_breakdown.png", dpi=120)
    print(f"written {out / 'p1_step_breakdown.json'} and .png", flush=True)


if __name__ == "__main__":
    main()
