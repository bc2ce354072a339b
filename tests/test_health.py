"""Run health: a run that can no longer be trusted stops with a message naming the quantity,
the step, the ply and the place, exits 3 and leaves no results.json (scene keys
solver.max_fibre_strain, solver.min_area_ratio, solver.max_energy_error)."""

import pytest

from fenicsx_drape.cli import main
from fenicsx_drape.run import prepare
from fenicsx_drape.scene import load_scene
from fenicsx_drape.errors import SolverError

QUIET = ["--set", "solver.progress_interval=0.0", "--set", "output.frames=1", "-q"]


def test_overstretched_yarn_stops_the_run(tmp_path, capsys):
    """A 0/90 specimen pulled 10 % along the warp: fibre strain 0.1 > limit 0.05."""
    out = tmp_path / "out"
    code = main(["run", "demos/bias_extension.toml", "--output", str(out),
                 "--set", "ply.0.warp_angle=0.0", "--set", "ply.0.mesh.size=5.0",
                 "--set", "clamp.moving.displacement=[15.0, 0.0, 0.0]",
                 "--set", "solver.end_time=0.002", "--set", "solver.max_fibre_strain=0.05",
                 "--set", "material.G1151.C11=100.0", "--set", "material.G1151.C22=100.0", *QUIET])
    err = capsys.readouterr().err
    assert code == 3
    assert "fibre strain" in err and "max_fibre_strain" in err and "ply 'specimen'" in err
    assert "near X = (" in err and "step" in err
    assert not (out / "results.json").exists()
    assert not list(out.glob("*.xdmf")) and not list(out.glob(".partial-*"))


def test_collapsed_element_stops_the_run():
    """Picture frame to 35°: the area ratio cos 35° = 0.82 is below a limit of 0.9."""
    scene = load_scene("demos/picture_frame.toml", [
        "solver.progress_interval=0.0", "output.frames=0", "solver.min_area_ratio=0.9",
        "ply.0.size=[20.0, 20.0]", "clamp.frame.affine.center=[10.0, 10.0]",
        "probe.centre.point=[10.0, 10.0]", "probe.quarter.point=[5.0, 15.0]",
        "solver.end_time=0.004", "clamp.frame.ramp_time=0.003"])
    solver = prepare(scene, log=lambda *a, **k: None)
    with pytest.raises(SolverError, match=r"collapsed element: area ratio J = 0\.[0-8]"):
        solver.run()
    assert 0 < solver.step < solver.dt_info["steps"]       # stopped during the ramp


def test_energy_balance_breach_is_reported():
    scene = load_scene("demos/picture_frame.toml", ["solver.end_time=1e-5",
                                                    "solver.max_energy_error=0.01"])
    solver = prepare(scene, log=lambda *a, **k: None)
    solver.step = solver.dt_info["steps"]                 # past the start-up window
    ok = {"external": 10.0, "internal": 9.95, "kinetic": 0.0, "damping": 0.0, "balance_error": 0.005}
    solver.check_energy(ok)
    bad = dict(ok, internal=9.0, balance_error=0.1)
    with pytest.raises(SolverError, match=r"energy balance error 10\.00 %.*max_energy_error = 1 %"):
        solver.check_energy(bad)


def test_round_off_energies_of_an_untouched_ply_are_not_judged():
    """A ply lying flat and untouched, no gravity (the 3.75 mm hemisphere before the punch
    arrives, past 10 % of the run at t = 0.021 s): energies of round-off, 1e-18 N·mm, whose
    relative balance error (−13 % there) stopped the run. The check judges against at least
    the strain energy of a yarn strain of 1e-6 over the ply, ½ C ε² A, and still stops a real
    breach."""
    scene = load_scene("demos/picture_frame.toml", ["solver.end_time=1e-5"])     # no gravity
    solver = prepare(scene, log=lambda *a, **k: None)
    ply = scene.plies[0]
    C = min(scene.materials[ply.material].C11, scene.materials[ply.material].C22)
    C *= scene.solver.tension_stiffness_scaling
    floor = 0.5 * C * 1e-12 * ply.size[0] * ply.size[1]
    assert solver.energy_floor == pytest.approx(floor, rel=1e-9)
    solver.step = solver.dt_info["steps"]                 # past the start-up window
    noise = {"external": 0.0, "internal": -1.18e-18, "kinetic": 6.93e-19, "damping": 0.0,
             "balance_error": -0.13}
    solver.check_energy(noise)
    # an error of 13 % of an energy 1e3 times the floor is a breach
    u = 1e3 * floor
    real = {"external": u, "internal": 0.87 * u, "kinetic": 0.0, "damping": 0.0, "balance_error": 0.13}
    with pytest.raises(SolverError, match=r"energy balance error 13\.00 %"):
        solver.check_energy(real)


# --- kinetic/internal energy ratio and contact penetration --------------------------------------

# the coarse single-ply hemisphere of tests/test_checkpoint.py on the P2 element the scene had
# before it moved to P1 (these figures are P2's): 436 steps, punch 5 mm in 10 ms
# from touching the stack (punch_gap 0: its smooth ramp starts at rest on the ply, instead of
# hitting it at speed after 1 mm of free travel, which the energy monitor rightly flags);
# K/U ≈ 1.9 at the end, max penetration 0.011 mm = 0.008 of the 1.3 mm ply, energy balance
# within 0.02 % past the start-up window
HEMI = ["ply.0.mesh.size=30.0", "ply.0.mesh.degree=2", "solver.end_time=0.01",
        "tooling.punch_stroke=5.0", "tooling.punch_gap=0.0", "output.frames=0",
        "solver.progress_interval=0.0"]


def test_kinetic_ratio_stops_the_run():
    scene = load_scene("demos/hemisphere_1ply.toml", HEMI + ["solver.max_kinetic_ratio=0.5"])
    solver = prepare(scene, log=lambda *a, **k: None)
    with pytest.raises(SolverError, match=r"kinetic/internal energy ratio K/U = [\d.]+ at step "
                                          r"\d+ .*solver.max_kinetic_ratio = 0.5 .*ply 'ply0'"):
        solver.run()
    # not in the first 10 % of the run (U ≈ 0 there), and before the end
    assert 0.1 * solver.dt_info["steps"] <= solver.step < solver.dt_info["steps"]


def test_penetration_stops_the_run_naming_ply_and_tool():
    scene = load_scene("demos/hemisphere_1ply.toml", HEMI + ["contact.max_penetration=0.005"])
    solver = prepare(scene, log=lambda *a, **k: None)
    with pytest.raises(SolverError, match=r"contact penetration [\d.e-]+ mm = [\d.e-]+ of the ply "
                                          r"thickness, ply 'ply0' into tool '\w+', at step \d+ "
                                          r".*contact.max_penetration = 0.005"):
        solver.run()
    assert solver.step < solver.dt_info["steps"]


def test_monitors_off_by_default_and_quiet_below_their_limits():
    """Defaults (0: off) leave the run alone, and so do limits just above what the run reaches
    (K/U at most 2.05 past the first 10 %, penetration 0.008 of the ply)."""
    scene = load_scene("demos/hemisphere_1ply.toml",
                       HEMI + ["solver.max_kinetic_ratio=2.5", "contact.max_penetration=0.012"])
    assert load_scene("demos/hemisphere_1ply.toml").solver.max_kinetic_ratio == 0.0
    assert load_scene("demos/hemisphere_1ply.toml").contact.max_penetration == 0.0
    solver = prepare(scene, log=lambda *a, **k: None)
    solver.run()
    assert solver.step == solver.dt_info["steps"]
