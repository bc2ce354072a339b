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

# # Hemisphere forming of a 4-ply woven stack
#
# The hemisphere test is the standard benchmark of composite draping: a flat stack of woven
# plies is pushed by a hemispherical punch through the circular opening of a die while a
# blank holder presses its rim. A woven fabric hardly stretches along its yarns, so it takes
# the doubly curved shape by *in-plane shear* (the warp and weft turn towards each other, the
# "trellising" of a pin-jointed net) and by *sliding in* from the rim (draw-in). Where shear
# costs more than bending, it buckles out of plane instead: wrinkles.
#
# This demo runs the four-ply quasi-isotropic case (docs/verification.md, *Hemisphere
# forming*) and reads the three results that decide whether a preform is acceptable: the
# shear-angle map of each ply, the draw-in of its edges and the wrinkles; the punch force
# curve is the global check. It shows how to:
#
# - read a scene and change it through `key=value` overrides (mesh size, stroke),
# - run it with `run_scene`, in parallel under `mpirun`,
# - post-process the result directory (`fenicsx_drape.post`) and read the numbers.
#
# ## Running it
#
# ```
# .venv/bin/python demos/hemisphere.py                       # run + post-process (~2 min)
# mpirun -n 2 .venv/bin/python demos/hemisphere.py          # the same on 2 ranks
# .venv/bin/python demos/hemisphere.py --post-only results/hemisphere
# .venv/bin/python demos/hemisphere.py --mesh-size 5         # → results/hemisphere_5mm
# .venv/bin/python demos/hemisphere.py --quick               # 30 mm lattices, 20 mm stroke
# ```
#
# `--set key=value` passes any scene override (docs/scene-format.md §10) to the run. The
# plots and postprocess.json land in RESULT_DIR/post/ (the same as
# `fenicsx-drape post RESULT_DIR`), or in `--post-dir DIR`.

# +
import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no windows
from mpi4py import MPI

from fenicsx_drape.post import report
from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import load_scene

HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()  # a notebook runs in demos/
parser = argparse.ArgumentParser(description="hemisphere forming of a 4-ply stack, with post-processing")
parser.add_argument("--post-only", metavar="RESULT_DIR", default=None,
                    help="do not run: post-process an existing result directory")
parser.add_argument("--output", "-o", default=None, help="result directory (default: the scene's)")
parser.add_argument("--mesh-size", type=float, default=None, metavar="MM",
                    help="lattice step of every ply (scene default 10 mm; full resolution 2.5 mm)")
parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="scene override, e.g. tooling.holder.mode=\"force\"")
parser.add_argument("--post-dir", default=None, metavar="DIR",
                    help="where the plots and postprocess.json go (default RESULT_DIR/post)")
parser.add_argument("--wrinkle-radius", type=float, default=None, metavar="MM",
                    help="fit radius of the wrinkle indicator (default 4 mesh steps)")
parser.add_argument("--quick", action="store_true", default=os.environ.get("DRAPE_DEMO_QUICK") == "1",
                    help="30 mm lattices and a 20 mm stroke (also DRAPE_DEMO_QUICK=1): checks that the demo runs")
args = parser.parse_args([] if "ipykernel" in sys.modules else None)
comm = MPI.COMM_WORLD
scene_file = HERE / "hemisphere.toml"
# -

# ## The scene
#
# demos/hemisphere.toml holds the whole setup; every tool dimension is a key of `[tooling]`
# (`HemisphereTooling` in `fenicsx_drape.tools`), $z$ up, mm:
#
# * **punch**: a hemisphere of radius $R$ on a cylindrical shank, starting 1 mm above the
#   stack and moved down by the stroke with a smooth step in time (zero speed and acceleration
#   at both ends), so that at the end it has drawn a full hemisphere;
# * **die**: a plane at $z = 0$ with a circular opening of radius $R$ + stack thickness +
#   clearance, rounded by a toroidal fillet (the fabric slides over it into the opening);
# * **blank holder**: an annulus from the opening + fillet + 2 mm outwards, with a rounded
#   inner edge, resting on the stack top, force-controlled: a rigid body pushed down by a
#   prescribed force and free to rise when the flange thickens or wrinkles. A gap-controlled
#   holder (`holder = {mode = "gap"}`, held fixed on the stack) is the other option; it
#   pinches the stack at its nominal thickness, so its force is whatever the contact penalty
#   makes of that pinch.
#
# The tools are rigid solids with an exact signed distance $g(x)$ and outward normal (spheres,
# cylinders, planes and tori are solids of revolution: $g$ is the 2-D distance to the
# meridian profile); a tool given as a gmsh surface mesh goes through an exact
# closest-triangle search. The values, as the scene gives them:

scene = load_scene(scene_file)
t = scene.tooling
if comm.rank == 0:
    print("tooling:", json.dumps(t.dimensions), f"stroke {t.punch_stroke} mm,",
          f"holder {t.holder.mode} {t.holder.force} N, friction {t.tool_friction}")
    for p in scene.plies:
        m = scene.materials[p.material]
        print(f"{p.name}: {p.material}, {p.size[0]:g} x {p.size[1]:g} mm, h = {m.thickness} mm, "
              f"warp at {p.warp_angle:g}°, {p.mesh.kind} lattice {p.mesh.size:g} mm")
    print(f"end time {scene.solver.end_time} s, yarn tension {scene.solver.yarn_tension} "
          f"(stiffness x {scene.solver.tension_stiffness_scaling}), contact "
          f"{scene.contact.method}, time-step safety {scene.solver.time_step_safety}")

# ## Contact
#
# A node of a ply of thickness $h$ touches a tool when $g < h/2$. The scene's contact is
# *kinematic* (`[contact] method = "kinematic"`, docs/method.md §7): after the explicit
# predictor, every penetrating node is put back on the tool's offset surface $g = h/2$ and its
# velocity's normal part towards the tool removed; the impulse this takes is the contact force.
# Tangentially, Coulomb friction on the same impulses: the tangential velocity relative to the
# tool is stopped when that needs no more than $\mu$ times the normal impulse (stick), else
# reduced by exactly $\mu$ times it (slip). Neighbouring plies touch each other node-to-surface
# with the gap offset $(h_a + h_b)/2$, projected the same way with the impulse shared between
# the node and the triangle's nodes by their masses, so momentum is conserved; the projections
# of tools and pairs are swept in turn until the stack is free of penetration. Nothing here
# bounds the time step. Their search is refreshed only when a node has moved more than a skin
# distance. The run reports the largest penetration, the active contact nodes and the friction
# dissipation. (`method = "penalty"`, springs $k = \alpha m/\Delta t^2$ with regularised
# friction, is the other choice: demos/hemisphere_penalty.toml.)
#
# ## The plies
#
# Four G1151 plies, [0/45/90/−45] from the die up. Each ply is meshed on its own
# fibre-aligned lattice (docs/method.md §5): every triangle has two legs along warp and weft,
# which avoids the shear locking of unaligned triangles; so the ±45° plies have rotated
# lattices and the ply meshes do not match, which the node-to-surface contact allows. The
# default mesh is coarse (10 mm, P1: 3-node triangles whose yarn bending is computed from
# the turn between consecutive yarn edges, docs/method.md §4c); the full resolution is
# 2.5 mm (`--mesh-size 2.5`). A yarn pushed lengthwise buckles in the ply's plane unless
# something resists it: the material's `in_plane_bending` does (docs/method.md §4d).
#
# ## Speed-ups of a quasi-static process
#
# Forming takes seconds; an explicit step at the yarn-tension wave would be about 1.4 µs on
# the 10 mm lattice (150,000 steps). Here the yarn tension is solved implicitly
# (`[solver] yarn_tension = "implicit"`, docs/implicit-tension.md): after the predictor, the
# stretch of every warp and weft segment is corrected along each yarn line with its real
# compliance $1/C_{11}$, so the step is set by shear and bending (about 190 µs: 1164 steps).
# The stroke is done in a fraction of a second (the scene's end time; smooth ramp), valid only
# if inertia stays negligible: the run reports the largest kinetic/internal energy ratio over
# the second half of the stroke.
#
# In quick mode every ply is on a 30 mm lattice and the punch goes 20 mm down at the same
# speed as in the full stroke (the end time shortened in proportion): a run of seconds that
# goes through every line below, but far from a forming result (the kinetic energy is then
# not small against the little internal energy of so short a stroke).

overrides = list(args.overrides)
if args.quick:
    quick_stroke = 20.0
    overrides += [f"ply.{k}.mesh.size=30.0" for k in range(len(scene.plies))]
    overrides += [f"tooling.punch_stroke={quick_stroke}",
                  f"solver.end_time={scene.solver.end_time * quick_stroke / t.punch_stroke!r}"]
if args.mesh_size is not None:
    overrides += [f"ply.{k}.mesh.size={args.mesh_size}" for k in range(len(scene.plies))]
if args.post_only:
    result_dir = Path(args.post_only)
elif args.output:
    result_dir = Path(args.output)
elif args.quick:
    result_dir = Path(comm.bcast(tempfile.mkdtemp(prefix="hemisphere_demo_") if comm.rank == 0 else None))
elif args.mesh_size is not None:
    result_dir = HERE.parent / "results" / f"hemisphere_{args.mesh_size:g}mm"
else:
    result_dir = HERE.parent / "results" / "hemisphere"

# ## Running
#
# `run_scene` validates the scene, meshes the plies, places them on the die (ply $k$ at
# $z = (k + \frac{1}{2})h$), builds the tools and the contact, runs the explicit loop and
# writes results.json (energies, contact report, tool forces, probes) and one XDMF series per
# ply (displacement, shear angle, fibre directions, contact pressure). Under `mpirun` every
# rank runs its share; the post-processing below is serial (rank 0).

if not args.post_only:
    results = run_scene(scene_file, overrides=overrides, output=result_dir)
if comm.rank != 0:
    sys.exit(0)

# ## Post-processing
#
# `fenicsx_drape.post` reads the result directory with h5py (no dolfinx needed) and takes
# the last frame. The shapes are shown in the current configuration $x = X + u$ projected on
# the $xy$ plane, where the tool circles (punch radius, die opening, fillet edge) are drawn:
#
# * **shear maps** (shear_maps.png): shear angle $\gamma$ of every cell, one column per ply,
#   seen from the top and from the bottom (mirrored), on one symmetric colour scale. A 0/90
#   ply shears most along the ±45° directions of the dome, a ±45 ply along 0° and 90°;
#   swapping warp and weft (0 ↔ 90, 45 ↔ −45) flips the sign of $\gamma$.
# * **draw-in** (draw_in.png): reference and final outline; at the corners and edge
#   mid-points $d = -u \cdot e_r$, $e_r$ the radial direction from the punch axis ($d > 0$:
#   inwards).
# * **punch force** (punch_force.png): the $z$ reaction of the fabric on the punch against
#   the stroke, from results.json `tool_forces`.
# * **meridians** (meridians.png): $\gamma$ sampled along the rays at 0° and 45° from the
#   pole in the projected current shape, against the arc length along the surface.
# * **symmetry**: mirroring a ply about one of its yarn axes $M$ maps its yarn net onto
#   itself with $\gamma$ reversed, so a forming symmetric about that axis has
#   $\gamma(Mp) = -\gamma(p)$; postprocess.json gives $e_\mathrm{sym} = |\gamma(p) +
#   \gamma(Mp)|$ over the dome ($r \le$ die opening). A single 0/90 ply must be symmetric; in
#   the [0/45/90/−45] stack the mirror swaps the +45 and −45 plies, which sit at different
#   levels, so the stack is not exactly symmetric.
# * **wrinkles** (wrinkles.png): the out-of-plane deviation of each node from a local
#   quadratic least-squares fit over a radius $\rho$ (default 4 mesh steps), or from the tool
#   surface (offset by the plies in between) where the ply lies closer to it. The indicator
#   sees undulations of wavelength $\lambda \lesssim \rho$ at full amplitude and treats
#   $\lambda \gtrsim 4\rho$ as shape; fix $\rho$ in mm (`--wrinkle-radius`) when comparing
#   meshes.

post_dir = Path(args.post_dir) if args.post_dir else result_dir / "post"
summary = report.postprocess(result_dir, out_dir=post_dir, wrinkle_radius=args.wrinkle_radius)

# ## Reading the numbers
#
# postprocess.json holds all of them; the lines below are the ones a preform is judged by,
# and the run-quality checks (energy balance within 1 %, kinetic energy below 5 % of the
# internal one, penetration below 5 % of the ply thickness) read from results.json.

print(f"{'ply':6s} {'max |γ| [°]':>11s} {'draw-in mid / corner [mm]':>27s} {'wrinkle [mm] at r [mm]':>24s}"
      f" {'mirror e_sym p95 [°]':>21s}")
for name, p in summary["plies"].items():
    d = p["draw_in_mm"]
    mid = sum(d[k]["draw_in"] for k in ("mid_N", "mid_S", "mid_E", "mid_W")) / 4
    corner = sum(d[k]["draw_in"] for k in ("corner_NE", "corner_NW", "corner_SE", "corner_SW")) / 4
    w = p["wrinkle"]
    print(f"{name:6s} {p['shear_angle_deg']['max_abs']:11.1f} {mid:13.1f} / {corner:11.1f} "
          f"{w['max_amplitude_mm']:12.2f} at {w['at']['r']:6.1f} "
          f"{p.get('shear_symmetry_deg', {}).get('warp_axis', {}).get('p95', float('nan')):14.2f}")
if "punch" in summary:
    print(f"punch: max {summary['punch']['max_force_N']:.0f} N at {summary['punch']['at_stroke_mm']:.1f} mm")
for name, p in summary["plies"].items():
    if "flange_waves" in p:
        rings = ", ".join(f"r {g['radius']:.0f}: lift {g['mean']:.2f} ± {g['amplitude']:.2f} mm, {g['crests']} crests"
                          for g in p["flange_waves"]["rings"])
        print(f"{name} flange: {rings}")
if "energies" in summary:
    print("energies:", json.dumps(summary["energies"]))
for name, c in summary.get("checks", {}).items():
    print(f"check {name}: {c['value']:.4g} (limit {c['limit']:g}) {'ok' if c['ok'] else 'NOT MET'}")
print(f"plots and postprocess.json in {post_dir}")

# On the default 10 mm lattices every ply shears to about 42° at most (39.7–44.5°), along the
# diagonals of its own yarn net; the edge middles of the 0° and 90° plies draw in by 33–34 mm
# and their corners by 6–7 mm (the ±45° plies about 8–9 and 32–33 mm, the other way round), and
# the run meets its three quality targets (energy balance 1e-8, kinetic/internal 4.2 % over the
# second half, penetration 0.7 % of the ply), in 1164 steps. There is no closed form to compare
# with; the checks above, the symmetry of a single ply (`demos/hemisphere_1ply.toml`, mirror
# symmetric to round-off) and the plain explicit scheme on the same lattices at the real $C_{11}$
# (150 000 steps: docs/verification.md, "The forming demos on the implicit tension and
# kinematic contact") stand in for one: the shear at 88 meridian points agrees with it to
# 1.2° RMS, 5.3° at most. Its forces do not yet: the punch force peaks at 94 N against that
# run's 162 N, and the friction dissipated is 37 % of it: the force-controlled holder rests on
# the stack in only about a quarter of the steps (docs/method.md §7).
#
# Two limits of the coarse answer. The largest wrinkle values sit on the die-fillet ring,
# where the 90° fold over the 10 mm fillet is one mesh step wide and a quadratic over
# $\rho$ = 40 mm cannot follow it: they shrink with $\rho$ (a shape error of the fit, not a
# wave), so wrinkling must be judged on a finer mesh with a fixed $\rho$; the flange rings
# (`flange_waves`: the rise of each ply above the flat blank on rings under the holder) say
# directly how far the light holder let the flange buckle. And where the drawn-in flange
# compresses a yarn beyond the shear stiffness ($C_{12} + N < 0$) it turns in plane, and the
# first-gradient law has no length to set how wide that band is, so the flange-corner shear
# there depends on the lattice. The material key `in_plane_bending` (N·mm, the yarns'
# in-plane bending stiffness, a second-gradient term, docs/method.md §4d) gives that band a
# width of the material: this scene sets `in_plane_bending = 10` (with it, the single-ply
# lattices agree within 0.36° up to $r$ = 80 mm; `--set material.G1151.in_plane_bending=0`
# shows the difference).
