"""End-moment roll-up into a full circle (Sze 2004, DESIGN §8): demos/rollup.toml.

A strip L = 100 mm clamped at X = 0 gets the follower edge moment m = 2π D11/L on X = L
([[edge_moment]], shell.edge_rotation_variation); the exact static shape is a full circle, tip
back at the clamp (tests/references.py rollup_tip). Then the same with the clamp rotated
rigidly by 120° about (1, 2, 3) during the ramp (objectivity of the moment update).

STATUS (measured, see the bending issue note): not yet within the 0.1 % L target, so these are
`slow` and `xfail(strict=False)`:
- D12 = 0 (no twisting stiffness): a lateral/twist mode grows at ≈ 80 % of the ramp and the run
  diverges (W_bending turns negative: energy pumped in by the non-symmetric forms / the
  follower moment at large rotation);
- D12 = 2, C12 = 10 N/mm: h = 5 mm converges to a static state with the tip 0.2 mm off the
  clamp in the plane but 2.4 mm sideways (a helix, lattice one-way diagonals); h = 2.5 mm
  reaches 0.2 mm sideways (gap ≈ 0.22 % L) at 0.29 s and then goes unstable again.
"""

import numpy as np
import pytest

from references import rollup_tip
from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import load_scene

pytestmark = [pytest.mark.slow,
              pytest.mark.xfail(strict=False, reason="roll-up closes to ≈ 0.2-2 % of L, "
                                "lateral drift / late instability (see module docstring)")]

COMMON = ["output.frames=0", "solver.progress_interval=0", "material.G1151.D12=2.0",
          "material.G1151.C12=[10.0]"]


def gap(tmp_path, *extra):
    scene = load_scene("demos/rollup.toml", COMMON + list(extra))
    r = run_scene(scene, output=tmp_path, log=lambda *a, **k: None)
    tip = np.array(r["probes"]["tip"]["position"])
    root = np.array(r["probes"]["root"]["position"])
    L = scene.plies[0].size[0]
    m = scene.edge_moments[0].moment
    x_ref, z_ref = rollup_tip(L, scene.materials["G1151"].D11, m)
    assert abs(x_ref) < 1e-9 * L and abs(z_ref) < 1e-9 * L        # a full circle
    return np.linalg.norm(tip - root) / L


def test_full_circle(tmp_path):
    assert gap(tmp_path) < 1e-3


def test_full_circle_rotated(tmp_path):
    assert gap(tmp_path, "clamp.clamp.rotation={axis = [1.0, 2.0, 3.0], angle = 120.0}",
               "clamp.clamp.rotation.center=[0.0, 5.0]") < 1e-3
