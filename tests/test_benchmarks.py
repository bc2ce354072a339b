"""Every benchmark runs to its end in its quick mode (tiny meshes, few steps, every code path
of the full run, its 1- and 2-rank launches included) and writes its JSON and PNG, so none can
rot against the package. A smoke run: the numbers it measures are not checked (speed is never
asserted in a test). About 2 minutes on two cores: marked slow."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = sorted(Path(__file__).resolve().parent.parent.joinpath("benchmarks").glob("*.py"))


@pytest.mark.slow
@pytest.mark.mpi
def test_every_benchmark_runs_quick(tmp_path):
    assert BENCHMARKS
    env = dict(os.environ, MPLBACKEND="Agg")
    failed = []
    for path in BENCHMARKS:
        out = tmp_path / path.stem
        proc = subprocess.run([sys.executable, str(path), "--quick", "--output", str(out)],
                              env=env, cwd=path.parent.parent, capture_output=True, text=True,
                              timeout=900)
        written = sorted(p.suffix for p in out.glob(f"{path.stem}*") if p.suffix in (".json", ".png"))
        if proc.returncode != 0 or ".json" not in written or ".png" not in written:
            failed.append(f"{path.name} (exit {proc.returncode}, wrote {written}):\n"
                          f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    assert not failed, "\n".join(failed)


def test_stored_unscaled_hemisphere_references():
    """The stored unscaled 1-ply hemisphere runs (benchmarks/hemisphere_reference.py) are what
    hemisphere_pareto reads as a reference, made at the seed's C11 by a recorded commit, and
    are the forming the tools prescribe: the pole ends at the punch tip's last position less
    half the ply thickness (z = 1.3 + 1 − 75 − 0.65 = −73.35 mm, within the 5 % of the
    thickness the contact penalty may penetrate), and a 0/90 ply on a lattice with "centre"
    diagonals drawn by axisymmetric tools has γ odd about both yarn axes, γ(−X, Y) =
    γ(X, −Y) = −γ(X, Y), so γ = 0 on the 0° meridian (to 0.5°, and the part of γ even about an
    axis to 0.5° RMS over the grid: compressed yarns break the symmetry at round-off level and it grows there)."""
    import json
    import numpy as np
    sys.path.insert(0, str(BENCHMARKS[0].parent))
    import hemisphere_pareto
    import hemisphere_reference
    stored = [e for e in hemisphere_reference.ELEMENTS
              if hemisphere_reference.reference_path(e).exists()]
    if not stored:
        pytest.skip("no stored unscaled hemisphere reference")
    for elem in stored:
        row, settings = hemisphere_pareto.stored_reference(elem)
        assert settings["tension_stiffness_scaling"] == 1.0
        assert set(row["shear_deg"]) == set(row["margin_min"]) == set(hemisphere_pareto.probe_points())
        data = json.loads(hemisphere_reference.reference_path(elem).read_text())
        assert len(data["git"]["commit"]) == 40
        n = round(300.0 / data["shear_field"]["spacing_mm"]) + 1
        g = np.array(data["shear_field"]["shear_deg"]).reshape(n, n)      # [Y, X]
        x = np.array(data["shear_field"]["position_mm"]).reshape(n, n, 3)
        assert abs(x[n // 2, n // 2, 2] - (1.3 + 1.0 - 75.0 - 0.65)) < 0.05 * 1.3
        assert np.abs(g).max() > 10.0                                     # a formed ply
        assert np.sqrt(np.mean((0.5 * (g[:, ::-1] + g)) ** 2)) < 0.5              # X -> -X
        assert np.sqrt(np.mean((0.5 * (g[::-1, :] + g)) ** 2)) < 0.5              # Y -> -Y
        assert max(abs(row["shear_deg"][f"m0_r{r:g}"]) for r in hemisphere_pareto.RADII) < 0.5
