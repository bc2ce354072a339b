r"""Reading a result directory: results.json and the XDMF/HDF5 series of every ply.

What the XDMF holds (fenicsx_drape/output/frames.py): the flat reference mesh (geometry "XY",
the ply's z is not in the file), ``displacement`` at the mesh nodes (P1: the vertex values of
the P2 positions of a degree-2 ply), cell fields (``shear_angle`` in degrees,
``contact_pressure``, …, and the 3-vectors ``warp_direction``, ``N``, ``curvature``, …) on the
cells of that mesh (result directories of earlier versions written with dolfinx 0.5.2 hold the
3-vectors at the nodes: they are read as node fields, as written), and for a degree-2 ply
``midside_position``, the current positions of every cell's three mid-side nodes, 9 values per
cell (an (m, 9) cell field; results of earlier versions have none). A mesh written with 6-node
triangles is split into 4 linear triangles per cell (cell values repeated). Both layouts are read: the
current one (one temporal collection, every step with all its fields, the mesh in the first
step; the domain's
``Information`` ``displacement_reference`` marks that ``displacement`` is x − (X, Y, 0), from
the flat mesh as written) and the earlier one (one collection per field; ``displacement`` is
x − X). Either way the returned ``x`` is the current position and ``u`` = x − X with X the
reference position including the ply's height z₀. z₀ comes, in this order, from the XDMF
(``Information`` ``reference_height``, current layout), from ``results["plies"][name]["z"]``
if present, else from the scene file (after [tooling] ply placement), else 0 (then only tool
distances and the z of ``u`` are affected).
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np

from fenicsx_drape.scene import load_scene
from fenicsx_drape.model.placement import hemisphere_tooling, ply_heights
from fenicsx_drape.tools.hemisphere import HemisphereTooling


class ResultError(ValueError):
    """A result directory that cannot be post-processed (missing or partial)."""


def _parse_xdmf(path: Path) -> dict:
    """Mesh and per-time datasets of one XDMF file (only what a run writes)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ResultError(f"{path}: unreadable XDMF ({exc})") from None
    dom = root.find("Domain")
    grids = dom.findall("Grid") if dom is not None else []
    # the mesh: dolfinx's mesh grid (earlier layout), or the first step of the collection
    mesh = next((g for g in grids if g.get("GridType") == "Uniform"), None)
    if mesh is None:
        mesh = next((s for g in grids if g.get("GridType") == "Collection"
                     for s in g.findall("Grid") if s.find("Topology") is not None), None)
    if mesh is None:
        raise ResultError(f"{path}: no mesh grid")

    def item(el, what):
        di = el.find("DataItem") if el is not None else None
        if di is None or not (di.text or "").strip():
            raise ResultError(f"{path}: no {what} data")
        h5, _, dset = di.text.strip().partition(":")
        return path.parent / h5, dset

    topo = mesh.find("Topology")
    out = {"topology": item(topo, "topology"), "geometry": item(mesh.find("Geometry"), "geometry"),
           "nodes_per_cell": int(topo.get("NodesPerElement", 3)), "fields": {},
           "displacement_from_flat_mesh":
               dom.find("Information[@Name='displacement_reference']") is not None}
    z0 = dom.find("Information[@Name='reference_height']")
    out["z0"] = float(z0.get("Value")) if z0 is not None else None
    for g in grids:
        if g.get("GridType") != "Collection":
            continue
        for step in g.findall("Grid"):
            t = step.find("Time")
            for att in step.findall("Attribute"):
                out["fields"].setdefault(att.get("Name"), []).append(
                    (float(t.get("Value")) if t is not None else 0.0, att.get("Center"),
                     item(att, att.get("Name"))))
    return out


def _read(ref):
    h5, dset = ref
    if not h5.is_file():
        raise ResultError(f"HDF5 file {h5} is missing (partial result?)")
    try:
        with h5py.File(h5, "r") as f:
            return np.asarray(f[dset][...])
    except (KeyError, OSError) as exc:
        raise ResultError(f"{h5}: cannot read {dset} ({exc})") from None


def _find_scene(result_dir: Path, results: dict):
    """The scene of the run, from results["scene_file"] (relative to cwd, to the directory that
    holds results/, or to this checkout); None if not found or not loadable."""
    name = results.get("scene_file")
    if not name:
        return None, None
    cands = [Path(name), result_dir.parent.parent / name, Path(__file__).resolve().parents[2] / name]
    for c in cands:
        if c.is_file():
            try:
                return load_scene(c), str(c)
            except Exception:       # a scene that no longer validates: post-process without it
                return None, str(c)
    return None, None


def _tooling(results, scene):
    """HemisphereTooling of the run (results["tooling"] kwargs if present, else the scene)."""
    has = isinstance(results.get("tooling"), dict)
    if not has and (scene is None or scene.tooling is None):
        return None
    if has:
        return HemisphereTooling(**results["tooling"])
    return hemisphere_tooling(scene)


def load_result(result_dir, frame: int = -1) -> dict:
    """Read results.json and, per ply, the reference mesh and the fields of one frame.

    Returns ``{"dir", "results", "scene_file", "tooling", "plies": [{"name", "X" (n, 3),
    "cells" (m, 3|6), "time", "u" (n, 3), "x" (n, 3), "cell": {field: (m,) or (m, k)},
    "node": {field: (n, k)}, "thickness"}]}`` (cell fields of k > 1 values, the 3-vectors
    and ``midside_position``, as (m, k)): a field goes where the XDMF centres it. Raises :class:`ResultError` naming what is missing.
    """
    d = Path(result_dir)
    if not d.is_dir():
        raise ResultError(f"result directory {d} does not exist")
    rj = d / "results.json"
    if not rj.is_file():
        partial = sorted(p.name for p in d.glob(".partial-*"))
        raise ResultError(f"{d}: no results.json (the run has not finished"
                          + (f"; staging directories {partial} left" if partial else "") + ")")
    try:
        results = json.loads(rj.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ResultError(f"{rj}: malformed JSON ({exc})") from None
    outputs = results.get("outputs") or []
    if not outputs:
        raise ResultError(f"{d}: results.json lists no XDMF outputs (run with output.frames > 0)")
    scene, scene_file = _find_scene(d, results)
    tooling = _tooling(results, scene)
    zs = dict(zip((p.name for p in scene.plies), ply_heights(scene))) if scene is not None else {}
    warp = {p.name: p.warp_angle for p in scene.plies} if scene is not None else {}
    thick = ({p.name: scene.materials[p.material].thickness for p in scene.plies}
             if scene is not None else {})
    plies = []
    for fname in outputs:
        path = d / fname
        if not path.is_file():
            raise ResultError(f"{d}: {fname} listed in results.json is missing (partial result?)")
        name = Path(fname).stem
        x = _parse_xdmf(path)
        if "displacement" not in x["fields"]:
            raise ResultError(f"{path}: no displacement field (add it to output.fields)")
        X2 = _read(x["geometry"])
        cells = _read(x["topology"]).astype(np.int64)
        X = np.zeros((X2.shape[0], 3))
        X[:, :X2.shape[1]] = X2
        X[:, 2] += x["z0"] if x["z0"] is not None else _z0(name, results, zs)
        steps = x["fields"]["displacement"]
        t, _, ref = steps[frame]
        ply = {"name": name, "X": X, "cells": cells, "time": t, "node": {}, "cell": {},
               "thickness": thick.get(name, (results.get("plies", {}).get(name) or {}).get("thickness")),
               "times": [s[0] for s in steps], "warp_angle": warp.get(name)}
        for field, series in x["fields"].items():
            match = [s for s in series if abs(s[0] - t) <= 1e-12 * max(1.0, abs(t))] or [series[frame]]
            arr = _read(match[0][2])
            target = ply["cell"] if match[0][1] == "Cell" else ply["node"]
            target[field] = arr[:, 0] if arr.ndim == 2 and arr.shape[1] == 1 else arr
        u = np.zeros((X.shape[0], 3))
        u[:, :ply["node"]["displacement"].shape[1]] = ply["node"]["displacement"]
        if x["displacement_from_flat_mesh"]:        # x − (X, Y, 0)
            flat = X.copy()
            flat[:, 2] = 0.0
            ply["x"] = ply["node"]["position"] if "position" in ply["node"] else flat + u
            ply["u"] = ply["x"] - X
        else:                                       # earlier result directories: x − X
            ply["u"] = u
            ply["x"] = ply["node"]["position"] if "position" in ply["node"] else X + u
        plies.append(ply)
    return {"dir": d, "results": results, "scene_file": scene_file, "tooling": tooling,
            "plies": plies}


def _z0(name, results, zs) -> float:
    p = (results.get("plies") or {}).get(name) or {}
    if "z" in p:
        return float(p["z"])
    return float(zs.get(name, 0.0))

