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
