# # Picture frame: uniform shear of a woven ply
#
# In the picture-frame test a square of fabric with its yarns along the frame's sides is held
# in a frame of four rigid bars pinned at the corners; pulling the frame along a diagonal turns
# the square into a rhombus and shears the fabric uniformly. With inextensible yarns the frame
# angle γ = 90° − 2θ is the fabric's shear angle everywhere (DESIGN §8), so the test checks the
# kinematics of the solver and the objectivity of the law: nothing may depend on where in the
# ply, or how the whole frame is oriented in space.
#
# Run: `.venv/bin/python demos/picture_frame.py` (about a minute). It writes
# results/picture_frame_demo/ with the XDMF series, results.json and a PNG of the shear map.
#
# ## The pinned-frame map
#
# The boundary nodes follow x = c + A(s)(X − c). With the yarns along x and y, the frame at
# shear angle γ maps the fibre directions to the unit vectors (cos γ/2, sin γ/2) and
# (sin γ/2, cos γ/2), so A = [[cos γ/2, sin γ/2], [sin γ/2, cos γ/2]] (tests/references.py,
# `picture_frame_affine`). During the ramp the scene uses `path = "pinned_frame"`: each side of
# the frame turns at constant length, as a real pin-jointed frame does. (A linear interpolation
# of A would shorten the yarns on the way, and a membrane without bending stiffness buckles
# under the slightest compression.)

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from references import picture_frame_affine, rotation_3d  # noqa: E402

from fenicsx_drape.output.frames import FrameWriter, commit_staging, staging_directory  # noqa: E402
from fenicsx_drape.run import prepare  # noqa: E402
from fenicsx_drape.scene import load_scene  # noqa: E402

out = ROOT / "results" / "picture_frame_demo"
gamma = np.radians(35.0)
A = picture_frame_affine(gamma)
print("frame map A =", A.round(6).tolist())

# ## Two runs: the frame as it is, and turned in space
#
# The second run composes the frame map with a rigid rotation of 70° about the axis (1, 2, 3),
# applied progressively with the same ramp: the ply is sheared and lifted out of its plane at
# once. The shear angle must not change.

runs = {"plane": [], "rotated": ["clamp.frame.rotation.axis=[1.0, 2.0, 3.0]",
                                 "clamp.frame.rotation.angle=70.0"]}
maps = {}
for name, sets in runs.items():
    scene = load_scene(ROOT / "demos" / "picture_frame.toml", sets + ["solver.progress_interval=30"])
    solver = prepare(scene, n_frames=scene.output.frames)
    stage = staging_directory(out / name, solver.comm)
    writer = FrameWriter(solver.comm, solver, stage, scene.output.fields)
    solver.run(writer)
    writer.close()
    commit_staging(stage, out / name, solver.comm)
    st = solver.plies[0]
    nc, nq = st.ply.wdet.shape
    g = np.degrees(np.abs(st.gamma.reshape(nc, nq).mean(axis=1)))
    print(f"{name}: shear angle min {g.min():.4f}°, max {g.max():.4f}°, frame 35°")
    # ## Positions against the exact homogeneous map
    Q = np.eye(3) if name == "plane" else rotation_3d((1.0, 2.0, 3.0), np.radians(70.0))
    A3 = np.eye(3)
    A3[:2, :2] = A
    c = np.array([25.0, 25.0, 0.0])
    X = st.ply.X.reshape(-1, 3)
    exact = c + (X - c) @ (Q @ A3).T
    print(f"{name}: max |x − x_exact| = {np.abs(st.ply.x.reshape(-1, 3) - exact).max():.2e} mm")
    # the first three dofs of a cell are its vertices (P1 and P2): triangles of the deformed ply
    maps[name] = (((st.ply.x.reshape(-1, 3) - c) @ Q + c)[:, :2], st.ply.cell_dofs[:, :3], g)

# ## The shear map
#
# Cell-wise shear angle on the deformed ply (for the rotated run, seen in the frame's own plane).

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.tri import Triangulation  # noqa: E402

fig, ax = plt.subplots(1, 2, figsize=(10, 4.4))
for a, (name, (xdef, triangles, g)) in zip(ax, maps.items()):
    tri = Triangulation(xdef[:, 0], xdef[:, 1], triangles)
    pc = a.tripcolor(tri, facecolors=g, vmin=34.8, vmax=35.2, cmap="coolwarm")
    a.set_aspect("equal")
    a.set_title(f"{name}: γ in [{g.min():.3f}°, {g.max():.3f}°]")
fig.colorbar(pc, ax=ax, label="shear angle [°]")
fig.savefig(out / "picture_frame.png", dpi=110)
print(f"written {out / 'picture_frame.png'}")
