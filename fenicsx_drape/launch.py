"""Starting ``mpirun -n N`` child runs (the tests and benchmarks that run the program as a user
would, one process group per rank count)."""

from __future__ import annotations

import os
import shutil


def mpirun_environment():
    """(mpirun path or None, environment). The environment is a fresh copy (a child mpirun of a
    process that imported mpi4py otherwise fails); as root Open MPI needs the two ALLOW
    variables, and oversubscription is allowed for 2 ranks on small machines (Open MPI 4 reads
    OMPI_MCA_*, 5 PRTE_MCA_*); the Makefile sets them too. Values already set are kept."""
    exe = shutil.which("mpirun") or shutil.which("mpiexec")
    env = dict(os.environ)
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    env.setdefault("PRTE_MCA_rmaps_default_mapping_policy", ":oversubscribe")
    return exe, env


def run_script_on_ranks(n: int, script, args, out, cwd=None) -> dict:
    """Run ``mpirun -n n python script *args --out out`` (the script's rank 0 writes a JSON
    object to ``out``) and return that object, with ``process_wall_time_s``: the whole child,
    start-up, JIT cache load, meshing and set-up included. Raises RuntimeError without mpirun."""
    import json
    import subprocess
    import sys
    import time
    from pathlib import Path

    exe, env = mpirun_environment()
    if exe is None:
        raise RuntimeError("no mpirun on PATH")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [exe, "-n", str(n), sys.executable, str(Path(script).resolve()), *map(str, args),
           "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, cwd=cwd)
    row = json.loads(out.read_text())
    row["process_wall_time_s"] = time.perf_counter() - t0
    return row
