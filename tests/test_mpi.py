"""Same answer on 1 and 2 MPI ranks (DESIGN §6): probe values to 1e-8 relative, reactions to 1e-6.

The runs go through the command line in subprocesses (``mpirun -n 2``), as a user would run them.
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.mpi

SHORT = ["--set", "solver.end_time=0.01", "--set", "clamp.moving.displacement=[2.4, 0.0, 0.0]",
         "--set", "material.G1151.C11=1000.0", "--set", "material.G1151.C22=1000.0",
         "--set", "output.frames=2", "--set", "solver.progress_interval=0.0"]


def mpirun(n, scene, out, extra):
    exe = shutil.which("mpirun") or shutil.which("mpiexec")
    if exe is None:
        pytest.skip("no mpirun")
    cmd = [exe, "-n", str(n), sys.executable, "-m", "fenicsx_drape.cli", "run", scene,
           "--output", str(out), "--quiet", *extra]
    # a fresh environment copy: a child mpirun of a process that imported mpi4py otherwise fails;
    # as root Open MPI needs the two ALLOW variables (the Makefile sets them too)
    env = dict(os.environ)
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    env.setdefault("PRTE_MCA_rmaps_default_mapping_policy", ":oversubscribe")
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    with open(out / "results.json") as fh:
        return json.load(fh)


def quantities(results):
    """Probe positions, probe shear angles and reactions, each as one array."""
    probes = results["probes"]
    return {"position": np.array([probes[n]["position"] for n in sorted(probes)]),
            "shear_angle": np.array([probes[n]["shear_angle_deg"] for n in sorted(probes)]),
            "reaction": np.array([results["reactions"][n] for n in sorted(results["reactions"])])}


@pytest.mark.parametrize("scene,extra", [
    ("demos/bias_extension.toml", SHORT),
    ("demos/bias_extension.toml", SHORT + ["--set", "ply.0.mesh.degree=2", "--set", "ply.0.mesh.size=5.0"]),
    # the quick (damped, lowered tension stiffness) variant of tests/test_picture_frame.py
    ("demos/picture_frame.toml", ["--set", "solver.end_time=0.008", "--set", "clamp.frame.ramp_time=0.006",
                                  "--set", "solver.damping=1500.0", "--set", "material.G1151.C11=1000.0",
                                  "--set", "material.G1151.C22=1000.0",
                                  "--set", "output.frames=2", "--set", "solver.progress_interval=0.0"]),
], ids=["bias-P1", "bias-P2", "picture-frame"])
def test_one_and_two_ranks_agree(tmp_path, scene, extra):
    r1 = mpirun(1, scene, tmp_path / "np1", extra)
    r2 = mpirun(2, scene, tmp_path / "np2", extra)
    assert r1["ranks"] == 1 and r2["ranks"] == 2
    assert r1["steps"] == r2["steps"]
    q1, q2 = quantities(r1), quantities(r2)
    for key in q1:
        # a self-equilibrated clamp (the whole frame) has a net reaction at round-off level:
        # compare it against 1e-9 N rather than against itself
        scale = max(np.abs(q1[key]).max(), 0.1 if key == "reaction" else 0.0)
        err = np.abs(q1[key] - q2[key]).max()
        # probes to 1e-8 (the contract); a reaction is a sum of nodal forces that carry
        # undamped yarn-tension waves, far larger than their sum: 1e-6 there
        tol = 1e-6 if key == "reaction" else 1e-8
        assert err <= tol * scale, f"{key}: relative difference {err / scale:.3g}"
    # the compared quantities are non-trivial (the comparison means something)
    assert np.abs(q1["shear_angle"]).max() > 0.5
    assert (tmp_path / "np2" / "specimen.xdmf").exists() or (tmp_path / "np2" / "fabric.xdmf").exists()


def test_cantilever_one_and_two_ranks_agree(tmp_path):
    """Bending ply (P2, cell + interior-facet + clamped-edge terms by the numba bending kernel,
    the default solver.bending_assembly; numba moment update):
    the G1151 warp cantilever in its transient (0.05 s, ≈ 2400 steps) on 1 and 2 ranks."""
    extra = ["--set", "solver.end_time=0.05", "--set", "output.frames=2",
             "--set", "solver.progress_interval=0.0"]
    r1 = mpirun(1, "demos/cantilever_warp.toml", tmp_path / "np1", extra)
    r2 = mpirun(2, "demos/cantilever_warp.toml", tmp_path / "np2", extra)
    assert r1["ranks"] == 1 and r2["ranks"] == 2 and r1["steps"] == r2["steps"]
    p1 = np.array(r1["probes"]["tip"]["position"])
    p2 = np.array(r2["probes"]["tip"]["position"])
    assert abs(p1[2]) > 1.0                                  # it has moved (≈ 10 mm down)
    scale = np.abs(p1).max()
    assert np.abs(p1 - p2).max() <= 1e-8 * scale, np.abs(p1 - p2).max() / scale
    e1, e2 = r1["energies"], r2["energies"]
    assert e2["bending"] == pytest.approx(e1["bending"], rel=1e-8)
    assert (tmp_path / "np2" / "strip.xdmf").exists()
