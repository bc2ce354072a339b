# ---
# jupyter:
#   jupytext:
#     formats: py:light
#     text_representation:
#       extension: .py
#       format_name: light
#       format_version: '1.5'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# # Picture frame: uniform shear of a woven ply
#
# This demo checks the kinematics of the explicit solver and the objectivity of the material
# law on the simplest forming test there is. It shows how to:
#
# - run a scene with `fenicsx_drape.run.run_scene`, with overrides of its keys,
# - read the result directory back (reference mesh, displacement and cell fields of the last
#   frame) with the post-processing reader,
# - compare positions and shear angles with the exact map.
#
# ## The test
#
# In the picture-frame test a square of fabric, its yarns along the sides, is held in a frame
# of four rigid bars pinned at the corners. Pulling the frame along a diagonal turns the square
# into a rhombus and shears the fabric *uniformly*: with inextensible yarns the frame angle is
# the shear angle $\gamma$ of the fabric everywhere (docs/verification.md). Nothing may depend
# on where in the ply a point is, or on how the whole frame is oriented in space.
#
# ## The pinned-frame map
#
# The boundary nodes follow $x = c + A(s)\,(X - c)$, $c$ the centre of the square and $s(t)$
# a smooth ramp from 0 to 1. With the yarns along $x$ and $y$, the frame at shear angle
# $\gamma$ maps the two fibre directions to the unit vectors $(\cos\frac{\gamma}{2},
# \sin\frac{\gamma}{2})$ and $(\sin\frac{\gamma}{2}, \cos\frac{\gamma}{2})$:
#
# $$
# A = \begin{pmatrix} \cos\frac{\gamma}{2} & \sin\frac{\gamma}{2} \\
#     \sin\frac{\gamma}{2} & \cos\frac{\gamma}{2} \end{pmatrix},
# \qquad |A e_1| = |A e_2| = 1, \qquad A e_1 \cdot A e_2 = \sin\gamma .
# $$
#
# The scene demos/picture_frame.toml gives $A$ for $\gamma = 35°$ (key `clamp.frame.affine`)
# with `path = "pinned_frame"`: during the ramp each side of the frame turns at constant
# length, as a real pin-jointed frame does. (A linear interpolation of $A$ would shorten the
# yarns on the way, and a membrane without bending stiffness buckles under the slightest
# compression.) The frame is then held while mass-proportional damping settles the interior,
# so the exact answer at the end is the homogeneous map itself, inside as on the boundary.
#
# ## Running it
#
# ```
# .venv/bin/python demos/picture_frame.py                # about a minute
# mpirun -n 2 .venv/bin/python demos/picture_frame.py   # the same on 2 ranks
# .venv/bin/python demos/picture_frame.py --quick       # coarser lattice, a few seconds
# ```
#
# It writes results/picture_frame_demo/ (or `--output DIR`): one result directory per run
# (results.json, XDMF series) and picture_frame.png.

# +
import argparse
import os
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no windows
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.tri import Triangulation
from mpi4py import MPI
from scipy.spatial.transform import Rotation

from fenicsx_drape.post.reading import load_result
from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import load_scene

HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()  # a notebook runs in demos/
parser = argparse.ArgumentParser(description="picture-frame test: uniform shear of a woven ply")
parser.add_argument("--quick", action="store_true", default=os.environ.get("DRAPE_DEMO_QUICK") == "1",
                    help="coarse lattice (also DRAPE_DEMO_QUICK=1): checks that the demo runs")
parser.add_argument("--output", "-o", default=None, help="output directory")
args = parser.parse_args([] if "ipykernel" in sys.modules else None)
comm = MPI.COMM_WORLD
# -

# In quick mode the lattice is twice as coarse (5 mm instead of 2.5 mm). The map is
# homogeneous, so the answer is the same on any lattice.

if args.output:
    out = Path(args.output)
elif args.quick:
    out = Path(comm.bcast(tempfile.mkdtemp(prefix="picture_frame_demo_") if comm.rank == 0 else None))
else:
    out = HERE.parent / "results" / "picture_frame_demo"
scene_file = HERE / "picture_frame.toml"
quick = ["ply.0.mesh.size=5.0"] if args.quick else []

# ## The frame map, read from the scene
#
# The shear angle follows from $A e_1 \cdot A e_2 = \sin\gamma$, the centre $c$ from the
# clamp:

scene = load_scene(scene_file)
frame = scene.clamps[0]
A = np.asarray(frame.affine_matrix)
gamma = np.arcsin(A[:, 0] @ A[:, 1])
c = np.array([*frame.center, 0.0])
if comm.rank == 0:
    print(f"frame map A = {A.round(6).tolist()}, shear angle γ = {np.degrees(gamma):.4f}°")

# ## Two runs: the frame as it is, and turned in space
#
# The second run composes the frame map with a rigid rotation $Q$ of 70° about the axis
# $(1, 2, 3)$ through $c$, applied progressively with the same ramp: the ply is sheared and
# lifted out of its plane at once, $x = c + Q(s\theta)\,A(s)\,(X - c)$. An objective law
# gives the same shear angle.

runs = {"plane": [], "rotated": ["clamp.frame.rotation.axis=[1.0, 2.0, 3.0]",
                                 "clamp.frame.rotation.angle=70.0"]}
for name, sets in runs.items():
    run_scene(scene_file, overrides=quick + sets + ["solver.progress_interval=30"], output=out / name)

# ## Positions and shear angle against the exact homogeneous map
#
# The reader gives, per ply, the reference nodes $X$, the current positions $x = X + u$ and the
# cell fields of the last frame (shear angle in degrees). The exact final position of every
# node is $c + Q A (X - c)$, with $A$ extended by $e_3 \mapsto e_3$. For the plot, the rotated
# ply is turned back by $Q^{T}$ into the frame's own plane.

maps = {}
errors = {}
if comm.rank == 0:
    for name in runs:
        ply = load_result(out / name)["plies"][0]
        r = load_scene(scene_file, runs[name]).clamps[0]
        Q = Rotation.from_rotvec(np.radians(r.rotation_angle) * np.asarray(r.rotation_axis)
                                 / np.linalg.norm(r.rotation_axis)).as_matrix()
        A3 = np.eye(3)
        A3[:2, :2] = A
        exact = c + (ply["X"] - c) @ (Q @ A3).T
        g = np.abs(ply["cell"]["shear_angle"])
        errors[name] = {"position_mm": float(np.abs(ply["x"] - exact).max()),
                        "shear_deg": float(np.abs(g - np.degrees(gamma)).max())}
        print(f"{name}: shear angle in [{g.min():.4f}°, {g.max():.4f}°] (exact "
              f"{np.degrees(gamma):.4f}°), max |x − x_exact| = {errors[name]['position_mm']:.2e} mm")
        maps[name] = (((ply["x"] - c) @ Q + c)[:, :2], ply["cells"][:, :3], g)

# ## The shear map
#
# Cell-wise shear angle on the deformed ply, on a colour scale of ±0.2° around the exact
# 35°: a uniform colour is the exact answer.

if comm.rank == 0:
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.4))
    g0 = np.degrees(gamma)
    for a, (name, (xy, triangles, g)) in zip(ax, maps.items()):
        pc = a.tripcolor(Triangulation(xy[:, 0], xy[:, 1], triangles), facecolors=g,
                         vmin=g0 - 0.2, vmax=g0 + 0.2, cmap="coolwarm")
        a.set_aspect("equal")
        a.set_title(f"{name}: γ in [{g.min():.3f}°, {g.max():.3f}°]")
    fig.colorbar(pc, ax=ax, label="shear angle [°]")
    fig.savefig(out / "picture_frame.png", dpi=110)
    print(f"written {out / 'picture_frame.png'}")

# In the plane the run ends on the homogeneous map to round-off (largest position error
# $2 \cdot 10^{-11}$ mm, every cell at 35.0000°). Turned in space, the shear angle stays
# within 0.003° of 35° and the positions within 0.01 mm of $c + QA(X - c)$ on the 2.5 mm
# lattice (measured; the quick 5 mm lattice gives the same to 0.002°): the law does not see
# the rigid rotation.
