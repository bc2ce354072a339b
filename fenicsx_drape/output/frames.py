"""Results: XDMF time series per ply (ParaView), results.json, and the staging directory.

Files of a run are written into ``DIR/.partial-<pid>/`` and moved into ``DIR`` only when the
run has finished, so a failed or interrupted run leaves no half-written result; results.json is
written last, atomically (temporary file + rename), by rank 0.

XDMF fields (per frame, on the flat reference mesh; in ParaView apply *Warp By Vector* with
``displacement`` to see the deformed ply):

- ``displacement``, ``position``: P1 vectors (vertex values of P2 positions);
- ``shear_angle``: DG0, degrees, from the current fibre vectors;
- ``warp_direction``, ``weft_direction``: DG0 unit 3-vectors F a_α⁰/|F a_α⁰|;
- ``N``: DG0 (warp tension [N]_g11, weft tension [N]_h22, shear [N]_g12 + [N]_h12), N/mm;
- ``fibre_strain``: DG0 (λ1 − 1, λ2 − 1, 0);
- ``curvature``: DG0 (κ11, κ22, κ12) = n·x,αβ in reference axes, 1/mm (bending plies; zero
  otherwise);
- ``M``: DG0 (M11, M22, M12) per reference length, reference axes, N·mm/mm (bending plies).
- ``contact_pressure``: DG0 cell mean of the nodal contact pressure f_n/area (tools and
  ply–ply together; N/mm² = MPa; zero without [tooling]/[contact]).
- ``in_plane_stability_margin``: DG0 cell mean of C12(|γ|) + min(N_warp, N_weft), N/mm
  (material.in_plane_stability_margin): negative where a yarn is compressed beyond the shear
  stiffness, the range in which the ply has no in-plane stability and bands form along the
  yarn lines.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
from dolfinx import fem, io

from fenicsx_drape import compat
from fenicsx_drape.physics.membrane import deformation_gradients
from fenicsx_drape.physics.material import fibre_frame_resultants, in_plane_stability_margin


def staging_directory(final_dir: Path, comm) -> Path:
    """Create DIR and DIR/.partial-<id> (same name on every rank)."""
    tag = comm.bcast(os.getpid() if comm.rank == 0 else None, root=0)
    stage = Path(final_dir) / f".partial-{tag}"
    if comm.rank == 0:
        try:
            stage.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            err = f"output directory {final_dir} is not writable: {exc}"
        else:
            err = None
    else:
        err = None
    err = comm.bcast(err, root=0)
    if err:
        raise OSError(err)
    return stage


def commit_staging(stage: Path, final_dir: Path, comm) -> None:
    """Move every staged file into the output directory, then remove the staging directory."""
    comm.barrier()
    if comm.rank == 0:
        for f in stage.iterdir():
            os.replace(f, Path(final_dir) / f.name)
        stage.rmdir()
    comm.barrier()


def discard_staging(stage: Path, comm) -> None:
    comm.barrier()
    if comm.rank == 0:
        shutil.rmtree(stage, ignore_errors=True)


class FrameWriter:
    """XDMF series of one run: one file per ply, written only at frames (collective).

    The written data of every frame is kept (``recorded``: [(t, {ply: {field: local array}})],
    a copy per frame, i.e. as much memory as the run's XDMF data) for checkpoints; a restarted
    run passes them as ``replay`` and they are written again first (checkpoint.py)."""

    def __init__(self, comm, solver, directory: Path, fields, replay=()):
        self.comm = comm
        self.fields = set(fields)
        self.files = []
        self.recorded = []
        for st in solver.plies:
            p = st.ply
            f = io.XDMFFile(comm, str(Path(directory) / f"{p.name}.xdmf"), "w")
            f.write_mesh(p.msh)
            V1 = compat.position_space(p.msh, 1)
            D0 = compat.dg0_space(p.msh, 1)
            D3 = compat.dg0_space(p.msh, 3)
            fn = {
                "displacement": fem.Function(V1, name="displacement"),
                "position": fem.Function(V1, name="position"),
                "shear_angle": fem.Function(D0, name="shear_angle"),
                "warp_direction": fem.Function(D3, name="warp_direction"),
                "weft_direction": fem.Function(D3, name="weft_direction"),
                "N": fem.Function(D3, name="N"),
                "fibre_strain": fem.Function(D3, name="fibre_strain"),
                "curvature": fem.Function(D3, name="curvature"),
                "M": fem.Function(D3, name="M"),
                "contact_pressure": fem.Function(D0, name="contact_pressure"),
                "in_plane_stability_margin": fem.Function(D0, name="in_plane_stability_margin"),
            }
            ref = fem.Function(p.V)
            ref.x.array[:] = p.X
            ref1 = fem.Function(V1)
            compat.interpolate(ref1, ref)
            nc = p.cell_dofs.shape[0]
            self.files.append({"file": f, "fn": fn, "ref1": ref1.x.array.copy(),
                               "dg0": compat.cell_dofs(D0)[:nc, 0],
                               "F": np.zeros((p.n_points, 3, 2))})
        for t, frame in replay:
            self._replay(solver, t, frame)

    def _replay(self, solver, t: float, frame: dict) -> None:
        """Write a recorded frame again (restart)."""
        for st, out in zip(solver.plies, self.files):
            data = frame[st.ply.name]
            for name in self._names():
                fn = out["fn"][name]
                fn.x.array[:] = data[name]
                compat.write_xdmf_function(out["file"], fn, t)
        self.recorded.append((t, frame))

    def __call__(self, solver, t: float) -> None:
        frame = {}
        for st, out in zip(solver.plies, self.files):
            p, fn = st.ply, out["fn"]
            nc, nq = p.wdet.shape
            pos = fn["position"]
            compat.interpolate(pos, p.x_fn)
            fn["displacement"].x.array[:] = pos.x.array - out["ref1"]
            cells = out["dg0"]
            fn["shear_angle"].x.array[cells] = np.degrees(st.gamma.reshape(nc, nq).mean(axis=1))
            deformation_gradients(p.x, p.cell_dofs, p.dNdX, out["F"])
            npts = nc * nq
            N, stretch, fib = fibre_frame_resultants(out["F"], np.tile(p.a1, (npts, 1)),
                                                     np.tile(p.a2, (npts, 1)), st.state)
            for name, k in (("warp_direction", 0), ("weft_direction", 1)):
                d = fib[:, k, :].reshape(nc, nq, 3).mean(axis=1)
                d /= np.linalg.norm(d, axis=1)[:, None]
                fn[name].x.array.reshape(-1, 3)[cells] = d
            s = st.state.reshape(nc, nq, -1).mean(axis=1)
            fn["N"].x.array.reshape(-1, 3)[cells] = np.stack([s[:, 0], s[:, 4], s[:, 2] + s[:, 5]], axis=1)
            strain = np.zeros((nc, 3))
            strain[:, :2] = (stretch - 1.0).reshape(nc, nq, 2).mean(axis=1)
            fn["fibre_strain"].x.array.reshape(-1, 3)[cells] = strain
            if st.bending:
                fn["curvature"].x.array.reshape(-1, 3)[cells] = st.kappa.reshape(nc, nq, 3).mean(axis=1)
                fn["M"].x.array.reshape(-1, 3)[cells] = st.M.reshape(nc, nq, 3).mean(axis=1)
            if getattr(st, "pressure", None) is not None:
                # nodal f_n/area (MPa = N/mm²) of all contacts of the ply, averaged per cell
                fn["contact_pressure"].x.array[cells] = st.pressure[p.cell_dofs].mean(axis=1)
            if "in_plane_stability_margin" in self.fields:
                margin = in_plane_stability_margin(st.state, st.gamma, p.law)
                fn["in_plane_stability_margin"].x.array[cells] = margin.reshape(nc, nq).mean(axis=1)
            for name in ("shear_angle", "warp_direction", "weft_direction", "N", "fibre_strain",
                         "curvature", "M", "contact_pressure", "in_plane_stability_margin"):
                compat.scatter_forward(fn[name])
            for name in self._names():
                compat.write_xdmf_function(out["file"], fn[name], t)
            frame[p.name] = {name: fn[name].x.array.copy() for name in self._names()}
        self.recorded.append((t, frame))

    def _names(self):
        names = []
        for f in ("displacement", "position", "shear_angle"):
            if f in self.fields:
                names.append(f)
        if "fibre_directions" in self.fields:
            names += ["warp_direction", "weft_direction"]
        for f in ("N", "fibre_strain", "curvature", "M", "contact_pressure",
                  "in_plane_stability_margin"):
            if f in self.fields:
                names.append(f)
        return names

    def close(self) -> None:
        for out in self.files:
            out["file"].close()
        self.files = []
