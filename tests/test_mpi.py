"""Same answer on 1 and 2 MPI ranks (docs/method.md §6): probe values to 1e-8 relative, reactions to 1e-6.

The runs go through the command line in subprocesses (``mpirun -n 2``), as a user would run them.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from mpi_launch import last_json_line, mpi_launcher

pytestmark = pytest.mark.mpi

SHORT = ["--set", "solver.end_time=0.01", "--set", "clamp.moving.displacement=[2.4, 0.0, 0.0]",
         "--set", "material.G1151.C11=1000.0", "--set", "material.G1151.C22=1000.0",
         "--set", "output.frames=2", "--set", "solver.progress_interval=0.0"]


def mpirun(n, scene, out, extra):
    """results.json of ``fenicsx-drape run scene`` on ``n`` ranks (no progress lines)."""
    return mpirun_with_log(n, scene, out, extra, quiet=True)[0]


def mpirun_with_log(n, scene, out, extra, quiet=False):
    """(results.json, the run's printed lines) of ``fenicsx-drape run scene`` on ``n`` ranks."""
    exe, env = mpi_launcher()
    cmd = [exe, "-n", str(n), sys.executable, "-m", "fenicsx_drape.cli", "run", scene,
           "--output", str(out), *(["--quiet"] if quiet else []), *extra]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    with open(out / "results.json") as fh:
        return json.load(fh), p.stdout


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


def test_cantilever_ufl_forms_on_two_ranks_equal_the_fast_path_on_one(tmp_path):
    """The definitions on 2 ranks: membrane and bending forces assembled by dolfinx from the
    UFL forms (solver.assembly = solver.bending_assembly = "ufl", which make their own ghost
    updates, outside the solver's one-message exchanges) against the numba kernels on one
    rank, the warp cantilever over its first 0.01 s."""
    extra = ["--set", "solver.end_time=0.01", "--set", "output.frames=0",
             "--set", "solver.progress_interval=0.0"]
    ufl = ["--set", "solver.assembly=ufl", "--set", "solver.bending_assembly=ufl"]
    r1 = mpirun(1, "demos/cantilever_warp.toml", tmp_path / "np1", extra)
    r2 = mpirun(2, "demos/cantilever_warp.toml", tmp_path / "np2", extra + ufl)
    assert r1["steps"] == r2["steps"] and r2["ranks"] == 2
    d1 = np.array(r1["probes"]["tip"]["displacement"])
    d2 = np.array(r2["probes"]["tip"]["displacement"])
    scale = np.abs(d1).max()
    assert scale > 0.1                                       # falling (≈ 0.4 mm by 0.01 s)
    assert np.abs(d1 - d2).max() <= 1e-7 * scale, np.abs(d1 - d2).max() / scale
    assert r2["energies"]["bending"] == pytest.approx(r1["energies"]["bending"], rel=1e-7)


def _short_hemisphere(n_plies):
    """The hemisphere demos, coarse (30 mm cells) and short (8 mm of stroke in 0.01 s), the
    punch starting on the stack (punch_gap 0). From the demos' 1 mm gap it would hit the
    heavy 30 mm cells at speed: the single ply's balance is then off by 16 % at the first
    sample of the impact (the penalty springs' energy against the tool work over one or two
    steps of contact), and the energy monitor stops the run, as it should."""
    sets = ["solver.end_time=0.01", "tooling.punch_stroke=8.0", "tooling.punch_gap=0.0",
            "output.frames=2", "solver.progress_interval=0.0"]
    sets += [f"ply.{k}.mesh.size=30.0" for k in range(n_plies)]
    return [a for s in sets for a in ("--set", s)]


@pytest.mark.parametrize("scene,extra", [
    ("demos/cantilever_weft.toml", ["--set", "solver.end_time=0.03", "--set", "output.frames=2",
                                    "--set", "solver.progress_interval=0.0"]),
    ("demos/rollup.toml", ["--set", "solver.end_time=0.02", "--set", "output.frames=2",
                           "--set", "solver.progress_interval=0.0"]),
    # P1, the strip turned wide (10 × 100 mm, the moment on the 100 mm edge; the two ranks'
    # cells meet 5 mm from it): the yarn hinges' and the follower edge moment's halo nodes
    ("demos/rollup.toml", ["--set", "solver.end_time=0.05", "--set", "output.frames=2",
                           "--set", "solver.progress_interval=0.0",
                           "--set", "ply.0.mesh.degree=1", "--set", "ply.0.size=[10.0,100.0]",
                           "--set", "edge_moment.0.box={xmin=9.99,xmax=11.0}",
                           "--set", "probe.0.point=[10.0,50.0]"]),
    ("demos/hemisphere_1ply.toml", _short_hemisphere(1)),
    ("demos/hemisphere.toml", _short_hemisphere(4)),             # P1, implicit, kinematic
    ("demos/hemisphere_penalty.toml", _short_hemisphere(4)),     # P2, penalty
    ("demos/hemisphere_wrinkle.toml", _short_hemisphere(1)),     # with in-plane yarn bending
], ids=["cantilever-weft", "rollup", "rollup-P1", "hemisphere-1ply", "hemisphere-4ply",
        "hemisphere-4ply-penalty", "hemisphere-wrinkle"])
def test_every_other_demo_one_and_two_ranks_agree(tmp_path, scene, extra):
    """The remaining demo scenes (bias extension, picture frame and the warp cantilever above),
    shortened: probe positions agree to 1e-8 of their size, energies to 1e-6 relative.

    Contact scenes: the summation order of nodal and holder forces differs across ranks
    (round-off), and every stick/slip switch and impact that the difference flips amplifies
    it. With the punch starting on the stack (no impact) a single ply is not sensitive: a
    serial run with the stroke perturbed by 1e-10 relative moves its probes by 1.2e-9 mm,
    and 1 and 2 ranks agree to 3e-13 mm (6e-15 of the size; with the wrinkle scene's in-plane
    bending 5e-13 mm), so single plies are held to the 1e-8 contract. (From the demos' 1 mm
    gap the punch hit the plies at speed: sensitivity 3e-3 mm, ranks 3e-7 mm apart.) The 4-ply
    stack stays *chaotic* at that level (ply–ply contact of four plies under a force-driven
    holder): the same 1e-10 seed moves its probes by 1.2e-4 mm once, a run on 2 ranks seeds
    differences at every step and ends 0.025 mm (4.5e-4 of the size) away, on 3 ranks 0.053 mm
    (9.4e-4), the energies 0.4 % and 1.2 % (measured on dolfinx 0.5; before, from the 1 mm
    gap: 0.049 mm on 0.5, 0.022 mm on 0.9). So for the stack the comparison is at engineering
    tolerance, about twice the largest of those: 0.2 % of the positions, 2 % of the energies."""
    _agree_with_one_rank(tmp_path, scene, extra, 2)


@pytest.mark.parametrize("scene,extra", [
    ("demos/bias_extension.toml", SHORT + ["--set", "ply.0.mesh.degree=2", "--set", "ply.0.mesh.size=5.0"]),
    ("demos/hemisphere_penalty.toml", _short_hemisphere(4)),
], ids=["bias-P2", "hemisphere-4ply-penalty"])
def test_three_ranks_agree(tmp_path, scene, extra):
    """A laptop has more than two cores: on 3 ranks (oversubscribed here) the partition has an
    odd number of parts, its boundaries cross the plies off their symmetry axes, and one rank's
    ply–ply contact reads master nodes owned by either of the two others. The same comparison
    as on 2 ranks (:func:`test_every_other_demo_one_and_two_ranks_agree`). Measured: the 4-ply
    stack 0.053 mm against a tolerance of 0.11 mm, energies within 1.2 %."""
    _agree_with_one_rank(tmp_path, scene, extra, 3)


def _agree_with_one_rank(tmp_path, scene, extra, ranks):
    """Probe positions and energies of ``scene`` on ``ranks`` ranks against 1 rank, within the
    tolerances of :func:`test_every_other_demo_one_and_two_ranks_agree`."""
    r1 = mpirun(1, scene, tmp_path / "np1", extra)
    r2 = mpirun(ranks, scene, tmp_path / f"np{ranks}", extra)
    assert r1["ranks"] == 1 and r2["ranks"] == ranks and r1["steps"] == r2["steps"]
    names = sorted(r1["probes"])

    def positions(r):
        return np.array([r["probes"][n]["position"] for n in names])

    p1, p2 = positions(r1), positions(r2)
    u1 = np.array([r1["probes"][n]["displacement"] for n in names])
    assert np.abs(u1).max() > 0.1                         # something moved
    scale = np.abs(p1).max()
    err = np.abs(p1 - p2).max()
    tol_p, tol_e = 1e-8 * scale, 1e-6
    if len(r1["plies"]) > 1 and r1.get("contact"):
        # the stack is chaotic at any seed (see test_every_other_demo_one_and_two_ranks_agree):
        # engineering agreement, 0.2 % of the probe positions (0.1 mm on an 8 mm stroke) and
        # 2 % of the energies
        tol_p, tol_e = 2e-3 * scale, 2e-2
    print(f"{scene}: max probe difference 1 vs {ranks} ranks {err:.3g} mm ({err / scale:.2g} "
          f"relative), tolerance {tol_p:.3g} mm")
    assert err <= tol_p
    for key in ("external", "internal", "kinetic"):
        assert r2["energies"][key] == pytest.approx(r1["energies"][key], rel=tol_e, abs=1e-12)


# --- the ply–ply halo exchange ------------------------------------------------------------------

def _halo_main(n_steps):
    """On 2 ranks: step the short 4-ply hemisphere ``n_steps``, then evaluate the ply–ply
    forces once through the sparse exchange (solver.ContactModel) and once from the same state
    with both plies of every pair allgathered and the master forces allreduced (the path it
    replaced); prints the largest difference relative to the largest force."""
    from mpi4py import MPI
    from fenicsx_drape.run import prepare
    from fenicsx_drape.scene import load_scene

    comm = MPI.COMM_WORLD
    extra = _short_hemisphere(4)
    scene = load_scene("demos/hemisphere_penalty.toml", [s for s in extra if s != "--set"])
    solver = prepare(scene, comm, log=lambda *a, **k: None)
    solver.dt_info["steps"] = n_steps
    solver.run()
    c = solver.contact
    # the force-driven holder's reaction, summed over the ranks in the pairs' collective
    # (ContactModel._global_rebuild) for the next tool motion, against an allreduce of its parts
    step_summed, summed = c._summed_reaction
    driven = [j for j, tool in enumerate(c.tools) if tool.motion == "force"]
    reaction = [comm.allreduce(float(c.tools[j].force_on_plies[2]), op=MPI.SUM) for j in driven]
    reaction_error = max(abs(summed.get(j, np.inf) - r) for j, r in zip(driven, reaction))
    names = ("ft", "stamp", "track", "stats", "acc")
    saved = [{n: getattr(p, n).copy() for n in names} for p in c.pairs]
    step = c.step + 1

    def zero():
        for st in c.plies:
            st.f_c[:] = 0.0
            st.pressure[:] = 0.0

    zero()
    c._evaluate_pairs_parallel(step)
    sparse = [np.concatenate([st.f_c, st.pressure]) for st in c.plies]
    halo = sum(h.recv_global.size for h in c.halos)
    for p, s in zip(c.pairs, saved):
        for n in names:
            getattr(p, n)[...] = s[n]
    zero()
    for g, st in zip(c.glob, c.plies):
        g["x"][g["entries"]] = np.concatenate(comm.allgather(st.ply.x[:st.n3]))
        g["v"][g["entries"]] = np.concatenate(comm.allgather(st.v[:st.n3]))
    for pair in c.pairs:
        A, B, ga, gb = c.plies[pair.a], c.plies[pair.b], c.glob[pair.a], c.glob[pair.b]
        ga["f"][:], gb["f"][:], ga["pressure"][:] = 0.0, 0.0, 0.0
        pair.forces(ga["x"], ga["v"], gb["x"], gb["v"], ga["mass"], gb["mass"], ga["area"],
                    c.dt, step, ga["f"], gb["f"], ga["pressure"], False)
        fb = comm.allreduce(gb["f"], op=MPI.SUM)
        A.f_c[:A.n3] += ga["f"][ga["own_e"]]
        B.f_c[:B.n3] += fb[gb["own_e"]]
        A.pressure[:A.ply.n_owned] += ga["pressure"][ga["owned_global"]]
    full = [np.concatenate([st.f_c, st.pressure]) for st in c.plies]
    err = comm.allreduce(max(np.abs(a - b).max() for a, b in zip(sparse, full)), op=MPI.MAX)
    scale = comm.allreduce(max(np.abs(b).max() for b in full), op=MPI.MAX)
    active = comm.allreduce(sum(p.n_active for p in c.pairs))
    halo = comm.allreduce(halo)
    builds = [p.n_builds for p in c.pairs]
    if comm.rank == 0:
        print(json.dumps({"error": err, "scale": scale, "active": active, "halo": halo,
                          "builds": builds, "driven": len(driven), "reaction": reaction,
                          "reaction_error": reaction_error,
                          "reaction_is_this_steps": step_summed == step - 1}))


def test_ply_contact_halo_exchange_equals_the_full_gather(tmp_path):
    """The sparse exchange of the parallel ply–ply contact (x, v of the master nodes of this
    rank's Verlet lists from their owners, forces back) gives the forces of the full allgather
    from the same state, to round-off, with master nodes actually crossing the partition; the
    holder's reaction summed in the same collective is the allreduce of its parts."""
    from pathlib import Path

    exe, env = mpi_launcher()
    here = Path(__file__).resolve().parent
    env["PYTHONPATH"] = ":".join([str(here.parent), str(here), env.get("PYTHONPATH", "")])
    code = "import test_mpi as t; import sys; t._halo_main(int(sys.argv[1]))"
    p = subprocess.run([exe, "-n", "2", sys.executable, "-c", code, "300"], env=env,
                       capture_output=True, text=True, timeout=600, cwd=str(here.parent))
    assert p.returncode == 0, p.stdout + p.stderr
    r = last_json_line(p.stdout)
    assert r["active"] > 0 and r["halo"] > 0 and min(r["builds"]) > 1, r
    assert r["error"] <= 1e-12 * r["scale"], r
    # the holder presses the stack: its summed reaction is that of this step, exactly the sum
    assert r["driven"] == 1 and abs(r["reaction"][0]) > 0.0 and r["reaction_is_this_steps"], r
    assert r["reaction_error"] == 0.0, r


def _ghost_exchange_main():
    """One halo.ghost_exchange over a P2 vector space, a degree-2 quadrature space (the moments'
    carrier) and the P2 space again, the last as ``halos`` (ExchangeLists joined into the same
    message, as the solver sends the P1 yarn hinges' halo nodes with the positions' ghosts),
    against dolfinx's own scatters of copies; prints the largest differences and the sums
    before and after the reverse update."""
    from mpi4py import MPI
    from dolfinx import fem, mesh
    from fenicsx_drape import compat
    from fenicsx_drape.halo import ghost_exchange, ghost_lists

    comm = MPI.COMM_WORLD
    msh = mesh.create_unit_square(comm, 9, 7)
    V, Q = compat.position_space(msh, 2), compat.quadrature_space(msh, 2, 3)
    mine = [fem.Function(V), fem.Function(Q), fem.Function(V)]
    ref = [fem.Function(V), fem.Function(Q), fem.Function(V)]
    rng = np.random.default_rng(17 + comm.rank)
    for a, b in zip(mine, ref):
        a.x.array[:] = rng.standard_normal(a.x.array.size)
        b.x.array[:] = a.x.array
    n_own = [compat.ghost_layout(fn.function_space)[1] * compat.num_owned_dofs(fn.function_space)
             for fn in mine]
    before = comm.allreduce(sum(float(a.x.array.sum()) for a in mine), op=MPI.SUM)
    exchange = ghost_exchange(comm, mine[:2], halos=[ghost_lists(comm, mine[2:])])
    exchange.reverse_add()
    for b in ref:
        compat.scatter_reverse_add(b)
    after = comm.allreduce(sum(float(a.x.array[:n].sum()) for a, n in zip(mine, n_own)),
                           op=MPI.SUM)
    reverse = max(float(np.abs(a.x.array - b.x.array).max()) for a, b in zip(mine, ref))
    exchange.forward()
    for b in ref:
        compat.scatter_forward(b)
    forward = max(float(np.abs(a.x.array - b.x.array).max()) for a, b in zip(mine, ref))
    ghosts = comm.allreduce(sum(a.x.array.size - n for a, n in zip(mine, n_own)), op=MPI.SUM)
    out = {"reverse": comm.allreduce(reverse, op=MPI.MAX),
           "forward": comm.allreduce(forward, op=MPI.MAX),
           "before": before, "after": after, "ghosts": ghosts}
    if comm.rank == 0:
        print(json.dumps(out))


@pytest.mark.parametrize("ranks", [2, 3])
def test_ghost_exchange_equals_dolfinx_scatters(ranks):
    """halo.ghost_exchange (the step's one message per ghost update for all plies, a term's
    halo lists joined into it) gives dolfinx's scatter_forward and scatter_reverse (add) of
    each array exactly, on 2 and 3
    ranks, and the reverse update conserves the global sum (every ghost contribution lands
    once in its owner)."""
    from pathlib import Path

    exe, env = mpi_launcher()
    here = Path(__file__).resolve().parent
    env["PYTHONPATH"] = ":".join([str(here.parent), str(here), env.get("PYTHONPATH", "")])
    code = "import test_mpi as t; t._ghost_exchange_main()"
    p = subprocess.run([exe, "-n", str(ranks), sys.executable, "-c", code], env=env,
                       capture_output=True, text=True, timeout=600, cwd=str(here.parent))
    assert p.returncode == 0, p.stdout + p.stderr
    r = last_json_line(p.stdout)
    assert r["ghosts"] > 0, r
    assert r["reverse"] == 0.0 and r["forward"] == 0.0, r
    assert abs(r["after"] - r["before"]) <= 1e-12 * r["ghosts"], r


def test_run_script_on_ranks_returns_rank_zeros_json(tmp_path):
    """launch.run_script_on_ranks (the benchmarks' 1- and 2-rank runs): the child runs on the
    asked number of ranks, its rank 0 writes the JSON, the caller gets it with the process time."""
    from fenicsx_drape.launch import run_script_on_ranks
    mpi_launcher()
    script = tmp_path / "child.py"
    script.write_text(
        "import json, sys\nfrom mpi4py import MPI\n"
        "c = MPI.COMM_WORLD\ns = c.allreduce(c.rank + 1)\n"
        "if c.rank == 0:\n"
        "    json.dump({'size': c.size, 'sum': s, 'arg': sys.argv[1]}, open(sys.argv[-1], 'w'))\n")
    row = run_script_on_ranks(2, script, ["x1"], tmp_path / "out.json")
    assert row["size"] == 2 and row["sum"] == 3 and row["arg"] == "x1"
    assert row["process_wall_time_s"] > 0.0


# --- the implicit yarn tension ------------------------------------------------------------------

PULL = """
[scene]
name = "warp_pull"

[material.G1151]
areal_density = 6.3e-10
thickness = 1.3
C11 = 1e4
C22 = 1e4
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]

[[ply]]
name = "strip"
material = "G1151"
size = [100.0, 20.0]
origin = [0.0, 0.0]
warp_angle = 0.0
mesh = { kind = "aligned", size = 10.0, degree = 1 }

[[clamp]]
name = "fixed"
ply = "strip"
box = { xmin = -1.0, xmax = 0.01 }
displacement = [0.0, 0.0, 0.0]

[[clamp]]
name = "pulled"
ply = "strip"
box = { xmin = 99.99, xmax = 101.0 }
displacement = [0.01, 0.0, 0.0]
ramp = "smooth"
ramp_time = 0.02

[solver]
end_time = 0.04
damping = 100.0
progress_interval = 0.0
yarn_tension = "implicit"

[output]
frames = 2
"""

IMPLICIT_CANTILEVER = [
    "--set", 'ply.0.mesh={kind = "aligned", size = 10.0, degree = 1, diagonals = "centre"}',
    "--set", "ply.0.size=[150.0, 40.0]", "--set", "solver.damping=40.0",
    "--set", "solver.end_time=0.5", "--set", 'solver.yarn_tension="implicit"',
    "--set", "output.frames=2", "--set", "solver.progress_interval=0.0"]


@pytest.mark.parametrize("case", ["pull", "cantilever"])
def test_implicit_tension_one_and_two_ranks_agree(tmp_path, case):
    """The implicit yarn tension on 2 ranks (its lines cross the partition and are solved whole
    on rank 0, solver/yarn_gather.py) equals the serial run to 1e-8: the pulled strip's
    reactions and tension (C11 ε = 1 N/mm, the closed form), the cantilever's tip and
    energies. The wall times are printed (the parallel efficiency, not asserted)."""
    if case == "pull":
        scene = tmp_path / "pull.toml"
        scene.write_text(PULL)
        scene, extra = str(scene), []
    else:
        scene, extra = "demos/cantilever_warp.toml", IMPLICIT_CANTILEVER
    r1 = mpirun(1, scene, tmp_path / "np1", extra)
    r2 = mpirun(2, scene, tmp_path / "np2", extra)
    assert r1["ranks"] == 1 and r2["ranks"] == 2 and r1["steps"] == r2["steps"]
    ply = next(iter(r1["plies"]))
    y1, y2 = (r["time_step_info"]["yarn_tension"][ply] for r in (r1, r2))
    assert y1["lines_across_ranks"] == 0 and y2["lines_across_ranks"] > 0
    assert y1["lines"] == y2["lines"]
    w1, w2 = r1["solver_wall_time_s"], r2["solver_wall_time_s"]
    print(f"{case}: {r1['steps']} steps, {y2['lines_across_ranks']} of {y2['lines']} lines "
          f"across the ranks; wall time 1 rank {w1:.3g} s, 2 ranks {w2:.3g} s: parallel "
          f"efficiency {w1 / (2 * w2):.2f}")
    if case == "pull":
        F = np.array(r1["reactions"]["pulled"])
        assert abs(F[0] / (1e4 * 1e-4 * 20.0) - 1.0) < 1e-3
        for name in r1["reactions"]:
            err = np.abs(np.array(r1["reactions"][name]) - r2["reactions"][name]).max()
            assert err <= 1e-8 * abs(F[0]), (name, err)
        for fam in ("warp", "weft"):
            np.testing.assert_allclose(y2["tension_range"][fam], y1["tension_range"][fam],
                                       rtol=0.0, atol=1e-8)
        assert y1["tension_range"]["warp"] == pytest.approx([1.0, 1.0], rel=1e-3)
    else:
        p1 = np.array(r1["probes"]["tip"]["position"])
        p2 = np.array(r2["probes"]["tip"]["position"])
        assert abs(r1["probes"]["tip"]["displacement"][2]) > 10.0
        assert np.abs(p1 - p2).max() <= 1e-8 * np.abs(p1).max()
    for key in ("external", "internal", "kinetic", "yarn_tension", "yarn_tension_energy"):
        assert r2["energies"][key] == pytest.approx(r1["energies"][key], rel=1e-8, abs=1e-15)
    assert y2["projections"] == y1["projections"] and y2["unconverged"] == 0
