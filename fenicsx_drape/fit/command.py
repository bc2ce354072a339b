"""``fenicsx-drape fit shear|bending``: read the test data, fit, write the results.

Writes, next to the CSV (or in ``--output``), ``STEM_fit.toml`` (the ``[material]`` lines),
``STEM_fit.json`` (parameters, residuals, per-specimen values) and ``STEM_fit.png`` (data
against fit; not for Peirce overhangs, which are single numbers), STEM the CSV's name.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from fenicsx_drape.fit import bending, shear
from fenicsx_drape.fit.c12basis import C12Basis
from fenicsx_drape.fit.csvdata import FitDataError
from fenicsx_drape.fit.figures import plot_profile_fit, plot_shear_fit
from fenicsx_drape.fit.testdata import (read_bias_extension, read_peirce, read_picture_frame,
                                        read_profile)


def fit_main(args, log) -> int:
    """Run ``fit shear`` or ``fit bending`` from parsed arguments; 0 done, 2 bad input."""
    try:
        if args.fit_test == "shear":
            paths = fit_shear_command(args, log)
        else:
            paths = fit_bending_command(args, log)
    except (FitDataError, ValueError, OSError) as exc:
        print(f"fenicsx-drape fit: error: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        log(f"wrote {p}")
    return 0


def _targets(csv_path, output):
    csv_path = Path(csv_path)
    out = Path(output) if output else csv_path.parent
    out.mkdir(parents=True, exist_ok=True)
    stem = csv_path.stem
    return (out / f"{stem}_fit.toml", out / f"{stem}_fit.json", out / f"{stem}_fit.png")


def shear_basis(degree, table_nodes, gamma_max) -> C12Basis:
    """The polynomial of ``degree``, or a table of ``table_nodes`` nodes up to ``gamma_max``."""
    if table_nodes is not None:
        return C12Basis("table", nodes=shear.default_table_nodes(gamma_max, table_nodes))
    return C12Basis("polynomial", degree=degree)


def fit_shear_command(args, log) -> list:
    if args.bias_extension:
        if args.length is None or args.width is None:
            raise ValueError("--bias-extension needs --length and --width (mm)")
        csv_path = args.bias_extension
        d, F = read_bias_extension(csv_path)
        test = shear.BiasExtension(args.length, args.width)
        try:
            test.check(d)
        except ValueError as exc:
            raise FitDataError(f"{csv_path}: {exc}") from None
        gamma = test.gamma(d)
        basis = shear_basis(args.degree, args.table, _gamma_max(gamma, args.max_shear))
        fit = shear.fit_bias_extension(d, F, args.length, args.width, basis, args.max_shear)
        source = f"({Path(csv_path).name}, {args.length:g} × {args.width:g} mm)"
    else:
        if args.side is None:
            raise ValueError("--picture-frame needs --side (mm)")
        csv_path = args.picture_frame
        gamma, Fs = read_picture_frame(csv_path, args.side)
        basis = shear_basis(args.degree, args.table, _gamma_max(gamma, args.max_shear))
        fit = shear.fit_picture_frame(gamma, Fs, args.side, basis, args.max_shear)
        source = f"({Path(csv_path).name}, frame side {args.side:g} mm)"
    toml_path, json_path, png_path = _targets(csv_path, args.output)
    lines = fit.toml_lines(source)
    toml_path.write_text(lines)
    json_path.write_text(json.dumps(shear_summary(fit), indent=1))
    plot_shear_fit(fit, png_path)
    gmax = np.degrees(np.max(fit.gamma))
    if gmax > shear.THREE_ZONE_LIMIT_DEG and isinstance(fit.test, shear.BiasExtension):
        log(f"note: the data reach γ_A = {gmax:.1f}°; the three-zone kinematics follow "
            f"experiments to ≈ 30–35° (--max-shear limits the fit)")
    log(f"{fit.test.name}: {fit.y.size} points, rms residual {fit.rms:.4g} N "
        f"({100 * fit.relative_rms:.2f} % of the largest force), largest {fit.max_error:.4g} N")
    log(lines.rstrip())
    return [toml_path, json_path, png_path]


def _gamma_max(gamma, max_shear_deg):
    g = float(np.max(gamma))
    return min(g, np.radians(max_shear_deg)) if max_shear_deg is not None else g


def shear_summary(fit) -> dict:
    """The fit as plain data (results of ``fit shear``)."""
    out = {"test": fit.test.name, "kind": fit.basis.kind, "params": fit.params.tolist(),
           "points": int(fit.y.size), "rms_N": fit.rms, "relative_rms": fit.relative_rms,
           "max_error_N": fit.max_error, "constrained_positive": fit.constrained,
           "shear_range_deg": [float(np.degrees(np.min(fit.gamma))),
                               float(np.degrees(np.max(fit.gamma)))]}
    if fit.basis.kind == "table":
        out["nodes_rad"] = fit.basis.nodes.tolist()
    return out


def fit_bending_command(args, log) -> list:
    csv_path = args.peirce or args.profile
    if args.peirce:
        directions, overhangs = read_peirce(csv_path)
        fits = bending.fit_peirce(directions, overhangs, args.areal_density, args.gravity,
                                  args.angle)
    else:
        directions, overhangs, x, z = read_profile(csv_path)
        try:
            fits = bending.fit_profile(directions, overhangs, x, z, args.areal_density,
                                       args.gravity)
        except ValueError as exc:
            raise FitDataError(f"{csv_path}: {exc}") from None
    toml_path, json_path, png_path = _targets(csv_path, args.output)
    lines = bending.toml_lines(fits, f"({Path(csv_path).name})")
    toml_path.write_text(lines)
    json_path.write_text(json.dumps({d: {"key": f.key, "method": f.method, "D": f.D,
                                         "residual": f.residual, "specimens": f.specimens}
                                     for d, f in fits.items()}, indent=1))
    paths = [toml_path, json_path]
    if args.profile:
        plot_profile_fit(fits, x, z, directions, overhangs, png_path)
        paths.append(png_path)
    log(lines.rstrip())
    return paths
