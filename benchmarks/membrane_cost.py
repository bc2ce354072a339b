"""Cost of one explicit step of the membrane, per element, for P1 and P2 and growing meshes.

Measures, on a bias-extension specimen (aligned lattice) of n cells:
- ``kernel``: the fused numba loop (material update + internal force) alone;
- ``ufl``: the same force assembled by dolfinx from the UFL form (without the material update);
- ``step``: a whole central-difference step of the solver (kernel, clamps, energies, scatters).

Writes membrane_cost.json and .png into benchmarks/results (``--output DIR``: there). Speed is
measured here, never asserted in a test. Run: ``.venv/bin/python benchmarks/membrane_cost.py``
(about a minute); ``--quick``: two coarse meshes per degree and few repeats, into a temporary
directory (seconds: a smoke run of every code path).
"""

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from fenicsx_drape import compat
from fenicsx_drape.physics.membrane import UFLMembrane, law_block, membrane_forces
from fenicsx_drape.run import prepare
from fenicsx_drape.scene import load_scene

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results"
SIZES = ((1, (5.0, 2.5, 1.25, 0.625)), (2, (10.0, 5.0, 2.5, 1.25)))
QUICK_SIZES = ((1, (10.0, 5.0)), (2, (20.0, 10.0)))


def best_of(fn, repeats=5, inner=50):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t) / inner)
    return min(times)


def measure(degree, size, repeats=5, inner=50):
    scene = load_scene(ROOT / "demos" / "bias_extension.toml",
                       [f"ply.0.mesh.size={size}", f"ply.0.mesh.degree={degree}",
                        "output.frames=0", "solver.progress_interval=0.0"])
    solver = prepare(scene, log=lambda *a, **k: None)
    st = solver.plies[0]
    p = st.ply
    st.internal_force()
    f = p.f_fn.x.array
    block = law_block()

    def kernel():
        f[:] = 0.0
        membrane_forces(p.x, p.cell_dofs, p.dNdX, p.wdet, p.a1, p.a2, st.F_prev, st.state,
                        st.params, st.c12_data, st.S, st.gamma, f, block)

    ufl_m = UFLMembrane(p)
    ufl_m.set_stress(st.S)
    out = np.zeros_like(f)
    n = p.cell_dofs.shape[0]
    t_kernel = best_of(kernel, repeats, inner)
    t_ufl = best_of(lambda: ufl_m.force(out), repeats, inner)
    t_step = best_of(solver.advance, repeats, inner)
    return {"degree": degree, "mesh_size_mm": size, "cells": n,
            "quadrature_points": int(p.n_points),
            "kernel_ns_per_cell": 1e9 * t_kernel / n, "ufl_assembly_ns_per_cell": 1e9 * t_ufl / n,
            "step_ns_per_cell": 1e9 * t_step / n}


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="membrane_cost_")) if args.quick else OUT


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="two coarse meshes per degree (a smoke run)")
    p.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                    "--quick: a temporary one)")
    args = p.parse_args()
    out_dir = output_dir(args)
    timing = {"repeats": 2, "inner": 3} if args.quick else {}
    rows = []
    for degree, sizes in (QUICK_SIZES if args.quick else SIZES):
        for size in sizes:
            r = measure(degree, size, **timing)
            rows.append(r)
            print(json.dumps(r))
    info = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "dolfinx": compat.DOLFINX_VERSION, "ranks": MPI.COMM_WORLD.size,
            "python": platform.python_version(), "quick": args.quick}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "membrane_cost.json").write_text(json.dumps({"machine": info, "rows": rows}, indent=1))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for degree, marker in ((1, "o"), (2, "s")):
        sel = [r for r in rows if r["degree"] == degree]
        n = [r["cells"] for r in sel]
        ax.loglog(n, [r["step_ns_per_cell"] for r in sel], marker + "-", label=f"P{degree} whole step")
        ax.loglog(n, [r["kernel_ns_per_cell"] for r in sel], marker + "--", label=f"P{degree} fused kernel")
        ax.loglog(n, [r["ufl_assembly_ns_per_cell"] for r in sel], marker + ":",
                  label=f"P{degree} UFL assembly (no law)")
    ax.axhline(100.0, color="k", lw=0.8, ls="--")
    ax.text(ax.get_xlim()[0] * 1.1, 105, "target 100 ns", fontsize=8)
    ax.set_xlabel("cells")
    ax.set_ylabel("ns per cell per step (1 core)")
    ax.set_title(f"membrane step cost, dolfinx {compat.DOLFINX_VERSION}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "membrane_cost.png", dpi=110)
    print(f"written {out_dir / 'membrane_cost.json'} and .png")


if __name__ == "__main__":
    main()
