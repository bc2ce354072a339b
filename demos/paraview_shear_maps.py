# # Shear maps on the formed shape, rendered by ParaView
#
# A pvpython script (ParaView's own Python; it needs nothing of fenicsx_drape): it reads a result
# directory, takes the last frame of every ply's PLY.xdmf, moves each ply's flat mesh to its
# formed shape with *Warp By Vector* on `displacement`, colours it by `shear_angle` with one
# colour range shared by all plies, and writes
#
# - OUTPUT/shear_maps.png: every ply's view side by side (a 2x2 grid for four plies),
# - OUTPUT/shear_map_PLY.png: one image per ply,
# - OUTPUT/paraview_shear_maps.json: what it used, per ply the time of the frame, the bounds of
#   the warped ply (ParaView's data information) and its shear range, and the shared range;
#   the same is printed.
#
# ## Running it
#
# ```
# pvpython demos/paraview_shear_maps.py results/hemisphere --output results/hemisphere/paraview
# xvfb-run -a -s "-screen 0 1920x1080x24" pvpython demos/paraview_shear_maps.py RESULT_DIR --output DIR
# ```
#
# Debian's ParaView (`apt-get install paraview`; 5.11 on Debian 12, 5.13 on Debian 13) renders
# through X only: on a machine without a display run it under `xvfb-run -a` (package `xvfb`; the
# second line, a 24-bit screen: xvfb-run's default is 8 bits); its `--force-offscreen-rendering`
# still opens an X window and fails without one.
#
# ## What the files hold
#
# A run writes per ply one XDMF time series (fenicsx_drape/output/frames.py): the flat
# reference mesh (X, Y) once, and per frame one grid with all the fields of that time, among them
# `displacement` = x − (X, Y, 0), so that the warped mesh (scale factor 1) is the current position
# x, the ply's height included. Result directories written by earlier versions (one collection
# per field, displacement x − X) open in ParaView as one block per field: the script refuses them
# (run the scene again).

import argparse
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from paraview import simple as pv

parser = argparse.ArgumentParser(description="shear maps of every ply on its formed shape (ParaView)")
parser.add_argument("result_dir", metavar="RESULT_DIR", help="a run's directory (results.json, PLY.xdmf)")
parser.add_argument("--output", "-o", required=True, metavar="DIR", help="where the PNGs and the JSON go")
parser.add_argument("--size", type=int, default=800, metavar="PIXELS", help="width and height of one ply's view")
args = parser.parse_args()
result_dir = Path(args.result_dir)
out_dir = Path(args.output)
out_dir.mkdir(parents=True, exist_ok=True)

# ## The plies
#
# results.json lists the XDMF files of the run (`outputs`, one per ply, in the order of the
# scene's plies, the lowest first). A file of the current layout has the domain `Information`
# `displacement_reference`, which says that `displacement` is measured from the flat mesh.

results = json.loads((result_dir / "results.json").read_text())
files = [result_dir / name for name in results.get("outputs") or []]
if not files:
    sys.exit(f"{result_dir}: results.json lists no XDMF outputs (run with output.frames > 0)")
for path in files:
    domain = ET.parse(path).getroot().find("Domain")
    if domain is None or domain.find("Information[@Name='displacement_reference']") is None:
        sys.exit(f"{path}: written by an earlier version (one XDMF collection per field, "
                 f"displacement x - X): run the scene again")

# ## The formed plies
#
# Per ply: the XDMF reader, its last time step, the warp by `displacement` (scale 1: the exact
# current positions) and the bounds and shear range of the warped data at that time.

plies = []
for path in files:
    reader = pv.Xdmf3ReaderS(registrationName=path.stem, FileName=[str(path)])
    reader.UpdatePipelineInformation()
    times = list(reader.TimestepValues) if reader.TimestepValues else [0.0]
    t = times[-1]
    warped = pv.WarpByVector(registrationName=f"{path.stem}_formed", Input=reader)
    warped.Vectors = ["POINTS", "displacement"]
    warped.ScaleFactor = 1.0
    warped.UpdatePipeline(t)
    info = warped.GetDataInformation()
    shear = warped.CellData["shear_angle"].GetRange()
    plies.append({"name": path.stem, "file": path.name, "time": t, "frames": len(times),
                  "source": warped, "bounds": list(info.GetBounds()),
                  "points": info.GetNumberOfPoints(), "cells": info.GetNumberOfCells(),
                  "shear_range": list(shear)})

# ## One colour range
#
# The colour map of `shear_angle` spans the smallest to the largest shear angle of all plies at
# their last frame, so that the same colour is the same angle on every ply.

colour_range = [min(p["shear_range"][0] for p in plies), max(p["shear_range"][1] for p in plies)]
lut = pv.GetColorTransferFunction("shear_angle")
lut.ApplyPreset("Cool to Warm", True)
lut.AutomaticRescaleRangeMode = "Never"
lut.RescaleTransferFunction(colour_range[0], colour_range[1])
pv.GetOpacityTransferFunction("shear_angle").RescaleTransferFunction(colour_range[0], colour_range[1])

# ## The views
#
# One render view per ply, at the time of its last frame, looking down on the formed shape from
# above at an angle (z up), the colour bar in degrees; the views go into one layout, a grid of
# 2 columns (a layout cell k splits into the cells 2k + 1 and 2k + 2).


def split(layout, cell, parts, vertical):
    """Split the layout's ``cell`` into ``parts`` equal cells; returns their indices."""
    if parts == 1:
        return [cell]
    if vertical:
        layout.SplitVertical(cell, 1.0 / parts)
    else:
        layout.SplitHorizontal(cell, 1.0 / parts)
    return [2 * cell + 1] + split(layout, 2 * cell + 2, parts - 1, vertical)


columns = 2 if len(plies) > 1 else 1
rows = (len(plies) + columns - 1) // columns
layout = pv.CreateLayout("shear maps")
cells = [c for col in split(layout, 0, columns, False) for c in split(layout, col, rows, True)]
# column-major cells -> row-major order of the plies
order = [cells[(k % columns) * rows + k // columns] for k in range(len(plies))]
views = []
for k, p in enumerate(plies):
    view = pv.CreateView("RenderView")
    view.ViewSize = [args.size, args.size]
    view.ViewTime = p["time"]
    view.UseColorPaletteForBackground = 0
    view.Background = [1.0, 1.0, 1.0]
    view.OrientationAxesVisibility = 1
    layout.AssignView(order[k], view)
    display = pv.Show(p["source"], view)
    pv.ColorBy(display, ("CELLS", "shear_angle"))
    display.LookupTable = lut
    display.SetScalarBarVisibility(view, True)
    bar = pv.GetScalarBar(lut, view)
    bar.Title = "shear angle"
    bar.ComponentTitle = "[deg]"
    bar.TitleColor = bar.LabelColor = [0.0, 0.0, 0.0]
    bar.AutomaticLabelFormat = 0
    bar.LabelFormat = "%-#.1f"
    bar.RangeLabelFormat = "%-#.2f"
    label = pv.Text(registrationName=f"{p['name']}_label", Text=f"{p['name']}, t = {p['time']:.4g} s")
    label_display = pv.Show(label, view)
    label_display.Color = [0.0, 0.0, 0.0]
    label_display.WindowLocation = "Upper Left Corner"
    b = p["bounds"]
    centre = [0.5 * (b[0] + b[1]), 0.5 * (b[2] + b[3]), 0.5 * (b[4] + b[5])]
    view.CameraFocalPoint = centre
    view.CameraPosition = [centre[0] + 1.0, centre[1] - 1.0, centre[2] + 1.6]
    view.CameraViewUp = [0.0, 0.0, 1.0]
    view.ResetCamera()
    pv.Render(view)
    p["image"] = f"shear_map_{p['name']}.png"
    pv.SaveScreenshot(str(out_dir / p["image"]), view, ImageResolution=[args.size, args.size])
    views.append(view)

pv.SaveScreenshot(str(out_dir / "shear_maps.png"), layout, SaveAllViews=1,
                  ImageResolution=[columns * args.size, rows * args.size])

# ## What was used
#
# The bounds are ParaView's (the warped data at the frame's time): the test suite compares them
# with the positions the run wrote, and the colour range with the shear angles
# (tests/test_paraview.py).

summary = {"result_dir": str(result_dir), "colour_range": colour_range,
           "image": "shear_maps.png",
           "plies": {p["name"]: {k: p[k] for k in ("file", "time", "frames", "points", "cells",
                                                   "bounds", "shear_range", "image")}
                     for p in plies}}
(out_dir / "paraview_shear_maps.json").write_text(json.dumps(summary, indent=1))
for p in plies:
    b = p["bounds"]
    print(f"{p['name']}: t = {p['time']:.6g} s, formed bounds x [{b[0]:.3f}, {b[1]:.3f}] "
          f"y [{b[2]:.3f}, {b[3]:.3f}] z [{b[4]:.3f}, {b[5]:.3f}] mm, shear "
          f"[{p['shear_range'][0]:.3f}, {p['shear_range'][1]:.3f}] deg")
print(f"colour range (all plies): [{colour_range[0]:.3f}, {colour_range[1]:.3f}] deg")
print(f"images in {out_dir}: shear_maps.png, " + ", ".join(p["image"] for p in plies))
print(json.dumps(summary))
