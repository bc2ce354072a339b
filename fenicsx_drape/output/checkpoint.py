"""Checkpoint and restart of the explicit step loop.

A checkpoint is one HDF5 file (h5py, serial: rank 0 gathers and writes, reads and scatters)
holding everything the step loop keeps between two steps, so that a restarted run continues
*bitwise* like the uninterrupted one on the same number of ranks:

- ``/`` attributes: format, version, scene name and hash (:func:`scene_hash`), ranks, step,
  time, time step, number of steps, dolfinx version;
- ``/history``: the history samples so far (JSON text; results.json is JSON too, so the
  round trip is exact);
- ``/frames``: attribute ``times`` of the XDMF frames written so far;
- ``/rank_<r>/state/<key>``: the rank's local arrays (owned and ghost entries) and scalars:
  positions, velocities v and v_old, forces, the law's state at the quadrature points (F_prev,
  resultants, frame components, κ, M ... : every array of :class:`solver.state.PlyState` and
  of its force terms), the tools (position, velocity, force, work), the contact springs (stick forces, stamps, tracked
  triangles, statistics and dissipation), the ply–ply Verlet lists (kept rather than rebuilt:
  a rebuild at another step would change the candidate order and the last bits; the parallel
  halo exchanges are not stored: they are made again from the restored lists) and the
  energy accumulators;
- ``/rank_<r>/frames/<j>/<ply>/<field>``: the data of the XDMF frames so far, so that the
  restarted run rewrites them and its result directory looks like an uninterrupted run's;
- ``/rank_<r>`` attribute ``partition``: a fingerprint of the rank's reference coordinates
  (a different partition is refused).

The solver's state is collected generically (every ndarray and number attribute of the
per-ply, force-term, tool and contact objects, see :func:`collect_state`), so state added by a
new term is checkpointed without changes here.

Restarting on a different number of ranks is refused (:class:`CheckpointError`), as is a
restart with a different scene (the hash covers every scene key except output.directory,
output.checkpoint_every, output.checkpoint_interval, solver.progress_interval and the health
limits).
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI

from fenicsx_drape import compat
from fenicsx_drape.output.jsonfile import json_default

FORMAT = "fenicsx-drape checkpoint"
# 4: the recorded frames of a degree-2 ply hold its mid-side positions; 3: the recorded frames'
#    displacement measured from the written flat mesh, x − (X, Y, 0), and the
#    implicit tension's multipliers; 2: the state of each force term under its own name;
#    1: before the terms
VERSION = 4
#: the file a run's periodic and signal checkpoints go to, inside the output directory
CHECKPOINT_NAME = "checkpoint.h5"
#: scene keys that may differ between a run and its restart
_UNHASHED = {("output", "directory"), ("output", "checkpoint_every"),
             ("output", "checkpoint_interval"),
             ("solver", "progress_interval"),
             # health limits: they stop a run but do not change it (continue past a breach)
             ("solver", "max_fibre_strain"), ("solver", "min_area_ratio"),
             ("solver", "max_energy_error"), ("solver", "max_kinetic_ratio"),
             ("contact", "max_penetration")}
#: how often (steps) ranks agree on a pending signal in parallel (one small allreduce)
SIGNAL_POLL_STEPS = 16


class CheckpointError(ValueError):
    """A checkpoint that cannot be written or used for this run (the message says why)."""


class RunInterrupted(Exception):
    """SIGINT/SIGTERM (``signum``) or the requested stop step (``signum`` = 0): a checkpoint
    was written at the end of the current step."""

    def __init__(self, signum: int, path, step: int):
        self.signum, self.path, self.step = signum, Path(path), step
        why = signal.Signals(signum).name + " received" if signum else "stop step reached"
        super().__init__(f"{why}: stopped after step {step}, checkpoint written to {self.path}")

    @property
    def exit_code(self) -> int:
        """128 + signal number, as a shell reports a process ended by that signal: 130
        (SIGINT), 143 (SIGTERM); 4 for the stop step (``--stop-at``)."""
        return 128 + self.signum if self.signum else 4


# --- the scene ---------------------------------------------------------------------------------

def scene_hash(scene) -> str:
    """SHA-256 of the scene's keys (after ``--set`` overrides) except the ones that may change
    on a restart (``_UNHASHED``)."""
    raw = json.loads(json.dumps(scene.raw, default=str))
    for table, key in _UNHASHED:
        if isinstance(raw.get(table), dict):
            raw[table].pop(key, None)
    text = json.dumps(raw, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


# --- the solver's state --------------------------------------------------------------------------

_NUMBER = (int, float, np.integer, np.floating)


def _fields(obj, skip=()):
    """(name, value) of the ndarray and number (not bool) attributes of ``obj``."""
    for name, val in vars(obj).items():
        if name in skip:
            continue
        if isinstance(val, np.ndarray) or (isinstance(val, _NUMBER) and not isinstance(val, bool)):
            yield name, val


def _objects(solver):
    """(prefix, object, resizable) of everything whose attributes are state."""
    out = []
    for k, st in enumerate(solver.plies):
        out.append((f"ply{k}", st, False))
        for term in st.terms:                       # the terms' own arrays (loads, tables)
            out.append((f"ply{k}:{term.name}", term, False))
    c = solver.contact
    if c is not None:
        for i, tool in enumerate(c.tools):
            out.append((f"tool{i}", tool, False))
        for i, (_, _, tc) in enumerate(c.tool_pairs):
            out.append((f"toolcontact{i}", tc, False))
        for i, pair in enumerate(c.pairs):
            out.append((f"pair{i}", pair, True))      # Verlet lists change size on rebuilds
    return out


def collect_state(solver) -> dict:
    """Name → array (references, not copies) of the solver's local state between two steps."""
    s = {"solver/step": np.int64(solver.step), "solver/time": np.float64(solver.time),
         "solver/energy_acc": solver.energy_acc,
         "solver/energy_scale": np.float64(solver.energy_scale)}
    for label, w in solver.work.items():
        s[f"solver/work/{label}"] = np.float64(w)
    for k, st in enumerate(solver.plies):
        s[f"ply{k}/x"] = st.ply.x
    for prefix, obj, _ in _objects(solver):
        for name, val in _fields(obj):
            s[f"{prefix}/{name}"] = val
    c = solver.contact
    if c is not None:
        s["contact/step"] = np.int64(c.step)
        for i, tool in enumerate(c.tools):
            g = tool.geometry
            for name in ("_z_ref", "_translation"):
                if hasattr(g, name):
                    s[f"tool{i}/geometry/{name}"] = np.asarray(getattr(g, name), dtype=float)
            if hasattr(g, "center"):
                s[f"tool{i}/geometry/center"] = np.asarray(g.center, dtype=float)
        for i, pair in enumerate(c.pairs):
            for name in ("x_a_ref", "x_b_ref"):
                if getattr(pair, name) is None:
                    s[f"pair{i}/{name}_none"] = np.int64(1)
                else:
                    s[f"pair{i}/{name}"] = getattr(pair, name)
    return s


def _set(obj, name, val, resizable, where):
    old = getattr(obj, name, None)
    if isinstance(old, np.ndarray):
        if old.shape == val.shape:
            old[...] = val          # in place: other objects may hold views (f_bend, x_fn)
            return
        if not resizable:
            raise CheckpointError(f"checkpoint: {where} has shape {val.shape}, this run "
                                  f"{old.shape} (a different mesh or partition)")
        setattr(obj, name, np.array(val))
    elif old is None or isinstance(old, _NUMBER):
        if np.ndim(val) == 0:
            setattr(obj, name, type(old)(val) if isinstance(old, _NUMBER) else val.item())
        else:
            setattr(obj, name, np.array(val))
    else:
        raise CheckpointError(f"checkpoint: cannot restore {where} (a {type(old).__name__})")


def restore_state(solver, state: dict) -> None:
    """Put ``state`` (from :func:`collect_state` or a file) back into the solver."""
    state = dict(state)
    solver.step = int(state.pop("solver/step"))
    solver.time = float(state.pop("solver/time"))
    solver.energy_acc[:] = state.pop("solver/energy_acc")
    for label in solver.work:
        solver.work[label] = float(state.pop(f"solver/work/{label}"))
    solver.energy_scale = float(state.pop("solver/energy_scale"))
    for k, st in enumerate(solver.plies):
        st.ply.x[:] = state.pop(f"ply{k}/x")
    objs = {prefix: (obj, resizable) for prefix, obj, resizable in _objects(solver)}
    c = solver.contact
    if c is not None:
        c.step = int(state.pop("contact/step"))
        for i, tool in enumerate(c.tools):
            g = tool.geometry
            for name in ("_z_ref", "_translation", "center"):
                key = f"tool{i}/geometry/{name}"
                if key in state:
                    v = state.pop(key)
                    setattr(g, name, float(v) if name == "_z_ref" else
                            tuple(float(a) for a in v) if name == "center" else np.array(v))
        for i, pair in enumerate(c.pairs):
            for name in ("x_a_ref", "x_b_ref"):
                if state.pop(f"pair{i}/{name}_none", None) is not None:
                    setattr(pair, name, None)
        c.forget_halos()          # the parallel exchanges follow the restored Verlet lists
    for key, val in state.items():
        prefix, name = key.split("/", 1)
        if prefix not in objs:
            raise CheckpointError(f"checkpoint: {key} has no place in this run")
        obj, resizable = objs[prefix]
        _set(obj, name, np.asarray(val), resizable, key)
    missing = [f"{p}/{n}" for p, (o, _) in objs.items() for n, _ in _fields(o)
               if f"{p}/{n}" not in state]
    if missing:
        raise CheckpointError(f"checkpoint: no value for {', '.join(missing[:5])} "
                              f"(written by another version of fenicsx-drape?)")


def partition_fingerprint(solver) -> str:
    """Hash of this rank's reference coordinates and dof layout of every ply."""
    h = hashlib.sha256()
    for st in solver.plies:
        h.update(np.ascontiguousarray(st.ply.X).tobytes())
        h.update(np.ascontiguousarray(st.ply.cell_dofs).tobytes())
    return h.hexdigest()


def truncate_history(history, n: int):
    """The history with every per-sample list cut to its first ``n`` samples (a copy)."""
    if isinstance(history, dict):
        return {k: truncate_history(v, n) for k, v in history.items()}
    if isinstance(history, list):
        return list(history[:n])
    return history


# --- in-memory snapshot (last good state for a health breach) ------------------------------------

@dataclass
class Snapshot:
    """A copy of the state at the last history sample that passed the health checks; the
    buffers are allocated once and copied into afterwards."""

    arrays: dict = field(default_factory=dict)
    n_samples: int = 0
    n_frames: int = 0
    step: int = -1

    def take(self, solver, n_frames: int) -> None:
        old, self.arrays = self.arrays, {}
        for key, val in collect_state(solver).items():
            buf = old.get(key)
            if buf is not None and buf.ndim > 0 and buf.shape == np.shape(val):
                np.copyto(buf, val)
                self.arrays[key] = buf
            else:
                self.arrays[key] = np.array(val)
        self.n_samples = len(solver.history["time"])
        self.n_frames = n_frames
        self.step = solver.step


# --- the file ------------------------------------------------------------------------------------

@dataclass
class Checkpoint:
    """A checkpoint as read on one rank: its local state and frames, the shared data."""

    path: Path
    meta: dict
    history: dict
    state: dict
    frame_times: list
    frames: list                 # [frame][ply name][field] → local array


def write(path, comm, solver, scene_id: str, frames=(), frame_times=(), history=None,
          state=None, meta=None) -> Path:
    """Write a checkpoint of ``solver`` (or of ``state``/``history``: a snapshot) to ``path``
    (collective; rank 0 writes a temporary file and renames it, so an existing checkpoint is
    replaced only by a complete one)."""
    import h5py

    path = Path(path)
    state = collect_state(solver) if state is None else state
    history = solver.history if history is None else history
    local = {"state": state, "frames": list(frames), "partition": partition_fingerprint(solver)}
    gathered = comm.gather(local, root=0)
    err = None
    if comm.rank == 0:
        info = {"format": FORMAT, "version": VERSION, "scene_hash": scene_id,
                "ranks": comm.size, "step": int(state["solver/step"]),
                "time": float(state["solver/time"]), "time_step": float(solver.dt),
                "steps": int(solver.dt_info["steps"]), "dolfinx": compat.DOLFINX_VERSION,
                # a step lowered during the run (time_step.follow_stable_step): the scene's own
                # step, the pending velocity step of a change and the changes so far
                "initial_time_step": float(solver.dt_info["initial_time_step"]),
                "initial_steps": int(solver.dt_info["initial_steps"]),
                "velocity_time_step": float(solver.velocity_time_step),
                "time_step_changes": json.dumps(solver.dt_info["changes"], default=json_default),
                **(meta or {})}
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with h5py.File(tmp, "w") as f:
                f.attrs.update(info)
                f.create_dataset("history", data=json.dumps(history, default=json_default))
                fr = f.create_group("frames")
                fr.attrs["times"] = np.asarray(list(frame_times), dtype=float)
                for r, loc in enumerate(gathered):
                    g = f.create_group(f"rank_{r}")
                    g.attrs["partition"] = loc["partition"]
                    sg = g.create_group("state")
                    for key, val in loc["state"].items():
                        sg.create_dataset(key, data=np.asarray(val))
                    for j, frame in enumerate(loc["frames"]):
                        for ply, fields in frame.items():
                            for name, val in fields.items():
                                g.create_dataset(f"frames/{j}/{ply}/{name}", data=val)
            os.replace(tmp, path)
        except OSError as exc:
            err = f"cannot write checkpoint {path}: {exc}"
    err = comm.bcast(err, root=0)
    if err:
        raise CheckpointError(err)
    return path


def read(path, comm, solver, scene_id: str) -> Checkpoint:
    """Read a checkpoint for this run (collective) and check that it belongs to it: format,
    scene hash, rank count, time step and partition."""
    import h5py

    path = Path(path)
    payload, err = None, None
    if comm.rank == 0:
        try:
            with h5py.File(path, "r") as f:
                meta = {k: (v.item() if isinstance(v, np.generic) else v)
                        for k, v in f.attrs.items()}
                if meta.get("format") != FORMAT:
                    raise CheckpointError(f"{path} is not a fenicsx-drape checkpoint")
                if int(meta.get("version", 0)) != VERSION:
                    raise CheckpointError(
                        f"{path} is a checkpoint of format version {meta.get('version')}; this "
                        f"fenicsx-drape reads version {VERSION} only: rerun the scene")
                if meta.get("scene_hash") != scene_id:
                    raise CheckpointError(
                        f"{path} was written for another scene (or other --set values): a "
                        f"restart must run the same scene; only output.directory, "
                        f"output.checkpoint_every/_interval, solver.progress_interval and the "
                        f"health limits may change")
                if int(meta["ranks"]) != comm.size:
                    raise CheckpointError(
                        f"{path} was written on {meta['ranks']} rank(s), this run has "
                        f"{comm.size}: restart on {meta['ranks']} rank(s) (mpirun -n "
                        f"{meta['ranks']})")
                history = json.loads(f["history"][()])
                times = [float(t) for t in f["frames"].attrs["times"]]
                ranks = []
                for r in range(comm.size):
                    g = f[f"rank_{r}"]
                    state = {k: g["state"][k][()] for k in _walk(g["state"])}
                    frames = []
                    for j in range(len(times)):
                        fg = g.get(f"frames/{j}")
                        frames.append({} if fg is None else
                                      {ply: {n: fg[ply][n][()] for n in fg[ply]} for ply in fg})
                    ranks.append({"state": state, "frames": frames,
                                  "partition": g.attrs["partition"]})
                payload = [(meta, history, times, loc) for loc in ranks]
        except CheckpointError as exc:
            err = str(exc)
        except (OSError, KeyError) as exc:
            err = f"cannot read checkpoint {path}: {exc}"
    err = comm.bcast(err, root=0)
    if err:
        raise CheckpointError(err)
    meta, history, times, loc = comm.scatter(payload, root=0)
    bad = None
    if loc["partition"] != partition_fingerprint(solver):
        bad = f"rank {comm.rank}: the mesh or its partition differs from the checkpoint's"
    elif (abs(float(meta.get("initial_time_step", meta["time_step"])) - solver.dt) > 0.0
          or int(meta.get("initial_steps", meta["steps"])) != solver.dt_info["steps"]):
        bad = (f"time step {solver.dt:.6g} s ({solver.dt_info['steps']} steps) differs from the "
               f"checkpoint's {float(meta.get('initial_time_step', meta['time_step'])):.6g} s "
               f"({meta.get('initial_steps', meta['steps'])} steps)")
    bad = [b for b in comm.allgather(bad) if b]
    if bad:
        raise CheckpointError(f"{path}: cannot restart: {bad[0]}")
    return Checkpoint(path=path, meta=meta, history=history, state=loc["state"],
                      frame_times=times, frames=loc["frames"])


def _walk(group, prefix=""):
    """Dataset paths below an h5py group."""
    import h5py

    for name, item in group.items():
        if isinstance(item, h5py.Group):
            yield from _walk(item, f"{prefix}{name}/")
        else:
            yield f"{prefix}{name}"


# --- signals -------------------------------------------------------------------------------------

class SignalFlag:
    """SIGINT/SIGTERM set a flag that the step hook reads at the end of a step; a second
    signal of the same kind before that stops at once (KeyboardInterrupt)."""

    def __init__(self):
        self.signum = 0

    def handler(self, signum, frame):
        if self.signum:
            raise KeyboardInterrupt
        self.signum = signum


@contextmanager
def signals_to_flag(flag: SignalFlag):
    """Route SIGINT and SIGTERM to ``flag`` for the duration (main thread only; elsewhere,
    e.g. a run in a worker thread, nothing is installed)."""
    old = {}
    try:
        for s in (signal.SIGINT, signal.SIGTERM):
            old[s] = signal.signal(s, flag.handler)
    except ValueError:          # not the main thread
        pass
    try:
        yield flag
    finally:
        for s, h in old.items():
            signal.signal(s, h)


# --- the step hook -------------------------------------------------------------------------------

class StepHook:
    """Called by :meth:`ExplicitSolver.run` at the end of every step (``hook(solver,
    sampled)``): keeps the last good state at history samples, writes the periodic checkpoint
    every ``every`` steps and every ``interval`` seconds of wall time (rank 0's clock) and,
    after a signal or at step ``stop_at``, a checkpoint and :class:`RunInterrupted`."""

    def __init__(self, comm, solver, scene_id: str, path, every: int = 0, writer=None,
                 flag: SignalFlag | None = None, stop_at: int = 0, interval: float = 0.0,
                 log=None):
        self.comm, self.scene_id, self.path, self.every = comm, scene_id, Path(path), every
        self.stop_at, self.interval = stop_at, interval
        self.log = log or (lambda *a, **k: None)
        self._last = time.perf_counter()
        self.writer, self.flag = writer, flag or SignalFlag()
        self.dt_info = solver.dt_info        # its "steps" grow when the step is lowered
        self.snapshot = Snapshot()
        self._poll = np.zeros(2, dtype=np.int64)
        self._agreed = np.zeros(2, dtype=np.int64)
        self.written = []            # steps of the checkpoints written

    def start(self, solver) -> None:
        """The state the loop starts from is good (step 0 or the restart's)."""
        self.snapshot.take(solver, self._n_frames())

    def _n_frames(self) -> int:
        return len(self.writer.recorded) if self.writer is not None else 0

    def _frames(self, n=None):
        if self.writer is None:
            return [], []
        rec = self.writer.recorded[:n]
        return [t for t, _ in rec], [data for _, data in rec]

    def __call__(self, solver, sampled: bool) -> None:
        if sampled:
            self.snapshot.take(solver, self._n_frames())
        step = solver.step
        signum, due = self._agree(step)
        if due or (self.every and step % self.every == 0 and step < self.dt_info["steps"]):
            self.log(f"checkpoint: step {step} -> {self.save(solver)}", flush=True)
        if signum or step == self.stop_at:
            path = self.save(solver) if self.written[-1:] != [step] else self.path
            raise RunInterrupted(signum, path, step)

    def _agree(self, step: int) -> tuple:
        """(the signal received or 0, whether the wall-clock checkpoint is due), the same on
        every rank (in parallel polled every SIGNAL_POLL_STEPS steps, rank 0's clock decides);
        nothing after the last step (the run then finishes and writes its results)."""
        if step >= self.dt_info["steps"]:
            return 0, False
        due = self.interval > 0.0 and time.perf_counter() - self._last >= self.interval
        if self.comm.size == 1:
            return self.flag.signum, due
        if step % SIGNAL_POLL_STEPS:
            return 0, False
        self._poll[0] = self.flag.signum
        self._poll[1] = int(due) if self.comm.rank == 0 else 0
        self.comm.Allreduce(self._poll, self._agreed, op=MPI.MAX)
        return int(self._agreed[0]), bool(self._agreed[1])

    def save(self, solver, path=None) -> Path:
        times, frames = self._frames()
        p = write(path or self.path, self.comm, solver, self.scene_id, frames, times)
        self.written.append(solver.step)
        self._last = time.perf_counter()
        return p

    def save_last_good(self, solver, path) -> int:
        """Put the last good state back into the solver and write its checkpoint to ``path``;
        returns its step."""
        snap = self.snapshot
        restore_state(solver, snap.arrays)
        solver.history = truncate_history(solver.history, snap.n_samples)
        times, frames = self._frames(snap.n_frames)
        write(path, self.comm, solver, self.scene_id, frames, times,
              meta={"last_good": True})
        return snap.step
