"""The ``post`` verb: everything of :mod:`fenicsx_drape.post` for one result directory,
PNGs, per-ply VTU and ``postprocess.json``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fenicsx_drape.output.jsonfile import write_json_atomic
from fenicsx_drape.post.metrics import (MERIDIAN_ANGLES, WRINKLE_FIELD, draw_in, flange_waves,
                                        hemisphere_tool_distance, linear_triangles,
                                        mirror_symmetry, punch_curve, sample_ray,
                                        wrinkle_indicator)
from fenicsx_drape.post.plots import (plot_draw_in, plot_meridians, plot_punch_force,
                                      plot_shear_maps, plot_wrinkles)
from fenicsx_drape.post.reading import load_result


def _polar(p, c=(0.0, 0.0)):
    dx, dy = p[0] - c[0], p[1] - c[1]
    return {"r": float(math.hypot(dx, dy)), "theta_deg": float(math.degrees(math.atan2(dy, dx)))}


def postprocess(result_dir, out_dir=None, wrinkle_radius=None, wrinkle_threshold=0.5,
                use_tools=True, log=print) -> dict:
    """Everything of :mod:`fenicsx_drape.post` for one result directory: PNGs, per-ply VTU (final shape with
    shear_angle and wrinkle_amplitude) and ``postprocess.json`` into ``out_dir``
    (default RESULT_DIR/post). Returns the summary."""
    res = load_result(result_dir)
    out = Path(out_dir) if out_dir is not None else Path(result_dir) / "post"
    out.mkdir(parents=True, exist_ok=True)
    plies, tooling, results = res["plies"], res["tooling"], res["results"]
    tool_pos = {k: v["displacement"][-1] for k, v in (results.get("tool_forces") or {}).items()}
    summary = {"result_dir": str(res["dir"]), "scene": results.get("scene"),
               "scene_file_used": res["scene_file"], "time": plies[0]["time"],
               "definitions": {
                   "shear_angle_deg": "cell value of the last frame (the ply's XDMF, DG0)",
                   "draw_in_mm": "-u·e_r at the reference corner/mid-edge point, e_r radial from the tool axis; > 0 inwards",
                   "meridian": "ray from the pole in the projected current configuration; s = arc length along the surface",
                   "wrinkle_amplitude_mm": "|normal deviation| from a local quadratic least-squares fit over radius rho "
                                           "(or from the tool/stack surface where |d| <= band); "
                                           "see fenicsx_drape.post.metrics.wrinkle_indicator",
                   "flange_waves": "rise u_z of the ply above the flat blank on rings r = holder inner radius + 5/15/25 mm "
                                   "(current configuration), binned by polar angle: amplitude (max-min)/2, mean lift, "
                                   "crests; see fenicsx_drape.post.metrics.flange_waves"},
               "plies": {}, "meridians": {}}
    drawins, wrinkles, meridians = [], [], {}
    n_plies = len(plies)
    for k, p in enumerate(plies):
        # radial directions and meridians from the tool axis (x = y = 0) when there are tools,
        # else from the centre of the ply's reference box
        center = ((0.0, 0.0) if tooling is not None else
                  tuple(0.5 * (p["X"][:, :2].min(axis=0) + p["X"][:, :2].max(axis=0))))
        gam = p["cell"].get("shear_angle")
        info = {}
        if gam is not None:
            tri, parent = linear_triangles(p["cells"])
            cen = p["x"][tri].mean(axis=1)
            j = int(np.argmax(np.abs(gam[parent])))
            info["shear_angle_deg"] = {"max_abs": float(np.abs(gam).max()), "max": float(gam.max()),
                                       "min": float(gam.min()), "p99_abs": float(np.percentile(np.abs(gam), 99)),
                                       "max_abs_at": {"position": cen[j].tolist(), **_polar(cen[j], center)}}
            meridians[p["name"]] = {f"{a:g}": sample_ray(p["x"], p["cells"], gam, a, center)
                                    for a in MERIDIAN_ANGLES}
            if p.get("warp_angle") is not None:
                r_sym = tooling.opening_radius if tooling is not None else None
                info["shear_symmetry_deg"] = {
                    name: mirror_symmetry(p["x"], p["cells"], gam, p["warp_angle"] + off, center, r_sym)
                    for name, off in (("warp_axis", 0.0), ("weft_axis", 90.0))}
        d = draw_in(p["X"], p["u"], p["cells"], center)
        drawins.append(d)
        info["draw_in_mm"] = {name: {"draw_in": v["draw_in"], "tangential": v["tangential"],
                                     "reference": v["reference"], "final": v["final"]}
                              for name, v in d["points"].items()}
        info["draw_in_mm"]["max"] = d["max_draw_in"]
        info["draw_in_mm"]["min"] = d["min_draw_in"]
        dist = None
        if use_tools and tooling is not None and p["thickness"]:
            dist = hemisphere_tool_distance(tooling, tool_pos, k, n_plies, p["thickness"])
        w = wrinkle_indicator(p["x"], p["cells"], radius=wrinkle_radius, tool_distance=dist,
                              threshold=wrinkle_threshold)
        wrinkles.append(w)
        info["wrinkle"] = {"max_amplitude_mm": w["max_amplitude"],
                           "max_deviation_signed_mm": float(w["deviation"][w["max_node"]]),
                           "at": {"position": w["max_position"], **_polar(w["max_position"], center),
                                  "reference": p["X"][w["max_node"]].tolist()},
                           "threshold_mm": w["threshold"], "area_above_threshold_mm2": w["area_above_threshold"],
                           "fit_radius_mm": w["radius"], "mesh_size_mm": w["mesh_size"],
                           "nodes_on_tool": int(w["on_tool"].sum()), "tool_reference": dist is not None,
                           "band_mm": w["band"]}
        if tooling is not None:
            # rings under the blank holder, 5 / 15 / 25 mm outside its inner edge
            r0 = float(tooling.holder_inner)
            info["flange_waves"] = flange_waves(p["x"], p["u"][:, 2], [r0 + 5.0, r0 + 15.0, r0 + 25.0],
                                                center)
        summary["plies"][p["name"]] = info
        _write_vtu(out / f"{p['name']}_final.vtu", p, w)
    summary["meridians"] = {name: {a: {key: np.asarray(v).tolist() for key, v in s.items()}
                                   for a, s in m.items()} for name, m in meridians.items()}
    files = []
    if meridians:
        names = " / ".join(p["name"] for p in plies)
        files.append(plot_shear_maps(plies, out / "shear_maps.png", tooling,
                                     title=f"{results.get('scene', '')}: shear angle of {names} at "
                                           f"t = {plies[0]['time']:.4g} s (final frame)"))
        files.append(plot_meridians(meridians, out / "meridians.png", tooling))
    files.append(plot_draw_in(plies, drawins, out / "draw_in.png", tooling))
    files.append(plot_wrinkles(plies, wrinkles, out / "wrinkles.png", tooling))
    if (results.get("tool_forces") or {}).get("punch"):
        files.append(plot_punch_force(results, out / "punch_force.png"))
        s, f = punch_curve(results)
        summary["punch"] = {"max_force_N": float(f.max()), "at_stroke_mm": float(s[int(np.argmax(f))]),
                            "final_force_N": float(f[-1]), "final_stroke_mm": float(s[-1])}
    e = results.get("energies") or {}
    if e:
        summary["energies"] = {k: e.get(k) for k in ("external", "internal", "kinetic", "friction",
                                                     "damping", "balance_error")}
    summary["checks"] = run_checks(results, plies[0]["thickness"])
    summary["files"] = [f.name for f in files] + [f"{p['name']}_final.vtu" for p in plies]
    write_json_atomic(out / "postprocess.json", summary)
    log(f"post-processing of {res['dir']} written to {out}: " + ", ".join(summary["files"]))
    return summary


def run_checks(results, thickness=None) -> dict:
    """The run-quality targets of the hemisphere forming runs, from results.json: |energy balance
    error| ≤ 1 %, max kinetic/internal energy ratio ≤ 5 % (second half of the run, as the solver
    reports it), max penetration ≤ 5 % of the ply thickness. Each: {"value", "limit", "ok"}."""
    out = {}
    e = (results.get("energies") or {}).get("balance_error")
    if e is not None:
        out["energy_balance_error"] = {"value": e, "limit": 0.01, "ok": abs(e) <= 0.01}
    c = results.get("contact") or {}
    if c.get("kinetic_internal_ratio_max") is not None:
        v = c["kinetic_internal_ratio_max"]
        out["kinetic_over_internal_max"] = {"value": v, "limit": 0.05, "ok": v <= 0.05}
    h = results.get("history") or {}
    if h.get("energies") and h.get("time"):
        t = np.asarray(h["time"], dtype=float)
        K = np.array([e.get("kinetic", 0.0) for e in h["energies"]])
        U = np.array([e.get("internal", 0.0) for e in h["energies"]])
        q = np.where(U > 0, K / np.where(U > 0, U, 1.0), np.inf)
        late = t >= 0.5 * t[-1]
        i = int(np.flatnonzero(late)[np.argmax(q[late])])
        out["kinetic_over_internal_history"] = {"value": float(q[i]), "at_time": float(t[i]),
                                                "final": float(q[-1]), "limit": 0.05,
                                                "ok": bool(q[i] <= 0.05),
                                                "note": "max over the history frames of the second half"}
    if c.get("max_penetration") is not None and thickness:
        v = c["max_penetration"] / thickness
        out["penetration_over_thickness"] = {"value": v, "limit": 0.05, "ok": v <= 0.05,
                                             "tool": c.get("max_penetration_tool", 0.0) / thickness,
                                             "ply": c.get("max_penetration_ply", 0.0) / thickness}
    return out


def _write_vtu(path, ply, w):
    """Final deformed ply (linear triangles) with shear_angle (cell) and wrinkle_amplitude,
    wrinkle_deviation (point) for ParaView; skipped silently without meshio."""
    try:
        import meshio
    except ImportError:        # pragma: no cover
        return
    tri, parent = linear_triangles(ply["cells"])
    cell_data = {k: [np.asarray(v)[parent]] for k, v in ply["cell"].items() if np.ndim(v) == 1}
    meshio.write(str(path), meshio.Mesh(ply["x"], [("triangle", tri)],
                                        point_data={WRINKLE_FIELD: w["amplitude"],
                                                    "wrinkle_deviation": w["deviation"],
                                                    "displacement": ply["u"]},
                                        cell_data=cell_data))
