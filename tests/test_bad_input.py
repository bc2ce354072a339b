"""Bad scenes and failed runs through the command line (fenicsx_drape/cli.py).

Every malformed or nonsensical scene must exit non-zero (2: bad input, 3: the run failed) with a
message that names the offending key or file, and must leave neither a results.json nor a
``.partial-*`` staging directory (nor any XDMF/HDF5 file) in the output directory. A run that
fails removes an older results.json of the same directory. ``--set`` overrides are parsed by
dotted path (array entries by index or by name).

Runs are tiny (a 20 x 10 mm ply, ~200 steps); a few cases also go through a real subprocess of
``python -m fenicsx_drape.cli`` to check exit codes and stderr as a user sees them.
"""

import copy
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fenicsx_drape import cli
from fenicsx_drape.scene import SceneError, load_scene

REPO = Path(__file__).resolve().parents[1]
BIAS = REPO / "demos" / "bias_extension.toml"

G1151_C12 = [0.088, -0.83, 2.92, -4.01, 2.03]
# The seed's misprint: the cubic term -4.01 |γ|³ printed as |γ|² (added to the 2.92 |γ|²), so
# C12(γ) = 0.088 - 0.83 γ - 1.09 γ² + 2.03 γ⁴, which is negative around γ = 0.2 ... 0.8 rad.
C12_TYPO = [0.088, -0.83, 2.92 - 4.01, 0.0, 2.03]

BASE = {
    "scene": {"name": "tiny"},
    "material": {"M": {"areal_density": 6.3e-10, "thickness": 1.3, "C11": 10000.0,
                       "C22": 10000.0, "C12": G1151_C12, "D11": 0.0, "D22": 0.0}},
    "ply": [{"name": "p", "material": "M", "size": [20.0, 10.0], "origin": [0.0, 0.0],
             "warp_angle": 45.0, "mesh": {"kind": "aligned", "size": 2.5, "degree": 1}}],
    "clamp": [{"name": "fixed", "ply": "p", "box": {"xmin": -1.0, "xmax": 0.01}},
              {"name": "moving", "ply": "p", "box": {"xmin": 19.99, "xmax": 21.0},
               "displacement": [0.05, 0.0, 0.0], "ramp": "smooth"}],
    "solver": {"end_time": 1e-4, "time_step_safety": 0.9},
    "output": {"directory": "unused", "frames": 2,
               "fields": ["displacement", "shear_angle", "fibre_directions", "N"]},
    "probe": [{"name": "centre", "ply": "p", "point": [10.0, 5.0]}],
}


# --- helpers (no conftest: another file may own tests/conftest.py) -----------------------------

def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(data: dict) -> str:
    """Scene dict → TOML: top-level scalars, then [table]s and [[array]]s with inline values."""
    head, body = [], []
    for key, v in data.items():
        k = json.dumps(key)
        if isinstance(v, dict):
            body.append(f"[{k}]")
            body += [f"{json.dumps(a)} = {toml_value(b)}" for a, b in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for entry in v:
                body.append(f"[[{k}]]")
                body += [f"{json.dumps(a)} = {toml_value(b)}" for a, b in entry.items()]
        else:
            head.append(f"{k} = {toml_value(v)}")
    return "\n".join(head + body) + "\n"


def write_scene(tmp_path, data=None, text=None, name="scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(text if text is not None else to_toml(data if data is not None else BASE))
    return path


def cli_env():
    env = dict(os.environ)           # a child MPI process needs the parent's environment
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


def run_subprocess(args, cwd):
    return subprocess.run([sys.executable, "-m", "fenicsx_drape.cli", *map(str, args)],
                          cwd=cwd, env=cli_env(), capture_output=True, text=True, timeout=300)


def assert_clean(out: Path):
    """No result, no staging directory, no half-written XDMF in the output directory."""
    if not out.exists():
        return
    assert out.is_dir()
    left = sorted(p.name for p in out.iterdir())
    assert "results.json" not in left, left
    assert not [n for n in left if n.startswith(".partial-")], left
    assert not [n for n in left if n.endswith((".xdmf", ".h5", ".tmp"))], left


def assert_error(code, err, expected_code, needles):
    assert code == expected_code, f"exit {code}, expected {expected_code}; stderr:\n{err}"
    assert err.startswith("fenicsx-drape: "), err
    for n in needles:
        assert n in err, f"{n!r} not in stderr:\n{err}"
    assert "Traceback" not in err, err


def mutated(fn):
    data = copy.deepcopy(BASE)
    fn(data)
    return data


def setitem(path, value):
    """Mutation that sets data[a][b]... = value (ints index arrays)."""
    def fn(data):
        node = data
        for p in path[:-1]:
            node = node[p]
        node[path[-1]] = value
    return fn


def delitem(path):
    def fn(data):
        node = data
        for p in path[:-1]:
            node = node[p]
        del node[path[-1]]
    return fn


# --- the matrix --------------------------------------------------------------------------------
# id: (mutation of BASE, or raw TOML text; extra --set; exit code; substrings of the message)

MAT = ["material", "M"]
PLY = ["ply", 0]
MESH = ["ply", 0, "mesh"]

CASES = {
    "toml-syntax": ("[scene]\nname = \"x\"\n[solver\nend_time = 1.0\n", [], 2,
                    ["malformed TOML", "scene.toml"]),
    "toml-binary": (b"\xff\xfe\x00garbage", [], 2, ["scene.toml", "not a text file"]),
    "unknown-top-level-key": (setitem(["solvers"], {"end_time": 1.0}), [], 2,
                              ["top level", "solvers"]),
    "unknown-scene-key": (setitem(["scene", "nmae"], "x"), [], 2, ["[scene]", "nmae"]),
    "unknown-solver-key": (setitem(["solver", "endtime"], 1.0), [], 2, ["[solver]", "endtime"]),
    "unknown-ply-key": (setitem(PLY + ["warp"], 45.0), [], 2, ["ply 'p'", "warp"]),
    "unknown-mesh-key": (setitem(MESH + ["h"], 1.0), [], 2, ["ply 'p'.mesh", "h"]),
    "unknown-material-key": (setitem(MAT + ["C66"], 1.0), [], 2, ["material.M", "C66"]),
    "unknown-clamp-key": (setitem(["clamp", 1, "disp"], [1.0, 0, 0]), [], 2,
                          ["clamp 'moving'", "disp"]),
    "unknown-box-key": (setitem(["clamp", 0, "box", "zmin"], 0.0), [], 2,
                        ["clamp 'fixed'.box", "zmin"]),
    "unknown-output-key": (setitem(["output", "frame"], 3), [], 2, ["[output]", "frame"]),
    "unknown-probe-key": (setitem(["probe", 0, "pt"], [1.0, 1.0]), [], 2, ["probe 'centre'", "pt"]),
    "C11-string": (setitem(MAT + ["C11"], "10000"), [], 2, ["C11", "expected a number"]),
    "end_time-list": (setitem(["solver", "end_time"], [0.1]), [], 2,
                      ["end_time", "expected a number"]),
    "frames-float": (setitem(["output", "frames"], 2.5), [], 2, ["frames", "integer"]),
    "warp_angle-nan": (setitem(PLY + ["warp_angle"], float("nan")), [], 2,
                       ["warp_angle", "finite"]),
    "missing-material-table": (delitem(["material"]), [], 2, ["material"]),
    "missing-solver-table": (delitem(["solver"]), [], 2, ["solver", "end_time"]),
    "missing-end_time": (delitem(["solver", "end_time"]), [], 2, ["end_time", "missing"]),
    "missing-C12": (delitem(MAT + ["C12"]), [], 2, ["C12", "missing"]),
    "no-ply": (delitem(["ply"]), [], 2, ["ply"]),
    "unknown-material": (setitem(PLY + ["material"], "G1152"), [], 2,
                         ["ply 'p'", "material", "G1152"]),
    "duplicate-ply-name": (lambda d: d["ply"].append(copy.deepcopy(d["ply"][0])), [], 2,
                           ["duplicate", "'p'"]),
    "duplicate-clamp-name": (setitem(["clamp", 1, "name"], "fixed"), [], 2,
                             ["duplicate", "'fixed'"]),
    "duplicate-probe-name": (lambda d: d["probe"].append(dict(d["probe"][0], point=[5.0, 5.0])),
                             [], 2, ["duplicate", "'centre'"]),
    "C11-negative": (setitem(MAT + ["C11"], -1.0), [], 2, ["C11", "> 0"]),
    "C11-zero": (setitem(MAT + ["C11"], 0.0), [], 2, ["C11", "> 0"]),
    "C22-negative": (setitem(MAT + ["C22"], -10000.0), [], 2, ["C22", "> 0"]),
    "C22-zero": (setitem(MAT + ["C22"], 0), [], 2, ["C22", "> 0"]),
    "areal_density-negative": (setitem(MAT + ["areal_density"], -6.3e-10), [], 2,
                               ["areal_density", "> 0"]),
    "areal_density-zero": (setitem(MAT + ["areal_density"], 0.0), [], 2, ["areal_density", "> 0"]),
    "thickness-negative": (setitem(MAT + ["thickness"], -1.3), [], 2, ["thickness", "> 0"]),
    "thickness-zero": (setitem(MAT + ["thickness"], 0.0), [], 2, ["thickness", "> 0"]),
    "D11-negative": (setitem(MAT + ["D11"], -10.5), [], 2, ["D11", ">= 0"]),
    "D22-negative": (setitem(MAT + ["D22"], -1.0), [], 2, ["D22", ">= 0"]),
    "compression_factor-above-1": (setitem(MAT + ["compression_factor"], 1.5), [], 2,
                                   ["compression_factor"]),
    "C12-polynomial-typo-negative": (setitem(MAT + ["C12"], C12_TYPO), [], 2,
                                     ["C12", "> 0", "60"]),
    "C12-negative-constant": (setitem(MAT + ["C12"], -0.1), [], 2, ["C12", "> 0"]),
    "C12-empty-polynomial": (setitem(MAT + ["C12"], []), [], 2, ["C12"]),
    "C12-string": (setitem(MAT + ["C12"], "0.088"), [], 2, ["C12"]),
    "C12-empty-table": (setitem(MAT + ["C12"], {"table": []}), [], 2, ["C12", "table"]),
    "C12-one-row-table": (setitem(MAT + ["C12"], {"table": [[0.0, 0.1]]}), [], 2,
                          ["C12", "table"]),
    "C12-non-increasing-table": (setitem(MAT + ["C12"], {"table": [[0.0, 0.1], [0.5, 0.2],
                                                                   [0.3, 0.3]]}), [], 2,
                                 ["C12", "increasing"]),
    "C12-table-bad-rows": (setitem(MAT + ["C12"], {"table": [[0.0, 0.1, 9.0], [1.0, 0.2, 9.0]]}),
                           [], 2, ["C12", "rows"]),
    "C12-table-negative-value": (setitem(MAT + ["C12"], {"table": [[0.0, 0.1], [1.0, -0.2]]}),
                                 [], 2, ["C12", "> 0"]),
    "C12-table-unknown-key": (setitem(MAT + ["C12"], {"table": [[0.0, 0.1], [1.0, 0.2]],
                                                      "kind": "linear"}), [], 2,
                              ["C12", "kind"]),
    "ply-size-negative": (setitem(PLY + ["size"], [20.0, -10.0]), [], 2, ["size", "positive"]),
    "ply-size-one-number": (setitem(PLY + ["size"], [20.0]), [], 2, ["size", "2 numbers"]),
    "mesh-size-negative": (setitem(MESH + ["size"], -2.5), [], 2, ["ply 'p'.mesh", "size", "> 0"]),
    "mesh-size-zero": (setitem(MESH + ["size"], 0.0), [], 2, ["ply 'p'.mesh", "size", "> 0"]),
    "mesh-size-larger-than-ply": (setitem(MESH + ["size"], 30.0), [], 2,
                                  ["ply 'p'.mesh", "size", "larger than the ply"]),
    "mesh-degree-3": (setitem(MESH + ["degree"], 3), [], 2, ["degree", "1 or 2"]),
    "mesh-kind-unknown": (setitem(MESH + ["kind"], "quads"), [], 2, ["kind", "quads"]),
    "mesh-not-a-table": (setitem(PLY + ["mesh"], "aligned"), [], 2, ["mesh", "table"]),
    "clamp-box-selects-nothing": (setitem(["clamp", 1, "box"], {"xmin": 100.0, "xmax": 110.0}),
                                  [], 2, ["clamp 'moving'", "selects no node"]),
    "clamp-box-empty": (setitem(["clamp", 1, "box"], {"xmin": 21.0, "xmax": 19.0}), [], 2,
                        ["clamp 'moving'", "box"]),
    "clamp-without-node-set": (delitem(["clamp", 1, "box"]), [], 2, ["clamp 'moving'", "box"]),
    "clamp-unknown-ply": (setitem(["clamp", 0, "ply"], "ply7"), [], 2,
                          ["clamp 'fixed'", "unknown ply", "ply7"]),
    "clamp-unknown-ramp": (setitem(["clamp", 1, "ramp"], "cubic"), [], 2, ["ramp", "cubic"]),
    "clamp-singular-affine": (setitem(["clamp", 1, "affine"], {"matrix": [[1.0, 1.0], [1.0, 1.0]]}),
                              [], 2, ["affine", "matrix", "determinant"]),
    "probe-outside-ply": (setitem(["probe", 0, "point"], [25.0, 5.0]), [], 2,
                          ["probe 'centre'", "point", "outside"]),
    "probe-unknown-ply": (setitem(["probe", 0, "ply"], "q"), [], 2, ["probe 'centre'", "'q'"]),
    "output-unknown-field": (setitem(["output", "fields"], ["displacement", "stress"]), [], 2,
                             ["fields", "stress"]),
    "output-fields-string": (setitem(["output", "fields"], "displacement"), [], 2, ["fields"]),
    "frames-negative": (setitem(["output", "frames"], -1), [], 2, ["frames", ">= 0"]),
    "checkpoint_every-negative": (setitem(["output", "checkpoint_every"], -5), [], 2,
                                  ["[output]", "checkpoint_every", ">= 0"]),
    "checkpoint_every-float": (setitem(["output", "checkpoint_every"], 10.5), [], 2,
                               ["checkpoint_every", "integer"]),
    "checkpoint_interval-negative": (setitem(["output", "checkpoint_interval"], -1.0), [], 2,
                                     ["checkpoint_interval", ">= 0"]),
    "max_kinetic_ratio-negative": (setitem(["solver", "max_kinetic_ratio"], -0.1), [], 2,
                                   ["[solver]", "max_kinetic_ratio", ">= 0"]),
    "max_penetration-negative": (setitem(["contact"], {"max_penetration": -0.05}), [], 2,
                                 ["[contact]", "max_penetration", ">= 0"]),
    "time_step_safety-above-1": (setitem(["solver", "time_step_safety"], 1.5), [], 2,
                                 ["time_step_safety", "(0, 1]"]),
    "time_step_safety-zero": (setitem(["solver", "time_step_safety"], 0.0), [], 2,
                              ["time_step_safety"]),
    "min_time_step_ratio-above-1": (setitem(["solver", "min_time_step_ratio"], 1.0), [], 2,
                                    ["min_time_step_ratio", "(0, 1)"]),
    "end_time-zero": (setitem(["solver", "end_time"], 0.0), [], 2, ["end_time", "> 0"]),
    "time_step-negative": (setitem(["solver", "time_step"], -1e-7), [], 2, ["time_step", ">= 0"]),
    "mass_scaling-zero": (setitem(["solver", "mass_scaling"], 0.0), [], 2, ["mass_scaling"]),
    "damping-negative": (setitem(["solver", "damping"], -1.0), [], 2, ["damping"]),
    "assembly-unknown": (setitem(["solver", "assembly"], "slow"), [], 2, ["assembly", "slow"]),
    "bending_assembly-unknown": (setitem(["solver", "bending_assembly"], "fast"), [], 2,
                                 ["bending_assembly", "numba", "ufl", "fast"]),
    "gravity-two-numbers": (setitem(["gravity"], {"acceleration": [0.0, -9810.0]}), [], 2,
                            ["gravity", "acceleration", "3 numbers"]),
    # wrong units (lengths in mm, mass in t, time in s)
    "areal_density-in-kg-per-m2": (setitem(MAT + ["areal_density"], 0.63), [], 2,
                                   ["areal_density", "kg/m²", "t/mm²"]),
    "thickness-in-micrometres": (setitem(MAT + ["thickness"], 1300.0), [], 2,
                                 ["thickness", "units are mm"]),
    "gravity-in-m-per-s2": (setitem(["gravity"], {"acceleration": [0.0, 0.0, -9.81]}), [], 2,
                            ["gravity", "acceleration", "m/s²", "9810"]),
    # geometry that cannot start
    "overlapping-plies": (lambda d: d["ply"].append(dict(copy.deepcopy(d["ply"][0]), name="q",
                                                         origin=[5.0, 2.0], z=0.5)), [], 2,
                          ["'p' and 'q' overlap", "0.5 mm apart"]),
    "ply-inside-die": (setitem(["tooling"], {"kind": "hemisphere", "place_plies": False,
                                             "punch_stroke": 1.0}), [], 2,
                       ["tooling", "ply 'p' starts inside the die", "-0.65"]),
    "ply-inside-holder": (lambda d: (d.update(tooling={"kind": "hemisphere", "place_plies": False,
                                                       "punch_stroke": 1.0}),
                                     d["ply"][0].update(z=1.0)), [], 2,
                          ["ply 'p' starts inside the blank holder", "1.65"]),
    # run failures (exit 3)
    "time_step-above-stable": (None, ["solver.time_step=1e-3"], 3,
                               ["solver.time_step", "stable"]),
    # --set errors
    "set-without-equals": (None, ["solver.end_time"], 2, ["--set", "solver.end_time", "key=value"]),
    "set-unknown-key": (None, ["solver.endtime=1e-4"], 2, ["[solver]", "endtime"]),
    "set-unknown-array-entry": (None, ["ply.nosuch.z=1.0"], 2, ["ply.nosuch.z", "nosuch"]),
    "set-array-index-out-of-range": (None, ["ply.3.z=1.0"], 2, ["ply.3.z", "'3'"]),
    "set-whole-array": (None, ["ply=1"], 2, ["ply", "array of tables"]),
    "set-through-a-number": (None, ["solver.end_time.x.y=1"], 2, ["solver.end_time", "not a table"]),
    "set-array-without-index": (None, ["clamp.ramp=linear"], 2, ["clamp.ramp"]),
    "set-empty-key": (None, ["=1"], 2, ["empty key"]),
    "set-bad-type": (None, ["output.frames=two"], 2, ["frames", "integer", "'two'"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_scene_cli(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)          # BASE's output.directory "unused" is relative
    scene, overrides, code, needles = CASES[case]
    if isinstance(scene, bytes):
        path = tmp_path / "scene.toml"
        path.write_bytes(scene)
    elif isinstance(scene, str):
        path = write_scene(tmp_path, text=scene)
    else:
        path = write_scene(tmp_path, mutated(scene) if scene else BASE)
    out = tmp_path / "out"
    args = ["run", str(path), "-o", str(out)]
    for o in overrides:
        args += ["--set", o]
    rc = cli.main(args)
    captured = capsys.readouterr()
    assert_error(rc, captured.err, code, needles)
    if code == 2 and not case.startswith("set-"):
        # a scene error names the file
        assert "scene.toml" in captured.err, captured.err
    assert_clean(out)
    assert not (tmp_path / "unused").exists()


@pytest.mark.parametrize("case", ["C11-negative", "unknown-mesh-key", "mesh-degree-3",
                                  "output-unknown-field"])
def test_bad_scene_check(case, tmp_path, capsys):
    """`check` refuses the same scenes with the same messages."""
    scene, overrides, code, needles = CASES[case]
    path = write_scene(tmp_path, mutated(scene))
    rc = cli.main(["check", str(path)])
    assert_error(rc, capsys.readouterr().err, code, needles)


def test_base_scene_is_valid(tmp_path, capsys):
    """The matrix's base scene itself passes `check` (so each case fails for its own reason)."""
    rc = cli.main(["check", str(write_scene(tmp_path))])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "time step" in captured.out


def test_typo_polynomial_really_negative():
    """The misprinted seed polynomial dips below zero on [0, 60°], the correct one does not."""
    import numpy as np
    g = np.linspace(0.0, np.pi / 3, 601)
    assert np.polynomial.polynomial.polyval(g, C12_TYPO).min() < 0.0
    assert np.polynomial.polynomial.polyval(g, G1151_C12).min() > 0.0


def test_missing_scene_file(tmp_path, capsys):
    missing = tmp_path / "nope" / "scene.toml"
    rc = cli.main(["run", str(missing), "-o", str(tmp_path / "out")])
    assert_error(rc, capsys.readouterr().err, 2, ["not found", str(missing)])
    assert not (tmp_path / "out").exists()
    rc = cli.main(["check", str(tmp_path)])          # a directory is not a scene file
    assert_error(rc, capsys.readouterr().err, 2, ["not found", str(tmp_path)])


@pytest.mark.parametrize("where", ["option", "scene"])
def test_unwritable_output_directory(where, tmp_path, capsys):
    """Output below a regular file (tests run as root, where chmod 0o500 would not stop us)."""
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory\n")
    out = blocker / "results"
    if where == "option":
        path, args = write_scene(tmp_path), ["-o", str(out)]
    else:
        path, args = write_scene(tmp_path, mutated(setitem(["output", "directory"], str(out)))), []
    rc = cli.main(["run", str(path), *args])
    assert_error(rc, capsys.readouterr().err, 2, [str(out), "not writable"])
    assert blocker.read_text() == "not a directory\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "scene.toml"]


def diverging_args(out):
    # 100 mm in 1e-4 s on a 150 mm specimen: far beyond the wave speed; blows up in ~200 steps
    return ["run", str(BIAS), "-o", str(out), "--set", "solver.end_time=1e-4",
            "--set", "clamp.moving.displacement=[100.0, 0.0, 0.0]", "--set", "output.frames=4",
            "--set", "solver.progress_interval=0.0"]


def test_diverging_run(tmp_path, capsys):
    out = tmp_path / "out"
    rc = cli.main(diverging_args(out))
    captured = capsys.readouterr()
    assert_error(rc, captured.err, 3, ["diverged", "step"])
    assert out.is_dir() and list(out.iterdir()) == [], list(out.iterdir())


@pytest.mark.parametrize("failure", ["diverged", "time_step-above-stable"])
def test_failed_run_removes_older_results(failure, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.json").write_text('{"scene": "an older run"}\n')
    (out / "notes.txt").write_text("keep me\n")
    if failure == "diverged":
        args = diverging_args(out)
    else:
        args = ["run", str(write_scene(tmp_path)), "-o", str(out), "--set", "solver.time_step=1e-3"]
    rc = cli.main(args)
    assert_error(rc, capsys.readouterr().err, 3, [failure.split("-")[0]])
    assert_clean(out)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


# --- subprocess: what a user sees -----------------------------------------------------------

@pytest.mark.parametrize("case", ["unknown-solver-key", "C12-polynomial-typo-negative",
                                  "set-without-equals"])
def test_bad_scene_subprocess(case, tmp_path):
    scene, overrides, code, needles = CASES[case]
    path = write_scene(tmp_path, mutated(scene) if scene else BASE)
    out = tmp_path / "out"
    args = ["run", path, "-o", out] + [a for o in overrides for a in ("--set", o)]
    proc = run_subprocess(args, cwd=tmp_path)
    assert_error(proc.returncode, proc.stderr, code, needles)
    assert_clean(out)


def test_missing_scene_file_subprocess(tmp_path):
    proc = run_subprocess(["check", "missing.toml"], cwd=tmp_path)
    assert_error(proc.returncode, proc.stderr, 2, ["not found", "missing.toml"])


def test_diverging_run_subprocess(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.json").write_text("{}\n")
    proc = run_subprocess(diverging_args(out), cwd=tmp_path)
    assert_error(proc.returncode, proc.stderr, 3, ["diverged"])
    assert list(out.iterdir()) == []


def test_usage_error_subprocess(tmp_path):
    """argparse errors (no scene, unknown command) exit 2 with usage on stderr."""
    proc = run_subprocess(["frobnicate"], cwd=tmp_path)
    assert proc.returncode == 2 and "usage" in proc.stderr
    proc = run_subprocess(["run"], cwd=tmp_path)
    assert proc.returncode == 2 and "scene" in proc.stderr


# --- --set override parsing ----------------------------------------------------------------

def test_set_overrides_parse(tmp_path):
    def rename(d):
        for entry in d["ply"] + d["clamp"] + d["probe"]:
            entry.update({"name" if entry in d["ply"] else "ply": "specimen"})
    path = write_scene(tmp_path, mutated(rename))
    s = load_scene(path, ["ply.0.warp_angle=30", "ply.specimen.mesh.size=5.0",
                          "clamp.moving.displacement=[1.0,0,0]", "solver.end_time=2e-4",
                          "clamp.1.ramp=linear", "scene.name=renamed", "output.frames=0",
                          "material.M.C12=[0.1, 0.2]", "ply.specimen.mesh={kind = \"aligned\", size = 2.0}",
                          "clamp.fixed.ply=specimen", "output.directory=some dir/with = sign"])
    (ply,) = s.plies
    assert ply.warp_angle == 30.0
    assert ply.mesh.size == 2.0 and ply.mesh.kind == "aligned"   # the later override wins
    moving = {c.name: c for c in s.clamps}["moving"]
    assert moving.displacement == (1.0, 0.0, 0.0) and moving.ramp == "linear"
    assert s.solver.end_time == 2e-4 and s.name == "renamed" and s.output.frames == 0
    assert s.materials["M"].C12_polynomial == [0.1, 0.2]
    assert s.output.directory == "some dir/with = sign"           # not TOML: kept as a string
    s = load_scene(path, ["ply.specimen.mesh.size=5.0"])
    assert s.plies[0].mesh.size == 5.0
    # new optional keys can be added by --set
    s = load_scene(path, ["gravity.acceleration=[0, 0, -9810]", "solver.damping=10"])
    assert s.gravity == (0.0, 0.0, -9810.0) and s.solver.damping == 10.0


@pytest.mark.parametrize("item, needle", [
    ("solver.end_time", "key=value"),
    ("ply.nosuch.z=1", "nosuch"),
    ("ply.7.z=1", "'7'"),
    ("solver.end_time.x=1", "solver.end_time"),
    ("solver.end_time.x.y=1", "solver.end_time"),
    ("ply=3", "ply"),
])
def test_set_override_errors(item, needle, tmp_path):
    with pytest.raises(SceneError) as exc:
        load_scene(write_scene(tmp_path), [item])
    assert needle in str(exc.value)


def test_set_overrides_through_cli(tmp_path, capsys):
    """`check --set` takes effect (halving the mesh size about quadruples the cells)."""
    path = write_scene(tmp_path)
    assert cli.main(["check", str(path)]) == 0
    coarse = capsys.readouterr().out
    assert cli.main(["check", str(path), "--set", "ply.p.mesh.size=1.25"]) == 0
    fine = capsys.readouterr().out
    cells = [int(t.split(" cells")[0].split()[-1]) for t in (coarse, fine)]
    assert 3 * cells[0] < cells[1] < 5 * cells[0], (coarse, fine)
