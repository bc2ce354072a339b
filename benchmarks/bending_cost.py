"""Cost of the bending internal force per element and step: UFL assembly against the numba loops.

On one P2 ply (a 100×100 mm G1151 square, aligned lattice at 30°, so cut lattice cells are
included; clamped along X = 0 with a tilted prescribed normal) at three mesh sizes, in a bent,
rotated and stretched state with smooth M_ref, measures
- ``ufl``: shell.UFLBending, set_moments + force (dolfinx assembly of the cell, dS and ds forms
  and the symmetrising term, scatters);
- ``numba``: bending_kernel.NumbaBending, set_moments + force (same force; the max relative
  difference is recorded too), and its three loops alone (cell, interior facets, clamped edges);
- ``step``: a whole solver step of the G1151 warp cantilever (demos/cantilever_warp.toml, P2) at
  mesh sizes giving similar cell counts, with solver.bending_assembly = "ufl" and "numba";
- ``in_plane_facets``: with in-plane yarn bending (D_g = 10 N·mm both yarns), the interior-facet
  terms as two loops (bending_kernel.interior_facet_forces, then
  inplane_bending.in_plane_facet_forces) against the one fused loop the solver runs
  (inplane_bending.bending_and_in_plane_facet_forces; the max relative difference is recorded).

Times are CPU time of this process (time.process_time, best of 5): the 2-core machine is
shared, and wall time there varied by 2× between runs. Writes bending_cost.json and .png into
benchmarks/results (``--output DIR``: there). Speed is measured here, never asserted in a test.
Run: ``.venv/bin/python benchmarks/bending_cost.py`` (about a minute; 1 core); ``--quick``: two
coarse spacings and mesh sizes, few repeats, into a temporary directory (seconds: a smoke run
of every code path).
"""

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT / "tests"))

from fenicsx_drape import compat  # noqa: E402
from fenicsx_drape.physics.bending import (NumbaBending, UFLBending, bending_cell_forces,  # noqa: E402
                                          clamped_facet_forces, interior_facet_forces)
from fenicsx_drape.physics.inplane_bending import (NumbaInPlaneBending,  # noqa: E402
                                           bending_and_in_plane_facet_forces,
                                           in_plane_facet_forces)
from fenicsx_drape.physics.material import FabricLaw  # noqa: E402
from fenicsx_drape.model.build import boundary_facets_in  # noqa: E402
from fenicsx_drape.model.plies import aligned_lattice  # noqa: E402
from fenicsx_drape.model.discretisation import build_ply  # noqa: E402

SPACINGS = (5.0, 2.5, 1.25)            # mm: the lattices of the force costs
STEP_SIZES = (2.5, 1.25, 0.625)        # mm: the cantilever meshes of the step costs
QUICK_SPACINGS = (20.0, 10.0)
QUICK_STEP_SIZES = (20.0, 10.0)
LAW = FabricLaw(C11=1e4, C22=1e4, c12_coeffs=np.array([0.088, -0.83, 2.92, -4.01, 2.03]),
                D11=10.5, D22=4.3, D12=0.0)


# best_of's repeats and the inner calls of each (--quick: fewer)
TIMING = {"repeats": 5, "inner": 1.0}


def best_of(fn, repeats=5, inner=20):
    repeats = min(repeats, TIMING["repeats"])
    inner = max(1, int(round(inner * TIMING["inner"])))
    fn()
    times = []
    for _ in range(repeats):
        t = time.process_time()
        for _ in range(inner):
            fn()
        times.append((time.process_time() - t) / inner)
    return min(times)


def deform(X):
    x = X.copy()
    R = 60.0
    s = X[:, 0] * 1.02
    x[:, 0] = R * np.sin(s / R)
    x[:, 2] = R * (1.0 - np.cos(s / R)) + 0.002 * (X[:, 1] - 50.0) ** 2
    x[:, 1] = X[:, 1] * 0.99 + 0.01 * X[:, 0]
    c, sn = np.cos(0.7), np.sin(0.7)
    Q = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    return x @ Q.T


def force_cost(spacing):
    comm = MPI.COMM_WORLD
    pts, cells = aligned_lattice((100.0, 100.0), (0.0, 0.0), 30.0, spacing)
    ply = build_ply("p", comm, pts, cells, 2, LAW, 6.3e-10, 30.0)
    X = ply.X.reshape(-1, 3)
    ply.x[:] = deform(X).ravel()
    clamp = [boundary_facets_in(ply, {"xmin": -1.0, "xmax": 0.01, "ymin": -1e9, "ymax": 1e9})]
    ub = UFLBending(ply, clamp, ())
    nb = NumbaBending(ply, clamp, ())
    nh = np.array([0.0, -0.3, 1.0]) / np.hypot(0.3, 1.0)
    ub.n_hat[0].value[:] = nh
    nb.n_hat[0].value[:] = nh
    nc, nq = ply.wdet.shape
    M = np.zeros((nc * nq, 3))
    M[:, 0] = 0.1 + 0.05 * np.sin(np.arange(nc * nq) * 0.01)
    M[:, 1] = 0.02
    M[:, 2] = 0.01
    n3 = 3 * ply.n_owned

    def ufl_force():
        ub.set_moments(M)
        ub.force()

    def numba_force():
        nb.set_moments(M)
        nb.force()

    ufl_force()
    numba_force()
    fu, fn = ub.f_b.x.array[:n3], nb.f_b.x.array[:n3]
    rel = float(np.abs(fu - fn).max() / np.abs(fu).max())
    t_ufl = best_of(ufl_force, inner=10)
    t_nb = best_of(numba_force, inner=50)
    f = np.zeros_like(nb.f_b.x.array)
    p = ply
    fi = nb.interior
    fc = nb.clamped
    bd, bg, bp, bm, bw = nb._clamped_arrays
    idf, igr, ipd, imq, imw = nb.interior_facet_arrays
    t_cell = best_of(lambda: bending_cell_forces(p.x, p.cell_dofs, p.dNdX, nb.d2_owned, p.wdet,
                                                 M, f), inner=50)
    t_int = best_of(lambda: interior_facet_forces(p.x, idf, igr, ipd, imq, imw,
                                                  fi.nu, fi.w, fi.h, nb.point_moments, nb.alpha,
                                                  nb.D_bar, 0.5, f, nb.facet_block), inner=50)
    t_cl = best_of(lambda: clamped_facet_forces(p.x, bd, bg, bp, bm, bw, fc.nu, fc.w, fc.h,
                                                nb.clamp_of_facet, nb._n_hat, nb.point_moments,
                                                nb.alpha, nb.D_bar, 1.0, f), inner=50)
    ns = 1e9 / nc
    return {"spacing_mm": spacing, "cells": nc, "interior_facets": int(fi.facets.size),
            "clamped_facets": int(fc.facets.size),
            "ufl_ns_per_cell": t_ufl * ns, "numba_ns_per_cell": t_nb * ns,
            "speedup": t_ufl / t_nb, "max_rel_difference": rel,
            "numba_loops_ns_per_cell": {"cell": t_cell * ns, "interior_facets": t_int * ns,
                                        "clamped_edges": t_cl * ns}}


def in_plane_facet_cost(spacing):
    """The interior-facet terms with in-plane yarn bending: two loops against the fused one."""
    from dataclasses import replace
    law = replace(LAW, in_plane_bending_warp=10.0, in_plane_bending_weft=10.0)
    pts, cells = aligned_lattice((100.0, 100.0), (0.0, 0.0), 30.0, spacing)
    ply = build_ply("p", MPI.COMM_WORLD, pts, cells, 2, law, 6.3e-10, 30.0)
    ply.x[:] = deform(ply.X.reshape(-1, 3)).ravel()
    nb = NumbaBending(ply, (), ())
    ipb = NumbaInPlaneBending(ply, alpha=nb.alpha, interior_facets=nb.interior)
    nc = ply.wdet.shape[0]
    M = nb.point_moments
    M[:, 0] = 0.1 + 0.05 * np.sin(np.arange(M.shape[0]) * 0.01)
    M[:, 1], M[:, 2] = 0.02, 0.01
    fi = nb.interior
    dofs, grad, pd2, mq, mw = nb.interior_facet_arrays
    f_two, f_one = np.zeros(ply.x.size), np.zeros(ply.x.size)

    def two_loops(f=f_two):
        interior_facet_forces(ply.x, dofs, grad, pd2, mq, mw, fi.nu, fi.w, fi.h, M, nb.alpha,
                              nb.D_bar, 0.5, f, nb.facet_block)
        in_plane_facet_forces(ply.x, ipb.fdofs, ipb.fgrad, ipb.fpA, fi.nu, fi.w, fi.h,
                              ipb.yarnA, ipb.yarnD, ipb.alpha, f)

    def one_loop(f=f_one):
        bending_and_in_plane_facet_forces(ply.x, dofs, grad, pd2, mq, mw, fi.nu, fi.w, fi.h, M,
                                          nb.alpha, nb.D_bar, 0.5, ipb.fpA, ipb.yarnA,
                                          ipb.yarnD, f)

    two_loops()
    one_loop()
    rel = float(np.abs(f_two - f_one).max() / np.abs(f_two).max())
    ns = 1e9 / nc
    return {"spacing_mm": spacing, "cells": nc, "interior_facets": int(fi.facets.size),
            "two_loops_ns_per_cell": best_of(two_loops, inner=50) * ns,
            "fused_ns_per_cell": best_of(one_loop, inner=50) * ns, "max_rel_difference": rel}


def step_cost(size):
    from fenicsx_drape.run import prepare
    from fenicsx_drape.scene import load_scene
    out = {"mesh_size_mm": size}
    for mode in ("ufl", "numba"):
        scene = load_scene(ROOT / "demos" / "cantilever_warp.toml",
                           [f"ply.0.mesh.size={size}", "output.frames=0",
                            "solver.progress_interval=0.0", f"solver.bending_assembly={mode}"])
        solver = prepare(scene, log=lambda *a, **k: None)
        nc = solver.plies[0].ply.cell_dofs.shape[0]
        out["cells"] = nc
        t = best_of(solver.advance, repeats=3, inner=20)
        out[f"{mode}_step_ns_per_cell"] = 1e9 * t / nc
    out["speedup"] = out["ufl_step_ns_per_cell"] / out["numba_step_ns_per_cell"]
    return out


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="bending_cost_")) if args.quick else OUT


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="two coarse spacings and mesh sizes, few repeats (a smoke run)")
    ap.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                     "--quick: a temporary one)")
    args = ap.parse_args()
    out_dir = output_dir(args)
    if args.quick:
        TIMING.update(repeats=2, inner=0.1)
    spacings = QUICK_SPACINGS if args.quick else SPACINGS
    rows = []
    for spacing in spacings:
        r = force_cost(spacing)
        rows.append(r)
        print(json.dumps(r))
    in_plane = []
    for spacing in spacings:
        r = in_plane_facet_cost(spacing)
        in_plane.append(r)
        print(json.dumps(r))
    steps = []
    for size in (QUICK_STEP_SIZES if args.quick else STEP_SIZES):
        r = step_cost(size)
        steps.append(r)
        print(json.dumps(r))
    info = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "dolfinx": compat.DOLFINX_VERSION, "ranks": MPI.COMM_WORLD.size,
            "python": platform.python_version(), "quick": args.quick}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "bending_cost.json").write_text(json.dumps({"machine": info, "force": rows,
                                                       "cantilever_step": steps,
                                                       "in_plane_facets": in_plane}, indent=1))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    n = [r["cells"] for r in rows]
    ax.loglog(n, [r["ufl_ns_per_cell"] for r in rows], "s:", label="bending force, UFL assembly")
    ax.loglog(n, [r["numba_ns_per_cell"] for r in rows], "s-", label="bending force, numba")
    n = [r["cells"] for r in in_plane]
    ax.loglog(n, [r["two_loops_ns_per_cell"] for r in in_plane], "^:",
              label="facets with in-plane bending, two loops")
    ax.loglog(n, [r["fused_ns_per_cell"] for r in in_plane], "^-",
              label="facets with in-plane bending, fused")
    n = [r["cells"] for r in steps]
    ax.loglog(n, [r["ufl_step_ns_per_cell"] for r in steps], "o:", label="cantilever step, UFL")
    ax.loglog(n, [r["numba_step_ns_per_cell"] for r in steps], "o-", label="cantilever step, numba")
    ax.set_xlabel("cells (P2)")
    ax.set_ylabel("ns per cell per step (1 core)")
    ax.set_title(f"bending cost, dolfinx {compat.DOLFINX_VERSION}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "bending_cost.png", dpi=110)
    print(f"written {out_dir / 'bending_cost.json'} and .png")


if __name__ == "__main__":
    main()
