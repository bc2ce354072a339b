"""Checkpoint/restart: a run stopped at a step (``--stop-at``) or by SIGTERM and
continued with ``--restart`` gives the uninterrupted run's result bit for bit — results.json
apart from wall times, every XDMF dataset — on 1 and 2 ranks, for a bending ply under tool
contact (the coarse hemisphere) and a membrane ply (bias extension); a checkpoint of another
scene or rank count is refused; a health breach leaves the last good state in DIR.failed/."""

import json
import os
import signal
import subprocess
import sys

import h5py
import numpy as np
import pytest

from fenicsx_drape.cli import main
from mpi_launch import mpi_launcher

QUIET = ["--set", "solver.progress_interval=0.0", "-q"]
# single G1151 ply (P2, bending: the scene itself is P1) drawn 5 mm by the punch under the
# holder: 436 steps, ~1 s;
# the punch starts on the stack (punch_gap 0): after 1 mm of free travel it would hit these
# heavy 30 mm cells at speed, an impact the energy monitor rightly stops (tests/test_health.py)
HEMI = ["demos/hemisphere_1ply.toml", "--set", "ply.0.mesh.size=30.0",
        "--set", "ply.0.mesh.degree=2", "--set", "solver.end_time=0.01",
        "--set", "tooling.punch_stroke=5.0", "--set", "tooling.punch_gap=0.0",
        "--set", "output.frames=4"]
# membrane-only P1 bias extension (the short variant of tests/test_mpi.py)
BIAS = ["demos/bias_extension.toml", "--set", "solver.end_time=0.004",
        "--set", "clamp.moving.displacement=[1.0, 0.0, 0.0]", "--set", "ply.0.mesh.size=5.0",
        "--set", "material.G1151.C11=1000.0", "--set", "material.G1151.C22=1000.0",
        "--set", "output.frames=3"]
# a stiff-bending P2 ply sheared 35° by its frame: the shear thins the cells and the run lowers
# its step three times (solver.follow_stable_step); stopped between the first and second change
SHEARED = ["demos/picture_frame.toml", "--set", "ply.0.mesh.size=10.0", "--set",
           "ply.0.mesh.degree=2", "--set", "material.G1151.D11=50.0", "--set",
           "material.G1151.D22=50.0", "--set", "solver.tension_stiffness_scaling=0.01",
           "--set", "output.frames=4"]
# the same with gmsh-meshed tools: their triangle Verlet lists are rebuilt on a restart
MESHED = [*HEMI, "--set", 'tooling.representation="mesh"', "--set", "tooling.mesh_size=8.0"]
# the P1 warp cantilever with the implicit yarn tension: its multipliers (the warm start of
# the next step's line solves) are state, as are the largest shear reached and the sweep counts
IMPLICIT = ["demos/cantilever_warp.toml", "--set",
            'ply.0.mesh={kind = "aligned", size = 10.0, degree = 1, diagonals = "centre"}',
            "--set", "ply.0.size=[150.0, 40.0]", "--set", "solver.damping=40.0",
            "--set", "solver.end_time=0.1", "--set", 'solver.yarn_tension="implicit"',
            "--set", "output.frames=3"]
SCENES = {"hemisphere": (HEMI, 150), "bias": (BIAS, 500),
          "lowered_step": (SHEARED, 1500),
          "meshed_tools": (MESHED, 150),
          "implicit_tension": (IMPLICIT, 150)}                  # (arguments, a step to stop at)
TIMING = {"wall_time_s", "solver_wall_time_s", "performance"}


def results(out):
    with open(out / "results.json") as fh:
        data = json.load(fh)
    return {k: v for k, v in data.items() if k not in TIMING}


def xdmf_datasets(out):
    """{file: {dataset: array}} of every XDMF HDF5 file of a result directory."""
    data = {}
    for h5 in sorted(out.glob("*.h5")):
        with h5py.File(h5, "r") as f:
            names = []
            f.visit(names.append)
            data[h5.name] = {n: f[n][()] for n in names if isinstance(f[n], h5py.Dataset)}
    return data


def numbers(tree, path=""):
    """{path: value} of every leaf of a nested results.json structure."""
    if isinstance(tree, dict):
        return {k: v for key in tree for k, v in numbers(tree[key], f"{path}/{key}").items()}
    if isinstance(tree, list):
        return {k: v for i, x in enumerate(tree) for k, v in numbers(x, f"{path}/{i}").items()}
    return {path: tree}


def quantity(dataset: str) -> str:
    """The quantity a dataset of an XDMF HDF5 file holds: a function's path without its frame
    (Function/displacement/0_0075 → Function/displacement), anything else itself."""
    return dataset.rsplit("/", 1)[0] if dataset.startswith("Function/") else dataset


def assert_same_run(a, b, roundoff=0.0):
    """Two result directories hold the same run: same files, results.json equal apart from
    wall times, every XDMF dataset bitwise equal; with ``roundoff`` > 0, every float within
    roundoff × the largest magnitude of its top-level entry (results) or of its quantity over
    all frames (XDMF: a field that is zero up to noise in the first frames, a displacement of
    1e-13 mm, is judged on the scale it reaches, not on its noise)."""
    assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir())
    ra, rb = results(a), results(b)
    if roundoff == 0.0:
        assert ra == rb
    else:
        assert ra.keys() == rb.keys()
        for key in ra:
            na, nb = numbers(ra[key]), numbers(rb[key])
            assert na.keys() == nb.keys(), key
            num = [k for k in na if isinstance(na[k], float)]
            assert all(na[k] == nb[k] for k in na if k not in num), key
            scale = max([abs(na[k]) for k in num], default=0.0)
            bad = [k for k in num if abs(na[k] - nb[k]) > roundoff * scale]
            assert not bad, f"{key}: {bad[:3]} differ by more than {roundoff:g} x {scale:g}"
    da, db = xdmf_datasets(a), xdmf_datasets(b)
    assert da.keys() == db.keys() and da
    for f in da:
        assert da[f].keys() == db[f].keys()
        scale = {}                      # quantity (dataset path less its frame) -> magnitude
        for n in da[f]:
            q = quantity(n)
            scale[q] = max(scale.get(q, 0.0), float(np.abs(da[f][n]).max(initial=0.0)))
        for n in da[f]:
            if roundoff == 0.0:
                assert np.array_equal(da[f][n], db[f][n]), f"{f}:{n}"
            else:
                tol = roundoff * scale[quantity(n)]
                assert np.allclose(da[f][n], db[f][n], rtol=0.0, atol=tol), f"{f}:{n}"
    for x in a.glob("*.xdmf"):
        assert x.read_text() == (b / x.name).read_text()


@pytest.mark.parametrize("name", list(SCENES))
def test_stop_and_restart_gives_the_uninterrupted_run(tmp_path, name):
    args, step = SCENES[name]
    full, part = tmp_path / "full", tmp_path / "part"
    # the uninterrupted run writes periodic checkpoints (they change nothing) and removes them
    assert main(["run", *args, "--output", str(full), "--set", "output.checkpoint_every=97",
                 *QUIET]) == 0
    assert not (full / "checkpoint.h5").exists()
    assert main(["run", *args, "--output", str(part), "--stop-at", str(step), *QUIET]) == 4
    assert sorted(p.name for p in part.iterdir()) == ["checkpoint.h5"]   # nothing half-written
    with h5py.File(part / "checkpoint.h5", "r") as f:
        assert f.attrs["step"] == step and f.attrs["ranks"] == 1
        assert len(f["frames"].attrs["times"]) >= 1
    assert main(["run", *args, "--output", str(part), "--restart", str(part / "checkpoint.h5"),
                 *QUIET]) == 0
    assert_same_run(full, part)
    if name == "lowered_step":
        changes = results(full)["time_step_info"]["changes"]
        assert len(changes) >= 2 and changes[0]["step"] < step < changes[1]["step"]


def test_restart_of_another_scene_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", *HEMI, "--output", str(out), "--stop-at", "20", *QUIET]) == 4
    code = main(["run", *HEMI, "--set", "solver.damping=10.0", "--output", str(out),
                 "--restart", str(out / "checkpoint.h5"), *QUIET])
    assert code == 2
    assert "another scene" in capsys.readouterr().err
    assert not (out / "results.json").exists()


def test_checkpoint_of_another_format_version_is_refused(tmp_path, capsys):
    """A checkpoint laid out by another version of the program (its state under other names)
    is refused by its format version, before any of its arrays is read."""
    out = tmp_path / "out"
    assert main(["run", *HEMI, "--output", str(out), "--stop-at", "20", *QUIET]) == 4
    with h5py.File(out / "checkpoint.h5", "r+") as f:
        f.attrs["version"] = int(f.attrs["version"]) - 1
    code = main(["run", *HEMI, "--output", str(out), "--restart", str(out / "checkpoint.h5"),
                 *QUIET])
    assert code == 2
    assert "format version" in capsys.readouterr().err
    assert not (out / "results.json").exists()


def test_sigterm_writes_a_checkpoint_and_the_restart_finishes_the_run(tmp_path):
    """SIGTERM in the middle of a run: exit 143, a checkpoint and no half-written output; the
    restart gives the uninterrupted run's result bit for bit.

    All three runs compared (uninterrupted, interrupted, restarted) are processes of their own
    that load the kernels from numba's cache, which a first run in this process has filled: a
    kernel compiled in a process and the same kernel loaded from the cache can differ in the
    last bit (numba names its functions with a process-local counter, so which helpers are
    inlined the same way depends on who compiled them), and a run in this process on a cold
    cache would not be comparable bit for bit with one in a subprocess."""
    args = [*HEMI, "--set", "solver.end_time=0.03"]          # 1308 steps, a few seconds
    full, part = tmp_path / "full", tmp_path / "part"
    assert main(["run", *args, "--output", str(tmp_path / "warm-up"), *QUIET]) == 0
    cli = [sys.executable, "-m", "fenicsx_drape.cli", "run", *args]
    subprocess.run([*cli, "--output", str(full), *QUIET], check=True, env=dict(os.environ))
    p = subprocess.Popen([*cli, "--output", str(part), "--set", "solver.progress_interval=0.2"],
                         env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)                      # progress lines: the loop is running
    for line in p.stdout:
        if line.startswith("step "):
            p.send_signal(signal.SIGTERM)
            break
    out, err = p.communicate(timeout=300)
    assert p.returncode == 143, out + err
    assert "SIGTERM received" in err and "--restart" in err and "checkpoint.h5" in err
    assert sorted(x.name for x in part.iterdir()) == ["checkpoint.h5"]
    with h5py.File(part / "checkpoint.h5", "r") as f:
        assert 0 < f.attrs["step"] < f.attrs["steps"]
    subprocess.run([*cli, "--output", str(part), "--restart", str(part / "checkpoint.h5"), *QUIET],
                   check=True, env=dict(os.environ))
    assert_same_run(full, part)


def test_interrupt_exit_codes():
    from fenicsx_drape.output.checkpoint import RunInterrupted

    assert RunInterrupted(signal.SIGINT, "c.h5", 3).exit_code == 130
    assert RunInterrupted(signal.SIGTERM, "c.h5", 3).exit_code == 143
    assert RunInterrupted(0, "c.h5", 3).exit_code == 4


def test_health_breach_leaves_the_last_good_state(tmp_path, capsys):
    """A 0/90 specimen overstretched (tests/test_health.py): exit 3, no results.json, and
    DIR.failed/ with the last good state (checkpoint.h5, an XDMF frame, failure.txt) from which
    the run continues with a relaxed limit (health limits are not part of the scene hash) to the
    result of a run with that limit from the start."""
    args = ["demos/bias_extension.toml", "--set", "ply.0.warp_angle=0.0",
            "--set", "ply.0.mesh.size=5.0", "--set", "clamp.moving.displacement=[15.0, 0.0, 0.0]",
            "--set", "solver.end_time=0.002", "--set", "material.G1151.C11=100.0",
            "--set", "material.G1151.C22=100.0", "--set", "output.frames=2"]
    out = tmp_path / "out"
    code = main(["run", *args, "--set", "solver.max_fibre_strain=0.05", "--output", str(out),
                 *QUIET])
    err = capsys.readouterr().err
    assert code == 3 and "fibre strain" in err and "out.failed" in err
    assert not (out / "results.json").exists() and not list(out.glob(".partial-*"))
    failed = tmp_path / "out.failed"
    assert sorted(p.name for p in failed.iterdir()) == ["checkpoint.h5", "failure.txt",
                                                       "specimen.h5", "specimen.xdmf"]
    assert "fibre strain" in (failed / "failure.txt").read_text()
    with h5py.File(failed / "checkpoint.h5", "r") as f:
        step, steps = int(f.attrs["step"]), int(f.attrs["steps"])
    assert 0 < step < steps
    with h5py.File(failed / "specimen.h5", "r") as f:
        u = f["Function/displacement"]
        assert len(u) == 1                                   # one frame, the last good state
        assert np.all(np.isfinite(next(iter(u.values()))[()]))
    relaxed = ["--set", "solver.max_fibre_strain=1.0"]
    ref, cont = tmp_path / "ref", tmp_path / "cont"
    assert main(["run", *args, *relaxed, "--output", str(ref), *QUIET]) == 0
    assert main(["run", *args, *relaxed, "--output", str(cont),
                 "--restart", str(failed / "checkpoint.h5"), *QUIET]) == 0
    assert_same_run(ref, cont)


# --- two ranks ----------------------------------------------------------------------------------

def mpirun(n, args, timeout=600):
    exe, env = mpi_launcher()
    p = subprocess.run([exe, "-n", str(n), sys.executable, "-m", "fenicsx_drape.cli", "run",
                        *args, *QUIET], env=env, capture_output=True, text=True, timeout=timeout)
    return p


@pytest.mark.mpi
@pytest.mark.parametrize("name,step", [("hemisphere", 211), ("bias", 700),
                                       ("implicit_tension", 170)])
def test_two_rank_restart_gives_the_uninterrupted_run(tmp_path, name, step):
    args = SCENES[name][0]
    full, part = tmp_path / "full", tmp_path / "part"
    p = mpirun(2, [*args, "--output", str(full)])
    assert p.returncode == 0, p.stdout + p.stderr
    p = mpirun(2, [*args, "--output", str(part), "--stop-at", str(step)])
    assert "stop step reached" in p.stderr and "mpirun -n 2" in p.stderr, p.stderr
    with h5py.File(part / "checkpoint.h5", "r") as f:
        assert f.attrs["ranks"] == 2 and f.attrs["step"] == step
    if name == "bias":
        # another rank count is refused with a clear message (exit 2)
        code = main(["run", *args, "--output", str(tmp_path / "one"),
                     "--restart", str(part / "checkpoint.h5"), *QUIET])
        assert code == 2
    p = mpirun(2, [*args, "--output", str(part), "--restart", str(part / "checkpoint.h5")])
    assert p.returncode == 0, p.stdout + p.stderr
    assert_same_run(full, part)


def _rank_pids(pgid):
    """PIDs of the Python ranks in process group ``pgid`` (not mpirun/prterun/orted)."""
    out = subprocess.run(["ps", "-o", "pid=,args=", "-g", str(pgid)], capture_output=True,
                         text=True).stdout
    pids = []
    for row in out.splitlines():
        pid, _, args = row.strip().partition(" ")
        exe = os.path.basename(args.split()[0]) if args.split() else ""
        if "fenicsx_drape.cli" in args and not exe.startswith(("mpirun", "mpiexec", "prterun",
                                                                "orterun", "prte", "orted")):
            pids.append(int(pid))
    return pids


@pytest.mark.mpi
def test_two_rank_sigterm_and_restart(tmp_path):
    """SIGTERM to both ranks (what a batch system does to every task; Open MPI 4.1's mpirun
    alone does not reliably forward it, Open MPI 5's prterun kills the ranks at once): the ranks
    agree within 16 steps, write one checkpoint and stop; mpirun -n 2 --restart finishes the
    uninterrupted run."""
    exe, env = mpi_launcher()
    args = [*HEMI, "--set", "solver.end_time=0.05"]          # ~2800 steps: outlives the signal
    full, part = tmp_path / "full", tmp_path / "part"
    p = mpirun(2, [*args, "--output", str(full)])
    assert p.returncode == 0, p.stdout + p.stderr
    cmd = [exe, "-n", "2", sys.executable, "-m", "fenicsx_drape.cli", "run", *args,
           "--output", str(part), "--set", "solver.progress_interval=0.2"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)   # its own group: only ours
    for line in proc.stdout:
        if line.startswith("step "):
            # signal every rank (as a batch system signals every task). Not the launcher: Open
            # MPI 5's prterun, given SIGTERM, kills its ranks before they can checkpoint
            ranks = _rank_pids(proc.pid)
            assert len(ranks) == 2, ranks
            for pid in ranks:
                os.kill(pid, signal.SIGTERM)
            break
    out, err = proc.communicate(timeout=300)
    assert proc.returncode != 0
    assert "SIGTERM received" in err and "mpirun -n 2" in err, out + err
    assert sorted(x.name for x in part.iterdir()) == ["checkpoint.h5"]
    with h5py.File(part / "checkpoint.h5", "r") as f:
        assert f.attrs["ranks"] == 2 and 0 < f.attrs["step"] < f.attrs["steps"]
        assert f.attrs["step"] % 16 == 0
    p = mpirun(2, [*args, "--output", str(part), "--restart", str(part / "checkpoint.h5")])
    assert p.returncode == 0, p.stdout + p.stderr
    assert_same_run(full, part)


def test_wall_clock_checkpoints_change_nothing(tmp_path, capsys):
    """output.checkpoint_interval: checkpoints every 0.05 s of wall time (reported), removed at
    the end; the result is the one without checkpoints."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", *HEMI, "--output", str(a), *QUIET]) == 0
    assert main(["run", *HEMI, "--output", str(b), "--set", "output.checkpoint_interval=0.05",
                 "--set", "solver.progress_interval=0.0"]) == 0
    assert "checkpoint: step" in capsys.readouterr().out
    assert not (b / "checkpoint.h5").exists()
    assert_same_run(a, b)
