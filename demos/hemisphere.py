# # Hemisphere forming of a 4-ply woven stack
#
# The hemisphere test is the standard benchmark of composite draping: a flat stack of woven
# plies is pushed by a hemispherical punch through the circular opening of a die while a
# blank holder presses its rim. A woven fabric hardly stretches along its yarns, so it takes
# the doubly curved shape by *in-plane shear* (the warp and weft turn towards each other, the
# "trellising" of a pin-jointed net) and by *sliding in* from the rim (draw-in). Where shear
# costs more than bending, it buckles out of plane instead: wrinkles. This demo runs the
# four-ply quasi-isotropic case of shared/DESIGN.md §9 and reads the three results that decide
# whether a preform is acceptable: the shear-angle map of each ply, the draw-in of its edges
# and the wrinkles; the punch force curve is the global check.
#
# Run it with
#
#     .venv/bin/python demos/hemisphere.py                     # run + post-process (12+ min)
#     .venv/bin/python demos/hemisphere.py --post-only results/hemisphere
#     .venv/bin/python demos/hemisphere.py --mesh-size 5        # → results/hemisphere_5mm
#
# `--set key=value` passes any scene override (shared/DESIGN.md §10) to the run. The plots and
# postprocess.json land in RESULT_DIR/post/ (the same as `fenicsx-drape post RESULT_DIR`), or
# in `--post-dir DIR`.
#
# ## The scene
#
# demos/hemisphere.toml holds the whole setup; every tool dimension is a key of [tooling]
# (fenicsx_drape/tools.py, `HemisphereTooling`), z up, mm:
#
# * **punch**: a hemisphere of radius R = 75 mm on a cylindrical shank, starting 1 mm above
#   the stack and moved 75 mm down with a smooth step in time (zero speed and acceleration at
#   both ends), so that at the end it has drawn a full hemisphere;
# * **die**: a plane at z = 0 with a circular opening of radius R + stack thickness + 2 mm
#   = 75 + 4 × 1.3 + 2 = 82.2 mm, rounded by a toroidal fillet of radius 10 mm (the fabric
#   slides over it into the opening);
# * **blank holder**: an annulus from 94.2 mm (opening + fillet + 2 mm) to 220 mm with a 5 mm
#   rounded inner edge, resting on the stack top, force-controlled: a rigid 20 kg body pushed
#   down by a prescribed 100 N (DESIGN §9) and free to rise when the flange thickens or
#   wrinkles (it rises about 5 mm here). A gap-controlled holder (`holder = {mode = "gap"}`,
#   held fixed on the stack) is the other option; it pinches the stack at its nominal
#   thickness, so its force is whatever the contact penalty makes of that pinch.
#
# The tools are rigid solids with exact signed distance g(x) and outward normal (spheres,
# cylinders, planes, tori are solids of revolution: g is the 2-D distance to the meridian
# profile); a tool given as a gmsh surface mesh goes through an exact closest-triangle search.
#
# ## Contact
#
# A node of a ply of thickness h touches a tool when g < h/2. The contact force is a penalty
# f_n = k (h/2 − g) with k = α m_node/Δt², so the penalty never lowers the explicit time step
# as long as the α a node carries sum to at most 4(1 − s²), s the time-step safety (the
# scene states its α and s); tangentially, regularised Coulomb friction (μ = 0.2 on the tools):
# an elastic stick predictor, returned to the cone |f_t| ≤ μ f_n when it slips. Neighbouring
# plies touch each other node-to-surface with the gap offset (h_a + h_b)/2 and μ = 0.2; their
# search (cKDTree) is refreshed only when a node has moved more than a skin distance. The run
# reports the largest penetration, the active contact nodes and the friction dissipation.
#
# ## The plies
#
# Four G1151 plies, 300 × 300 mm, 1.3 mm thick, [0/45/90/−45] from the die up. Each ply is
# meshed on its own fibre-aligned lattice (DESIGN §5): every triangle has two legs along
# warp and weft, which avoids the shear locking of unaligned triangles; so the ±45° plies have
# rotated lattices and the ply meshes do not match, which the node-to-surface contact allows.
# The default mesh is coarse (10 mm, P2); the full resolution is 2.5 mm (`--mesh-size 2.5`).
#
# ## Speed-ups of a quasi-static process
#
# Forming takes seconds; an explicit step is ~6 µs. The stroke is done in a fraction of a second
# (the scene's end_time; smooth ramp) and the yarn tension stiffness is scaled by 0.01 (the
# tension wave would otherwise set a 10× smaller step; yarn strains stay ~1 %). Both are only
# valid if inertia stays negligible: the run reports the largest kinetic/internal energy ratio
# over the second half of the stroke.

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fenicsx_drape.post import report  # noqa: E402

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
args = parser.parse_args()
scene = ROOT / "demos" / "hemisphere.toml"

# ## Running
#
# `run_scene` validates the scene, meshes the plies, places them on the die (ply k at
# z = (k + ½) h), builds the tools and the contact, runs the explicit loop and writes
# results.json (energies, contact report, tool forces, probes) and one XDMF series per ply
# (displacement, shear angle, fibre directions, contact pressure). Under `mpirun` every rank
# runs its share; the post-processing below is serial (rank 0).

if args.post_only:
    result_dir = Path(args.post_only)
    rank0 = True
else:
    from mpi4py import MPI

    from fenicsx_drape.run import run_scene

    overrides = list(args.overrides)
    result_dir = ROOT / "results" / "hemisphere"
    if args.mesh_size is not None:
        overrides += [f"ply.{k}.mesh.size={args.mesh_size}" for k in range(4)]
        result_dir = ROOT / "results" / f"hemisphere_{args.mesh_size:g}mm"
    result_dir = Path(args.output) if args.output else result_dir
    results = run_scene(scene, overrides=overrides, output=result_dir)
    rank0 = MPI.COMM_WORLD.rank == 0
if not rank0:
    sys.exit(0)

# ## Post-processing
#
# `fenicsx_drape.post` reads the result directory with h5py (no dolfinx needed) and
# takes the last frame. The shapes are shown in the current configuration x = X + u projected
# on the xy plane, where the tool circles (punch radius, die opening, fillet edge) are drawn:
#
# * **shear maps** (shear_maps.png): shear angle γ of every cell, one column per ply, seen from
#   the top and from the bottom (mirrored), on one symmetric colour scale. A 0/90 ply shears
#   most along the ±45° directions of the dome, a ±45 ply along 0° and 90°; swapping warp and
#   weft (0 ↔ 90, 45 ↔ −45) flips the sign of γ.
# * **draw-in** (draw_in.png): reference and final outline; at the corners and edge
#   mid-points d = −u·e_r, e_r the radial direction from the punch axis (d > 0: inwards).
# * **punch force** (punch_force.png): the z reaction of the fabric on the punch against the
#   stroke, from results.json tool_forces.
# * **meridians** (meridians.png): γ sampled along the rays at 0° and 45° from the pole in
#   the projected current shape, against the arc length along the surface.
# * **symmetry**: mirroring a ply about one of its yarn axes maps its yarn net onto itself
#   with γ reversed, so a forming symmetric about that axis has γ(M p) = −γ(p); postprocess.json
#   gives e_sym = |γ(p) + γ(M p)| over the dome (r ≤ die opening). A single 0/90 ply must be
#   symmetric (issue: within 0.5°); in the [0/45/90/−45] stack the mirror swaps the +45 and
#   −45 plies, which sit at different levels, so the stack is not exactly symmetric.
# * **wrinkles** (wrinkles.png): the out-of-plane deviation of each node from a local
#   quadratic least-squares fit over a radius ρ (default 4 mesh steps), or from the tool
#   surface (offset by the plies in between) where the ply lies closer to it.
#   The indicator sees undulations of wavelength λ ≲ ρ at full amplitude and treats λ ≳ 4ρ as
#   shape; fix ρ in mm (`--wrinkle-radius`) when comparing meshes.

post_dir = Path(args.post_dir) if args.post_dir else result_dir / "post"
summary = report.postprocess(result_dir, out_dir=post_dir, wrinkle_radius=args.wrinkle_radius)

# ## Reading the numbers
#
# postprocess.json holds all of them; the lines below are the ones the issue asks for, and the
# run-quality checks (energy balance within 1 %, kinetic energy below 5 % of the internal one,
# penetration below 5 % of the ply thickness) read from results.json. On the
# coarse mesh (10 mm) the largest wrinkle values sit on the die-fillet ring, where the 90° fold
# over a 10 mm fillet is one mesh step wide and a quadratic over ρ = 40 mm cannot follow it:
# they shrink with ρ (a shape error of the fit, not a wave), so wrinkling must be judged on a
# finer mesh with a fixed ρ. The flange rings (`flange_waves`: the rise of each ply above the
# flat blank on rings under the holder) say directly how far the light holder let the flange
# buckle.
#
# One more limit of the coarse answer: where the drawn-in flange compresses a yarn beyond the
# shear stiffness (C12 + N < 0) it turns in plane, and the first-gradient law has no length to
# set how wide that band is, so the flange-corner shear there depends on the lattice. The
# material key `in_plane_bending` (N·mm, the yarns' in-plane bending stiffness, a
# second-gradient term) gives that band a width of the material: run this scene with
# `--set material.G1151.in_plane_bending=10` to see its effect (README, *Wrinkles*; the
# single-ply lattices then agree within 0.36° up to r = 80 mm).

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
