"""Data against fit, as PNG (matplotlib, Agg backend): the shear fit (force and C12) and the
cantilever profiles against their elastica."""

from __future__ import annotations

import numpy as np

from fenicsx_drape.fit.elastica import heavy_elastica
from fenicsx_drape.fit.shear import POSITIVE_RANGE, BiasExtension


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_shear_fit(fit, path, title=None):
    """Left: measured and fitted force against d (bias extension) or γ (picture frame);
    right: the fitted C12(γ), solid over the measured shear range, dashed beyond to 60°."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    bias = isinstance(fit.test, BiasExtension)
    to_axis = (lambda v: v) if bias else np.degrees
    order = np.argsort(fit.x)
    xs = np.linspace(0.0, float(np.max(fit.x)), 300)
    ax[0].plot(to_axis(fit.x[order]), fit.y[order], "o", ms=3, color="0.45", label="data")
    ax[0].plot(to_axis(xs), fit.predict(xs), "C3-", lw=2,
               label=f"fit (rms {fit.rms:.3g} N, {100 * fit.relative_rms:.2f} %)")
    ax[0].set_xlabel(fit.test.x_label)
    ax[0].set_ylabel(fit.test.y_label)
    gmax = float(np.max(np.abs(fit.gamma)))
    g_in = np.linspace(0.0, gmax, 200)
    g_out = np.linspace(gmax, POSITIVE_RANGE, 100)
    ax[1].plot(np.degrees(g_in), fit.c12(g_in), "C3-", lw=2, label="C12, measured range")
    ax[1].plot(np.degrees(g_out), fit.c12(g_out), "C3--", lw=1, label="extrapolated")
    ax[1].set_xlabel("shear angle γ [°]")
    ax[1].set_ylabel("C12 [N/mm]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(title or f"C12 fitted to {fit.test.name} data ({fit.basis.kind})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_profile_fit(fits, x, z, directions, overhangs, path, title=None):
    """The measured profile points of every specimen and the elastica of its fitted κ."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    directions = np.asarray(directions)
    for i, (direction, fit) in enumerate(sorted(fits.items())):
        for s in fit.specimens:
            L = s["overhang"]
            sel = (directions == direction) & (np.asarray(overhangs) == L)
            shape = heavy_elastica(s["kappa"], n=201)
            ax.plot(x[sel], z[sel], "o", ms=3, color=f"C{i}",
                    label=f"{direction}, L = {L:g} mm (data)")
            ax.plot(L * shape.x, L * shape.z, "-", color=f"C{i}", lw=1.5,
                    label=f"elastica, {fit.key} = {s['D']:.4g} N·mm")
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("z [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "cantilever profiles against the heavy elastica")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
