"""Where one explicit step of the 4-ply hemisphere goes, term by term and pass by pass, in ns per
cell-step.

The solver's own breakdown (results' ``performance``, benchmarks/hemisphere_scaling.py) times
the plies' force terms as one block (``kernel_time``), and the material law runs *inside* the
membrane term's cell pass (physics.membrane: each block of 48 points gathers its kinematics,
advances the law, scatters the forces). Here the step is taken apart on the state the demo
reaches after its first ``--fraction`` of steps (default 0.25, as the scaling benchmark: the
punch is in the stack, every contact active), one rank. The solver's own steps
(:meth:`ExplicitSolver.advance`) are run, and every call the step makes through the term
interface (physics/term.py) is timed where it is made:

- each ply term's ``set_time``, ``cell_pass``, ``facet_pass`` and ``force`` (summed over the
  plies, by the term's name: membrane, bending, in-plane bending, gravity, ...);
- the three ghost exchanges of a step (solver.loop: positions forward before the cell passes,
  the terms' fields forward between the passes, their forces reverse-added after them);
- the terms of several plies (contact): ``advance_time`` (the tools' motion) and their
  passes, the contact search inside them counted apart (the lists are rebuilt only when a node
  moved more than the skin);
- the integrator (solver.integrator.advance_plies: the update, the clamps, the energy sums);
- ``step``: the whole :meth:`ExplicitSolver.advance`; ``the rest``: the step less all the
  parts above (the loop itself).

Besides, measured alone:

- ``material law``: :func:`material.update_block` alone over as many blocks of 48 points as the
  plies have (each ply's own law and fibre directions, a block filled from its first points'
  C, κ and state; no gathering, no forces): the constitutive update of docs/method.md §3,
  objective frames and Hughes–Winget for N and M; the membrane cell pass less it is reported
  as ``membrane: cell pass less the law`` (F = [x,1 x,2], n, κ = n·x,αβ at each point, the
  membrane and P2 bending cell terms of ∫(δε:N + δχ:M) dA and their scatter);
- ``contact search``: one full rebuild of every list;
- ``output``: one XDMF frame of every ply (the demo's fields), per frame, and per step at the
  demo's 10 frames over its whole stroke.

The steps are timed in ``--rounds`` rounds of ``--repeats`` steps, the law alone between them
(the machine's speed drifts: the median over rounds is reported, the spread too). CPU time of
this process (time.process_time). Writes hemisphere_step_breakdown.json and .png into
benchmarks/results (``--output DIR``: there). Run: ``.venv/bin/python
benchmarks/hemisphere_step_breakdown.py`` (≈ 4 min on one core: the run to the state, then the
timings); ``--quick``: coarse 30 mm plies, 1 % of the stroke, 2 rounds of 3 steps, into a
temporary directory (seconds: a smoke run of every code path). Speed is measured here, never
asserted in a test.
"""

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numba
import numpy as np

from fenicsx_drape import compat
from fenicsx_drape.physics.material import (LAW_BLOCK, ROW_C_NEW, ROW_C_PREV, ROW_KAPPA_NEW,
                                            ROW_KAPPA_PREV, ROW_STATE, update_block)
from fenicsx_drape.physics.membrane import law_block
from fenicsx_drape.solver import loop

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results"
TARGET_NS = 100.0           # the project's target: whole step ≤ 100 ns per triangle-step
QUICK = {"size": 30.0, "fraction": 0.01, "repeats": 3, "rounds": 2}
TERM_CALLS = ("set_time", "cell_pass", "facet_pass", "force")
SEVERAL_PLIES_CALLS = ("advance_time", "set_time", "cell_pass", "facet_pass", "force")
GHOSTS = (("ghost_positions", "forward", "ghosts: positions forward"),
          ("ghost_fields", "forward", "ghosts: fields forward"),
          ("ghost_forces", "reverse_add", "ghosts: forces reverse-added"))
INTEGRATOR = "integrator"


@numba.njit(cache=True)
def law_passes(block, n_blocks, a1x, a1y, a2x, a2y, params, c12_data, D11, D22, D12):
    """The law over ``n_blocks`` full blocks (the same block again: it stays in cache, as the
    cell pass's one block does)."""
    for _ in range(n_blocks):
        update_block(block, LAW_BLOCK, a1x, a1y, a2x, a2y, params, c12_data, D11, D22, D12)


def law_block_of(st):
    """A law block filled from the ply's first LAW_BLOCK points: C = FᵀF at the last step (and
    the same C advanced by a small stretch), κ and the state."""
    b = law_block()
    nb = LAW_BLOCK
    F = st.F_prev[:nb]                                     # (nb, 3, 2)
    C = np.einsum("pia,pib->pab", F, F)
    Cn = C * (1.0 + 1e-6)
    for j, (a, c) in enumerate(((0, 0), (1, 1), (0, 1))):
        b[(ROW_C_PREV + j) * nb:(ROW_C_PREV + j + 1) * nb] = C[:, a, c]
        b[(ROW_C_NEW + j) * nb:(ROW_C_NEW + j + 1) * nb] = Cn[:, a, c]
    if st.bending:
        for j in range(3):
            b[(ROW_KAPPA_PREV + j) * nb:(ROW_KAPPA_PREV + j + 1) * nb] = st.kappa[:nb, j]
            b[(ROW_KAPPA_NEW + j) * nb:(ROW_KAPPA_NEW + j + 1) * nb] = st.kappa[:nb, j] * 1.001
    for j in range(st.state.shape[1]):
        b[(ROW_STATE + j) * nb:(ROW_STATE + j + 1) * nb] = st.state[:nb, j]
    return b


class CallTimer:
    """CPU seconds (time.process_time) spent in the calls it wraps, by part. A wrapped method
    is an attribute of the instance in front of the class's, so the solver's own loop calls it
    unchanged; :meth:`unwrap` takes them all away again."""

    def __init__(self):
        self.spent = defaultdict(float)
        self.wrapped = []

    def timed(self, fn, part):
        spent = self.spent

        def call(*args, **kwargs):
            t = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[part] += time.process_time() - t
        return call

    def wrap(self, obj, method, part):
        had = method in vars(obj)
        self.wrapped.append((obj, method, getattr(obj, method), had))
        setattr(obj, method, self.timed(getattr(obj, method), part))

    def unwrap(self):
        for obj, method, fn, had in reversed(self.wrapped):
            if had:
                setattr(obj, method, fn)
            else:
                delattr(obj, method)
        self.wrapped = []


def instrument(solver, timer):
    """Wrap every call a step makes through the term interface: each ply term's calls by the
    term's name, the ghost exchanges, the terms of several plies, the integrator (the loop's
    ``advance_plies``)."""
    for st in solver.plies:
        for term in st.terms:
            for call in TERM_CALLS:
                timer.wrap(term, call, f"{term.name}: {call.replace('_', ' ')}")
    for term in solver.terms:
        for call in SEVERAL_PLIES_CALLS:
            timer.wrap(term, call, f"{term.name}: {call.replace('_', ' ')}")
    for attr, method, part in GHOSTS:
        timer.wrap(getattr(solver, attr), method, part)
    timer.wrap(loop, "advance_plies", INTEGRATOR)


def contact_state(contact):
    """The arrays ContactModel.evaluate changes besides the forces (friction, tracking, tallies)."""
    objs = [tc for _, _, tc in contact.tool_pairs] + list(contact.pairs)
    names = ("ft", "stamp", "track", "stats", "acc")
    return [(o, n, getattr(o, n).copy()) for o in objs for n in names if hasattr(o, n)] + \
        [(t, "force_on_plies", t.force_on_plies.copy()) for t in contact.tools]


def put_back(saved, contact, step):
    for o, n, a in saved:
        getattr(o, n)[...] = a
    contact.step = step


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="hemisphere_step_breakdown_")) if args.quick else OUT


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fraction", type=float, default=None,
                   help="run this share of the demo's steps first (0.25; --quick 0.01)")
    p.add_argument("--repeats", type=int, default=None, help="steps per round (50; --quick 3)")
    p.add_argument("--rounds", type=int, default=None, help="rounds (7; --quick 2)")
    p.add_argument("--quick", action="store_true",
                   help="30 mm plies, 1 %% of the stroke, 2 rounds of 3 steps (a smoke run)")
    p.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                     "--quick: a temporary one)")
    args = p.parse_args()
    defaults = QUICK if args.quick else {"size": None, "fraction": 0.25, "repeats": 50, "rounds": 7}
    fraction = defaults["fraction"] if args.fraction is None else args.fraction
    repeats = defaults["repeats"] if args.repeats is None else args.repeats
    rounds = defaults["rounds"] if args.rounds is None else args.rounds
    out = output_dir(args)

    from mpi4py import MPI

    from fenicsx_drape.output.frames import FrameWriter
    from fenicsx_drape.run import prepare
    from fenicsx_drape.scene import load_scene

    comm = MPI.COMM_SELF
    path = ROOT / "demos" / "hemisphere.toml"
    demo_output = load_scene(path).output                   # the demo's frames and fields
    frames_demo, fields = demo_output.frames, demo_output.fields
    sets = ["output.frames=0", "solver.progress_interval=0.0", "solver.adaptive_time_step=false"]
    if defaults["size"] is not None:
        sets += [f"ply.{k}.mesh.size={defaults['size']}" for k in range(len(load_scene(path).plies))]
    scene = load_scene(path, sets)
    solver = prepare(scene, comm, log=lambda *a, **k: None)
    total = solver.dt_info["steps"]
    solver.dt_info["steps"] = max(1, int(round(fraction * total)))
    t0 = time.perf_counter()
    r = solver.run()
    run_wall = time.perf_counter() - t0
    plies, contact = solver.plies, solver.contact
    n_cells = sum(st.ply.cell_dofs.shape[0] for st in plies)
    per = 1e9 / n_cells                                     # s per step → ns per cell-step
    print(f"state after {r.steps} of {total} steps ({run_wall:.0f} s), {n_cells} cells", flush=True)

    blocks = [(law_block_of(st), -(-st.ply.n_points // LAW_BLOCK), st) for st in plies]

    def law():
        for b, n, st in blocks:
            law_passes(b, n, st.ply.a1[0], st.ply.a1[1], st.ply.a2[0], st.ply.a2[1], st.params,
                       st.c12_data, *(st.dparams if st.bending else (0.0, 0.0, 0.0)))

    law()                                                   # compile
    solver.advance()                                        # warm the caches
    timer = CallTimer()
    instrument(solver, timer)
    times = defaultdict(list)
    try:
        for _ in range(rounds):
            t = time.process_time()
            for _ in range(repeats):
                law()
            times["material law"].append((time.process_time() - t) / repeats * per)
            timer.spent.clear()
            search = contact.search_time if contact is not None else 0.0
            t = time.process_time()
            for _ in range(repeats):
                solver.advance()
            step = time.process_time() - t
            searched = (contact.search_time - search) if contact is not None else 0.0
            parts = dict(timer.spent)
            if contact is not None:
                # the search inside the contact pass is the search's (its own timer)
                parts[f"{contact.name}: cell pass"] -= searched
                parts["contact search (in the steps)"] = searched
            parts["the rest"] = step - sum(parts.values())
            parts["step"] = step
            for name, s in parts.items():
                times[name].append(s / repeats * per)
    finally:
        timer.unwrap()
    med = {k: statistics.median(v) for k, v in times.items()}
    spread = {k: [min(v), max(v)] for k, v in times.items()}

    # contact search: one full rebuild of every list (ply–ply Verlet lists, tool–ply lists)
    pairs_rebuild_ns = tool_rebuild_ns = 0.0
    if contact is not None:
        saved, step = contact_state(contact), contact.step
        t = time.process_time()
        for pair in contact.pairs:
            A, B = plies[pair.a], plies[pair.b]
            pair.rebuild(A.ply.x, B.ply.x)
        pairs_rebuild_ns = (time.process_time() - t) * per
        contact.tool_lists = [None] * len(plies)
        search_before = contact.search_time
        contact.evaluate()                                  # rebuilds the tool–ply lists
        tool_rebuild_ns = (contact.search_time - search_before) * per
        put_back(saved, contact, step)
    run_search_ns = r.performance["breakdown_ns"].get("contact_search", 0.0)

    # output: frames of the demo's fields
    with tempfile.TemporaryDirectory() as tmp:
        writer = FrameWriter(comm, solver, Path(tmp), fields)
        writer(solver, solver.time)                         # the first frame sets up the files
        frame_s = []
        for k in range(3):
            t = time.process_time()
            writer(solver, solver.time + (k + 1) * 1e-3)
            frame_s.append(time.process_time() - t)
        writer.close()
    frame_ns = statistics.median(frame_s) * per
    output_ns = frame_ns * (frames_demo + 1) / total

    # the step's parts (their medians, each round's parts summing to its step), the membrane
    # cell pass split into the law and the rest, the output at the demo's frames
    step_parts = [k for k in times if k not in ("material law", "step", "the rest")]
    breakdown = {}
    for k in sorted(step_parts, key=lambda k: -med[k]):
        if k == "membrane: cell pass":
            breakdown["material law"] = med["material law"]
            breakdown["membrane: cell pass less the law"] = med[k] - med["material law"]
        else:
            breakdown[k] = med[k]
    breakdown["the rest"] = med["the rest"]
    breakdown["output"] = output_ns
    result = {
        "machine": {"node": platform.node(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "python": platform.python_version(),
                    "dolfinx": compat.DOLFINX_VERSION, "numba": numba.__version__,
                    "load_average": os.getloadavg()},
        "scene": "demos/hemisphere.toml", "quick": args.quick,
        "mesh_size_mm": defaults["size"], "cells": n_cells, "steps_run": r.steps,
        "steps_whole_stroke": total, "fraction": fraction, "rounds": rounds,
        "repeats": repeats, "timer": "time.process_time (one rank), each call where the "
                                     "solver's step makes it",
        "ns_per_cell_step": breakdown, "whole_step_ns": med["step"] + output_ns,
        "median_ns": med, "min_max_ns": spread,
        "run_contact_search_ns": run_search_ns,
        "contact_search_rebuild_ns": {"ply_ply_lists": pairs_rebuild_ns,
                                      "tool_ply_lists": tool_rebuild_ns},
        "output_frame_ns": frame_ns, "output_frames_demo": frames_demo + 1,
        "run_breakdown_ns": r.performance["breakdown_ns"],
        "run_ns_per_cell_step": r.performance["ns_per_element_step"],
        "target_ns_per_triangle_step": TARGET_NS,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "hemisphere_step_breakdown.json").write_text(json.dumps(result, indent=1, default=float))
    for k, v in breakdown.items():
        print(f"{k:34s} {v:8.1f} ns per cell-step", flush=True)
    whole = result["whole_step_ns"]
    print(f"{'whole step':34s} {whole:8.1f} ns per cell-step (the run to the state: "
          f"{r.performance['ns_per_element_step']:.0f}); one rebuild of the ply–ply lists "
          f"{pairs_rebuild_ns:.0f}, of the tool lists {tool_rebuild_ns:.0f}, one frame "
          f"{frame_ns:.0f} ns per cell", flush=True)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 3.6))
    left = 0.0
    colours = plt.cm.tab20(np.arange(len(breakdown)) % 20)
    for (name, v), c in zip(breakdown.items(), colours):
        ax.barh([0], [max(v, 0.0)], left=left, color=c, label=f"{name}: {v:.0f}")
        left += max(v, 0.0)
    ax.axvline(TARGET_NS, color="k", ls="--", lw=1)
    ax.text(TARGET_NS, -0.38, " target: 100 ns per triangle", va="bottom", fontsize=8)
    ax.set_yticks([])
    ax.set_xlabel("ns per P2 cell-step, one core")
    ax.set_title(f"4-ply hemisphere after {100 * fraction:.0f} % of the stroke "
                 f"({n_cells} cells, contact on): one step {whole:.0f} ns per cell",
                 fontsize=9)
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=3)
    fig.tight_layout()
    fig.savefig(out / "hemisphere_step_breakdown.png", dpi=120)
    print(f"written {out / 'hemisphere_step_breakdown.json'} and .png", flush=True)


if __name__ == "__main__":
    main()
