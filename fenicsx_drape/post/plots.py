"""The figures of a post-processed run (matplotlib, Agg backend): shear maps, draw-in,
punch force, meridians, wrinkles."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fenicsx_drape.post.metrics import MERIDIAN_ANGLES, WRINKLE_FIELD, linear_triangles, punch_curve
from fenicsx_drape.post.reading import ResultError


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _target(path) -> Path:
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"output directory {path.parent} does not exist")
    return path


def _tool_circles(ax, tooling):
    """Punch radius (dotted), die opening (solid) and outer fillet edge (dashed), about x = y = 0."""
    if tooling is None:
        return
    th = np.linspace(0, 2 * np.pi, 181)
    for r, style, label in ((tooling.punch_radius, "k:", "punch"),
                            (tooling.opening_radius, "k-", "die opening"),
                            (tooling.opening_radius + tooling.die_fillet_radius, "k--", "fillet edge")):
        ax.plot(r * np.cos(th), r * np.sin(th), style, lw=0.8, label=label)


def plot_shear_maps(plies, path, tooling=None, field="shear_angle", title=None):
    """Shear angle (degrees, common symmetric colour scale) of every ply on its deformed shape
    projected on the xy plane, seen from the top (row 1) and from the bottom (row 2: x mirrored,
    as seen looking up), with the punch, die-opening and fillet-edge circles."""
    plt = _plt()
    path = _target(path)
    from matplotlib.tri import Triangulation
    vmax = max(float(np.nanmax(np.abs(p["cell"][field]))) for p in plies)
    vmax = max(5.0, 5.0 * math.ceil(vmax / 5.0))
    fig, axes = plt.subplots(2, len(plies), figsize=(max(6.0, 3.0 * len(plies) + 1.2), 6.4), squeeze=False,
                             constrained_layout=True)
    for j, p in enumerate(plies):
        tri, parent = linear_triangles(p["cells"])
        for row, mirror in ((0, False), (1, True)):
            ax = axes[row, j]
            im = ax.tripcolor(Triangulation(p["x"][:, 0], p["x"][:, 1], tri),
                              facecolors=p["cell"][field][parent], cmap="RdBu_r", vmin=-vmax, vmax=vmax)
            _tool_circles(ax, tooling)
            ax.set_aspect("equal")
            if mirror:
                ax.invert_xaxis()                 # seen from below: x runs right to left
            ax.set_title(f"{p['name']} — {'top' if row == 0 else 'bottom'} view", fontsize=9)
            ax.set_xlabel("x [mm]" + (" (from below)" if mirror else ""), fontsize=8)
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel("y [mm]", fontsize=8)
                if tooling is not None and row == 0:
                    ax.legend(fontsize=6, loc="lower left", framealpha=0.7)
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label="shear angle γ [°]")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_draw_in(plies, drawins, path, tooling=None):
    """Reference (grey) and final (colour) outline of every ply, projected, with the draw-in at
    the corners and edge mid-points written next to them."""
    plt = _plt()
    path = _target(path)
    fig, axes = plt.subplots(1, len(plies), figsize=(3.6 * len(plies), 3.9), squeeze=False)
    for ax, p, d in zip(axes[0], plies, drawins):
        ax.plot(*d["outline_reference"].T, color="0.6", lw=1, label="reference")
        ax.plot(*d["outline_final"].T, "C0-", lw=1.2, label="final")
        for v in d["points"].values():
            fx, fy = v["final"]
            ax.plot(fx, fy, "C3.", ms=4)
            ax.annotate(f"{v['draw_in']:.1f}", (fx, fy), fontsize=6, ha="center",
                        xytext=(0, 4), textcoords="offset points")
        _tool_circles(ax, tooling)
        ax.set_aspect("equal")
        ax.set_title(f"{p['name']}: draw-in [mm]", fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path



def plot_punch_force(results, path):
    """Punch force (z reaction of the fabric on the punch) against the punch stroke."""
    plt = _plt()
    path = _target(path)
    d, f = punch_curve(results)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(d, f, "C0-", lw=1.5, label="punch")
    try:
        dh, fh = punch_curve(results, "holder")
        ax.plot(d, fh, "C2--", lw=1, label="blank holder (reaction)")
    except ResultError:
        pass
    k = int(np.argmax(f))
    ax.plot(d[k], f[k], "C3o", ms=4)
    ax.annotate(f"max {f[k]:.0f} N at {d[k]:.1f} mm", (d[k], f[k]), fontsize=8,
                xytext=(-150, -4), textcoords="offset points")
    ax.set_xlabel("punch stroke [mm]")
    ax.set_ylabel("force [N]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{results.get('scene', '')}: punch force–displacement", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_meridians(meridians, path, tooling=None):
    """Shear angle along the 0° and 45° meridians of every ply against the arc length."""
    plt = _plt()
    path = _target(path)
    fig, axes = plt.subplots(1, len(MERIDIAN_ANGLES), figsize=(5.2 * len(MERIDIAN_ANGLES), 4), squeeze=False)
    for ax, ang in zip(axes[0], MERIDIAN_ANGLES):
        for j, (name, m) in enumerate(meridians.items()):
            s = m[f"{ang:g}"]
            ax.plot(s["s"], s["value"], f"C{j}-", lw=1.2, label=name)
        if tooling is not None:
            ax.axvline(0.5 * np.pi * tooling.punch_radius, color="k", ls=":", lw=0.8,
                       label="punch equator (πR/2)")
        ax.set_xlabel("arc length from the pole [mm]")
        ax.set_ylabel("shear angle γ [°]")
        ax.set_title(f"{ang:g}° meridian", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_wrinkles(plies, wrinkles, path, tooling=None):
    """Wrinkle amplitude |δ| per node (mm) on the projected deformed plies, common scale."""
    plt = _plt()
    path = _target(path)
    from matplotlib.tri import Triangulation
    vmax = max(max(w["max_amplitude"] for w in wrinkles), 1e-6)
    fig, axes = plt.subplots(1, len(plies), figsize=(3.0 * len(plies) + 1.2, 3.4), squeeze=False,
                             constrained_layout=True)
    for ax, p, w in zip(axes[0], plies, wrinkles):
        tri, _ = linear_triangles(p["cells"])
        im = ax.tripcolor(Triangulation(p["x"][:, 0], p["x"][:, 1], tri), w["amplitude"],
                          shading="gouraud", cmap="viridis", vmin=0, vmax=vmax)
        ax.plot(*np.asarray(w["max_position"])[:2], "r+", ms=8)
        _tool_circles(ax, tooling)
        ax.set_aspect("equal")
        ax.set_title(f"{p['name']}: max {w['max_amplitude']:.2f} mm", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label=f"{WRINKLE_FIELD} [mm]")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

