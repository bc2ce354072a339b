"""Where one explicit step of the 4-ply hemisphere goes, part by part, in ns per cell-step.

The solver's own breakdown (results' ``performance``, benchmarks/hemisphere_scaling.py) times
the kernels as one block, since the material law runs *inside* the cell pass that assembles
the internal force (kernels.shell_forces: each block of 48 points gathers its kinematics,
advances the law, scatters the forces). Issue 5 asks for the material kernel and the
internal-force assembly separately, and for the output's share. Here they are measured apart
on the state the demo reaches after its first ``--fraction`` of steps (default 0.25, as the
scaling benchmark: the punch is in the stack, every contact active), one rank:

- ``step``: a whole :meth:`ExplicitSolver.advance` (update, tool motion, internal forces,
  contact), less any list rebuild that fell in the timed steps (the search is counted apart);
- ``material law``: :func:`material.update_block` alone over as many blocks of 48 points as the
  plies have (each ply's own law and fibre directions, a block filled from its first points'
  C, κ and state; no gathering, no forces): the constitutive update of docs/method.md §3,
  objective frames and Hughes–Winget for N and M;
- ``cell kinematics + forces``: the cell pass (:meth:`PlyState.cell_forces`) minus the law:
  F = [x,1 x,2], n, κ = n·x,αβ at each point, the membrane and bending cell terms of
  ∫(δε:N + δχ:M) dA and their scatter;
- ``facet forces``: the interior-facet bending terms (:meth:`PlyState.facet_forces`);
- ``force sum``: the ghost exchanges and f_int = membrane + bending (:meth:`PlyState.sum_forces`);
- ``contact forces``: :meth:`ContactModel.evaluate` with its Verlet lists current (tool–ply
  and ply–ply penalty and friction); the friction state is put back after the repeats;
- ``contact search``: the run's own search time per step (the lists are rebuilt only when a
  node moved more than the skin), and the cost of one full rebuild of every list;
- ``output``: one XDMF frame of every ply (the demo's fields), per frame, and per step at the
  demo's 10 frames over its whole stroke;
- ``update and the rest``: step − (cells + facets + sum + contact).

Each part is timed over ``--repeats`` steps' worth of calls, in ``--rounds`` interleaved rounds
(the machine's speed drifts: the median over rounds is reported, the spread too). CPU time of
this process (time.process_time). Writes benchmarks/results/hemisphere_step_breakdown.json and
.png. Run: ``.venv/bin/python benchmarks/hemisphere_step_breakdown.py`` (≈ 4 min on one core:
the run to the state, then the timings). Speed is measured here, never asserted in a test.
"""

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from fenicsx_drape import compat
from fenicsx_drape.physics.membrane import law_block
from fenicsx_drape.physics.material import (LAW_BLOCK, ROW_C_NEW, ROW_C_PREV, ROW_KAPPA_NEW,
                                    ROW_KAPPA_PREV, ROW_STATE, update_block)

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results"
TARGET_NS = 100.0           # issue 5: whole step ≤ 100 ns per triangle-step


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


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fraction", type=float, default=0.25,
                   help="run this share of the demo's steps first (0.25)")
    p.add_argument("--repeats", type=int, default=50, help="calls per part and round (50)")
    p.add_argument("--rounds", type=int, default=7, help="interleaved rounds (7)")
    args = p.parse_args()

    from mpi4py import MPI

    from fenicsx_drape.output.frames import FrameWriter
    from fenicsx_drape.run import prepare
    from fenicsx_drape.scene import load_scene

    comm = MPI.COMM_SELF
    path = ROOT / "demos" / "hemisphere.toml"
    demo_output = load_scene(path).output                   # the demo's frames and fields
    frames_demo, fields = demo_output.frames, demo_output.fields
    scene = load_scene(path, ["output.frames=0", "solver.progress_interval=0.0",
                              "solver.adaptive_time_step=false"])
    solver = prepare(scene, comm, log=lambda *a, **k: None)
    total = solver.dt_info["steps"]
    solver.dt_info["steps"] = int(round(args.fraction * total))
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

    def cells():
        solver.ghost_positions.forward()
        for st in plies:
            st.cell_forces()

    def facets():
        solver.ghost_moments.forward()
        for st in plies:
            st.facet_forces()

    def force_sum():
        solver.ghost_forces.reverse_add()
        for st in plies:
            st.sum_forces()

    def contact_forces():
        contact.evaluate()

    parts = {"step": solver.advance, "material law": law, "cell pass": cells,
             "facet forces": facets, "force sum": force_sum, "contact forces": contact_forces}
    for fn in parts.values():                               # compile, warm the caches
        fn()
    times = {k: [] for k in parts}
    for _ in range(args.rounds):
        for name, fn in parts.items():
            saved = contact_state(contact) if name == "contact forces" else None
            step, search = contact.step, contact.search_time
            t = time.process_time()
            for _ in range(args.repeats):
                fn()
            # a list rebuild inside the repeated steps is the search's, counted from the run
            spent = time.process_time() - t - (contact.search_time - search)
            times[name].append(spent / args.repeats * per)
            if saved is not None:
                put_back(saved, contact, step)
        solver.internal_forces()                # the forces of the current state again
    med = {k: statistics.median(v) for k, v in times.items()}
    spread = {k: [min(v), max(v)] for k, v in times.items()}

    # contact search: one full rebuild of every list (ply–ply Verlet lists, tool–ply lists)
    saved, step = contact_state(contact), contact.step
    t = time.process_time()
    for pair in contact.pairs:
        A, B = plies[pair.a], plies[pair.b]
        pair.rebuild(A.ply.x, B.ply.x)
    pairs_rebuild_ns = (time.process_time() - t) * per
    contact.tool_lists = [None] * len(plies)
    search_before = contact.search_time
    contact.evaluate()                                      # rebuilds the tool–ply lists
    tool_rebuild_ns = (contact.search_time - search_before) * per
    put_back(saved, contact, step)
    run_search_ns = r.performance["breakdown_ns"]["contact_search"]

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

    kin = med["cell pass"] - med["material law"]
    rest = med["step"] - (med["cell pass"] + med["facet forces"] + med["force sum"]
                          + med["contact forces"])
    breakdown = {"material law": med["material law"], "cell kinematics + forces": kin,
                 "facet forces": med["facet forces"], "force sum": med["force sum"],
                 "contact forces": med["contact forces"], "contact search": run_search_ns,
                 "output": output_ns, "update and the rest": rest}
    result = {
        "machine": {"node": platform.node(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "python": platform.python_version(),
                    "dolfinx": compat.DOLFINX_VERSION, "numba": numba.__version__,
                    "load_average": os.getloadavg()},
        "scene": "demos/hemisphere.toml", "cells": n_cells, "steps_run": r.steps,
        "steps_whole_stroke": total, "fraction": args.fraction, "rounds": args.rounds,
        "repeats": args.repeats, "timer": "time.process_time (one rank)",
        "ns_per_cell_step": breakdown, "whole_step_ns": sum(breakdown.values()),
        "median_ns": med, "min_max_ns": spread,
        "contact_search_rebuild_ns": {"ply_ply_lists": pairs_rebuild_ns,
                                      "tool_ply_lists": tool_rebuild_ns},
        "output_frame_ns": frame_ns, "output_frames_demo": frames_demo + 1,
        "run_breakdown_ns": r.performance["breakdown_ns"],
        "run_ns_per_cell_step": r.performance["ns_per_element_step"],
        "target_ns_per_triangle_step": TARGET_NS,
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "hemisphere_step_breakdown.json").write_text(json.dumps(result, indent=1, default=float))
    for k, v in breakdown.items():
        print(f"{k:26s} {v:8.1f} ns per cell-step", flush=True)
    whole = sum(breakdown.values())
    print(f"{'whole step':26s} {whole:8.1f} ns per cell-step (the run to the state: "
          f"{r.performance['ns_per_element_step']:.0f}); one rebuild of the ply–ply lists "
          f"{pairs_rebuild_ns:.0f}, of the tool lists {tool_rebuild_ns:.0f}, one frame "
          f"{frame_ns:.0f} ns per cell", flush=True)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 3.2))
    left = 0.0
    colours = plt.cm.tab10(np.arange(len(breakdown)))
    for (name, v), c in zip(breakdown.items(), colours):
        ax.barh([0], [max(v, 0.0)], left=left, color=c, label=f"{name}: {v:.0f}")
        left += max(v, 0.0)
    ax.axvline(TARGET_NS, color="k", ls="--", lw=1)
    ax.text(TARGET_NS, -0.38, " target: 100 ns per triangle", va="bottom", fontsize=8)
    ax.set_yticks([])
    ax.set_xlabel("ns per P2 cell-step, one core")
    ax.set_title(f"4-ply hemisphere after {100 * args.fraction:.0f} % of the stroke "
                 f"({n_cells} cells, contact on): one step {sum(breakdown.values()):.0f} ns per cell",
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=3)
    fig.tight_layout()
    fig.savefig(OUT / "hemisphere_step_breakdown.png", dpi=120)


if __name__ == "__main__":
    main()
