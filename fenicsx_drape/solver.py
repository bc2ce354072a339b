r"""The explicit central-difference loop (shared/DESIGN.md §6).

With lumped mass m, internal force f_int(xₙ) from the fibre-frame law, external force f_ext
(gravity) and mass-proportional damping c,

    m (v_{n+½} − v_{n−½}) / Δt = f_ext − f_int(xₙ) − c m (v_{n+½} + v_{n−½}) / 2,
    x_{n+1} = xₙ + Δt v_{n+½}.

Clamped nodes follow their prescribed positions x̂(t): x_{n+1} = x̂(t_{n+1}),
v_{n+½} = (x_{n+1} − xₙ)/Δt, and their reaction is R = m (v_{n+½} − v_{n−½})/Δt + f_int − f_ext.

Energies use the force at tₙ times the displacement over [t_{n−½}, t_{n+½}],
Δₙ = ½Δt (v_{n−½} + v_{n+½}), and the kinetic energy at half steps K = ½ m v_{n+½}², for which
the discrete balance W_ext = W_int + K + W_damping holds to round-off:

    W_int += f_int·Δₙ,  W_ext += (f_ext + R)·Δₙ,  W_damping += c m ½(v_{n−½} + v_{n+½})·Δₙ.

The loop keeps all state in arrays (positions, velocities, the law's frame components), so it
can be checkpointed, and calls outputs only at frames.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np
from mpi4py import MPI

from . import compat
from .kernels import membrane_forces, shell_forces, work_increment
from .material import STATE_SIZE, STATE_SIZE_BENDING
from .shell import (PlyDiscretisation, UFLBending, UFLMembrane, bending_stable_time_step,
                    stable_time_step)


class SolverError(RuntimeError):
    """The run cannot go on (unstable step, divergence): the message says why."""


# --- clamps ------------------------------------------------------------------------------------

def ramp_value(kind: str, t: float, T: float) -> float:
    """s(t) in [0, 1]: smooth step τ³(10 − 15τ + 6τ²) (zero velocity and acceleration at both
    ends), linear τ, or 1 ('none'), with τ = t/T clipped to [0, 1]."""
    if kind == "none":
        return 1.0
    tau = min(max(t / T, 0.0), 1.0)
    if kind == "linear":
        return tau
    return tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2)


def rotation_matrix(axis, angle_rad: float) -> np.ndarray:
    """Rodrigues' rotation Q = I + sin φ K + (1 − cos φ) K² about the unit ``axis``."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * (K @ K)


def affine_at(A: np.ndarray, s: float, path: str) -> np.ndarray:
    """The in-plane map after a fraction s of the ramp (3x3, z untouched).

    'linear': I + s(A − I), i.e. displacements interpolated linearly. 'pinned_frame': each
    column a_j = A e_j turns from e_j to its final direction at a length ramped linearly from 1
    to |a_j|, so the sides of a pin-jointed frame (|a_j| = 1) keep their length all the way
    (picture frame: the yarns are never compressed on the way).
    """
    if path == "linear":
        return np.eye(3) + s * (A - np.eye(3))
    M = np.eye(3)
    for j in range(2):
        phi0 = 0.0 if j == 0 else 0.5 * math.pi
        phi1 = math.atan2(A[1, j], A[0, j])
        phi1 += 2 * math.pi * round((phi0 - phi1) / (2 * math.pi))
        length = 1.0 + s * (math.hypot(A[0, j], A[1, j]) - 1.0)
        phi = phi0 + s * (phi1 - phi0)
        M[0, j], M[1, j] = length * math.cos(phi), length * math.sin(phi)
    return M


@dataclass
class Clamp:
    """A node set of one ply with a prescribed motion (see :class:`scene.ClampSpec`)."""

    name: str
    ply: int                      # index into the solver's plies
    nodes: np.ndarray             # local node indices (owned and ghost)
    owned: np.ndarray             # mask of ``nodes`` owned by this rank
    X: np.ndarray                 # (n, 3) reference positions of the nodes
    center: np.ndarray            # (3,)
    A: np.ndarray                 # (3, 3) in-plane affine map embedded in 3D
    displacement: np.ndarray      # (3,)
    rotation_axis: np.ndarray
    rotation_angle: float         # rad
    ramp: str
    ramp_time: float
    affine_path: str = "linear"
    facets: np.ndarray | None = None   # local boundary facets whose nodes are all clamped
    slope: bool = True                 # bending plies: prescribe the edge tangent (normal n̂(t))
    entries: np.ndarray = field(init=False)

    def __post_init__(self):
        self.entries = (3 * self.nodes[:, None] + np.arange(3)[None, :]).ravel()

    def positions(self, t: float) -> np.ndarray:
        """x̂(t) = c + Q(sθ)(I + s(A − I))(X − c) + s u, shape (n, 3)."""
        s = ramp_value(self.ramp, t, self.ramp_time)
        M = affine_at(self.A, s, self.affine_path)
        if self.rotation_angle:
            M = rotation_matrix(self.rotation_axis, s * self.rotation_angle) @ M
        return self.center + (self.X - self.center) @ M.T + s * self.displacement

    def normal(self, t: float) -> np.ndarray:
        """Prescribed unit normal n̂(t) of a clamped edge: the clamp's rotation applied to e_z
        (the in-plane affine part keeps the plane, det A > 0 keeps its orientation)."""
        e_z = np.array([0.0, 0.0, 1.0])
        if not self.rotation_angle:
            return e_z
        s = ramp_value(self.ramp, t, self.ramp_time)
        return rotation_matrix(self.rotation_axis, s * self.rotation_angle) @ e_z

    def translation(self, t: float) -> list:
        """The translation part s(t)·u of the prescribed motion (force–displacement curves)."""
        return (ramp_value(self.ramp, t, self.ramp_time) * self.displacement).tolist()


@dataclass
class EdgeMoment:
    """A moment per unit reference length m(t) = s(t)·m on boundary edges of a ply (a follower
    moment about the edge tangent; positive rolls the edge towards the ply's +normal side;
    see :func:`shell.edge_rotation_variation`)."""

    name: str
    ply: int
    facets: np.ndarray
    moment: float                 # N·mm/mm
    ramp: str
    ramp_time: float

    def value(self, t: float) -> float:
        return ramp_value(self.ramp, t, self.ramp_time) * self.moment


# --- energy bookkeeping (fused, no allocation) --------------------------------------------------

@numba.njit(cache=True, error_model="numpy")
def accumulate_energy(f_int, f_ext, mass, v_old, v_new, clamped, damping, dt, n3, acc):
    """Add this step's increments to acc = [W_int, W_ext, W_damping] (owned entries)."""
    w_int = 0.0
    w_ext = 0.0
    w_damp = 0.0
    for i in range(n3):
        d = 0.5 * dt * (v_old[i] + v_new[i])
        w_int += f_int[i] * d
        if clamped[i]:
            w_ext += (mass[i] * (v_new[i] - v_old[i]) / dt + f_int[i]) * d
        else:
            w_ext += f_ext[i] * d
            w_damp += damping * mass[i] * 0.5 * (v_old[i] + v_new[i]) * d
    acc[0] += w_int
    acc[1] += w_ext
    acc[2] += w_damp


@numba.njit(cache=True, error_model="numpy")
def central_difference_step(x, v, v_old, f_int, f_ext, inv_mass, dt, damping, n3):
    """v_old ← v; advance v and x of the owned entries by one damped central-difference step."""
    a = 1.0 - 0.5 * damping * dt
    b = 1.0 / (1.0 + 0.5 * damping * dt)
    for i in range(n3):
        v_old[i] = v[i]
        v[i] = (a * v[i] + dt * inv_mass[i] * (f_ext[i] - f_int[i])) * b
        x[i] += dt * v[i]


# --- per-ply state ---------------------------------------------------------------------------

class PlyState:
    """Velocities, forces and the law's state of one ply (everything a checkpoint needs)."""

    def __init__(self, ply: PlyDiscretisation, gravity, assembly: str, clamp_edges=(),
                 moment_edges=(), bending_penalty=8.0):
        self.ply = ply
        n = ply.x.size
        self.n3 = 3 * ply.n_owned
        self.v = np.zeros(n)
        self.v_old = np.zeros(n)
        self.f_int = np.zeros(n)
        self.inv_mass = 1.0 / ply.mass
        g = np.zeros(3) if gravity is None else np.asarray(gravity, dtype=float)
        # gravity acts on the physical mass, not the scaled one
        self.f_ext = (ply.mass.reshape(-1, 3) / ply.mass_scaling * g).ravel()
        self.f_gravity = self.f_ext.copy()
        self.clamped = np.zeros(n, dtype=np.bool_)
        npts = ply.n_points
        self.F_prev = np.zeros((npts, 3, 2))
        self.F_prev[:, 0, 0] = 1.0
        self.F_prev[:, 1, 1] = 1.0
        self.S = np.zeros((npts, 3))
        self.gamma = np.zeros(npts)
        self.ufl = UFLMembrane(ply) if assembly == "ufl" else None
        self.params = ply.law.params          # packed once: no allocation in the step
        self.c12_data = ply.law.c12_data
        # bending (DESIGN §4b): only for plies with D11, D22 or D12 > 0; otherwise nothing of it
        # exists and the membrane-only kernel runs unchanged
        self.bending = ply.has_bending
        self.bend = None
        if self.bending:
            self.state = np.zeros((npts, STATE_SIZE_BENDING))
            self.kappa = np.zeros((npts, 3))   # κ at the last update (flat reference: 0)
            self.M = np.zeros((npts, 3))
            self.dparams = ply.law.bending_params
            self.bend = UFLBending(ply, clamp_edges, moment_edges, alpha=bending_penalty)
            self.f_bend = self.bend.f_b.x.array
        else:
            self.state = np.zeros((npts, STATE_SIZE))
        self.has_edge_loads = bool(moment_edges)

    def internal_force(self) -> None:
        """f_int(xₙ): the law over [tₙ₋₁, tₙ] at every point, then the virtual work."""
        p = self.ply
        f = p.f_fn.x.array
        f[:] = 0.0
        if self.bending:
            shell_forces(p.x, p.cell_dofs, p.dNdX, p.d2NdX2, p.wdet, p.a1, p.a2, self.F_prev,
                         self.kappa, self.state, self.params, self.c12_data, self.dparams,
                         self.S, self.M, self.gamma, f)
        else:
            membrane_forces(p.x, p.cell_dofs, p.dNdX, p.wdet, p.a1, p.a2, self.F_prev, self.state,
                            self.params, self.c12_data, self.S, self.gamma, f)
        if self.ufl is not None:
            self.ufl.set_stress(self.S)
            self.ufl.force(self.f_int)
        else:
            compat.scatter_reverse_add(p.f_fn)
            self.f_int[:] = f
        if self.bending:
            self.bend.set_moments(self.M)
            self.f_int += self.bend.force()

    def external_force(self, moments) -> None:
        """f_ext(xₙ, tₙ) = gravity + edge moments (``moments``: the values m(tₙ), one per load)."""
        for c, m in zip(self.bend.moment, moments):
            c.value = m
        np.add(self.f_gravity, self.bend.moment_force(), out=self.f_ext)


# --- the solver ------------------------------------------------------------------------------

@dataclass
class RunResult:
    steps: int
    time_step: float
    wall_time: float
    energies: dict
    reactions: dict
    probes: dict
    history: dict
    performance: dict
    time_step_info: dict


class ExplicitSolver:
    """Central differences over all plies with clamps, gravity and damping.

    ``probes`` are callables ``probe(solver) -> dict`` evaluated at history samples;
    ``frame_writer(solver, t)`` is called at output frames (rank-collective).
    """

    def __init__(self, comm, plies, clamps, gravity, solver_spec, probes=None, n_frames=0,
                 log=print, edge_moments=()):
        self.comm = comm
        self.n_frames = n_frames
        self.kernel_time = 0.0
        self.edge_moments = list(edge_moments)
        # bending plies: clamped edges with a prescribed normal, edge-moment loads
        self._slope_clamps = {k: [c for c in clamps if c.ply == k and c.slope
                                  and c.facets is not None and p.has_bending]
                              for k, p in enumerate(plies)}
        self._moments = {k: [m for m in self.edge_moments if m.ply == k]
                         for k in range(len(plies))}
        for m in self.edge_moments:
            if not plies[m.ply].has_bending:
                raise SolverError(f"edge moment '{m.name}': ply '{plies[m.ply].name}' has no "
                                  f"bending stiffness (D11 = D22 = D12 = 0)")
        alpha = getattr(solver_spec, "bending_penalty", 8.0)
        self.plies = [PlyState(p, gravity, solver_spec.assembly,
                               clamp_edges=[c.facets for c in self._slope_clamps[k]],
                               moment_edges=[m.facets for m in self._moments[k]],
                               bending_penalty=alpha)
                      for k, p in enumerate(plies)]
        self.bending_alpha = alpha
        self.bending_work = 0.0
        self.clamps = clamps
        self.spec = solver_spec
        self.probes = probes or {}
        self.log = log if comm.rank == 0 else (lambda *a, **k: None)
        for c in clamps:
            st = self.plies[c.ply]
            st.clamped[c.entries] = True
        self.energy_acc = np.zeros(3)
        self.time = 0.0
        self.step = 0
        self.dt_info = self._time_step()
        self.dt = self.dt_info["time_step"]

    # time step ------------------------------------------------------------------------------
    def _time_step(self) -> dict:
        """Stable step = min over plies of the membrane (element eigenvalues) and, for bending
        plies, the bending estimate (shell.bending_stable_time_step); says which one limits."""
        infos = [stable_time_step(s.ply, self.comm) for s in self.plies]
        binfo = [bending_stable_time_step(s.ply, self.comm, self.bending_alpha) if s.bending
                 else None for s in self.plies]
        cands = []
        for k, st in enumerate(self.plies):
            cands.append((infos[k]["critical"], f"membrane (ply '{st.ply.name}')", k))
            if binfo[k] is not None:
                cands.append((binfo[k]["critical"], f"bending (ply '{st.ply.name}')", k))
        crit, limited_by, k = min(cands, key=lambda c: c[0])
        safety = self.spec.time_step_safety
        if self.spec.time_step > 0.0:
            if self.spec.time_step > crit:
                raise SolverError(
                    f"solver.time_step = {self.spec.time_step:.4g} s is above the stable step "
                    f"{crit:.4g} s ({limited_by}); use time_step = 0 "
                    f"for the automatic step {safety * crit:.4g} s")
            dt = self.spec.time_step
        else:
            dt = safety * crit
        n_steps = max(1, int(math.ceil(self.spec.end_time / dt - 1e-9)))
        m_crit = min(i["critical"] for i in infos)
        b_crit = [b["critical"] for b in binfo if b is not None]
        return {"time_step": self.spec.end_time / n_steps, "steps": n_steps, "critical": crit,
                "limited_by": limited_by, "membrane_critical": m_crit,
                "bending_critical": min(b_crit) if b_crit else None,
                "wave_speed_estimate": infos[k]["wave_speed_estimate"],
                "min_altitude": infos[k]["min_altitude"], "safety": safety}

    def _set_loads(self, t: float) -> None:
        """Time-dependent data of the bending forms at t: clamp normals n̂(t), edge moments."""
        for k, st in enumerate(self.plies):
            if not st.bending:
                continue
            for c, nh in zip(self._slope_clamps[k], st.bend.n_hat):
                nh.value[:] = c.normal(t)

    def _external(self, t: float) -> None:
        for k, st in enumerate(self.plies):
            if st.has_edge_loads:
                st.external_force([m.value(t) for m in self._moments[k]])

    # one step -------------------------------------------------------------------------------
    def advance(self) -> None:
        """tₙ → tₙ₊₁ for every ply (forces at tₙ are already in ``f_int``)."""
        dt = self.dt
        t_new = self.time + dt
        for st in self.plies:
            p = st.ply
            x = p.x
            central_difference_step(x, st.v, st.v_old, st.f_int, st.f_ext, st.inv_mass, dt,
                                    self.spec.damping, st.n3)
        for c in self.clamps:
            st = self.plies[c.ply]
            x = st.ply.x
            x_new = c.positions(t_new).ravel()
            st.v[c.entries] = (x_new - (x[c.entries] - dt * st.v[c.entries])) / dt
            x[c.entries] = x_new
        for st in self.plies:
            accumulate_energy(st.f_int, st.f_ext, st.ply.mass, st.v_old, st.v, st.clamped,
                              self.spec.damping, dt, st.n3, self.energy_acc)
            if st.bending:
                self.bending_work += work_increment(st.f_bend, st.v_old, st.v, dt, st.n3)
        tk = time.perf_counter()
        self._set_loads(t_new)
        for st in self.plies:
            compat.scatter_forward(st.ply.x_fn)
            st.internal_force()
        self._external(t_new)
        self.kernel_time += time.perf_counter() - tk
        self.time = t_new
        self.step += 1

    # sampled quantities ---------------------------------------------------------------------
    def reactions(self) -> dict:
        """Σ over each clamp's owned nodes of R = m (v_{n+½} − v_{n−½})/Δt + f_int − f_ext, at
        the last completed step (uses the forces of that step)."""
        out = {}
        for c in self.clamps:
            st = self.plies[c.ply]
            e = c.entries.reshape(-1, 3)[c.owned].ravel()
            R = (st.ply.mass[e] * (st.v[e] - st.v_old[e]) / self.dt
                 + self._f_int_sample[c.ply][e] - st.f_ext[e])
            out[c.name] = R.reshape(-1, 3).sum(axis=0)
        names = list(out)
        total = self.comm.allreduce(np.array([out[n] for n in names]).reshape(-1, 3) if names
                                    else np.zeros((0, 3)), op=MPI.SUM)
        return {n: total[i].tolist() for i, n in enumerate(names)}

    def energies(self) -> dict:
        k = sum(0.5 * float(np.dot(st.ply.mass[:st.n3], st.v[:st.n3] ** 2)) for st in self.plies)
        w_int, w_ext, w_damp = self.comm.allreduce(self.energy_acc, op=MPI.SUM)
        k = self.comm.allreduce(k, op=MPI.SUM)
        scale = max(abs(w_ext), abs(w_int) + k + abs(w_damp), 1e-300)
        out = {"external": w_ext, "internal": w_int, "kinetic": k, "damping": w_damp,
               "friction": 0.0, "balance_error": (w_ext - w_int - k - w_damp) / scale}
        if any(st.bending for st in self.plies):
            # the internal work split by the force that did it (hypoelastic: work, not ½M:κ)
            w_b = self.comm.allreduce(self.bending_work, op=MPI.SUM)
            out["bending"] = w_b
            out["membrane"] = w_int - w_b
        return out

    def check_health(self) -> None:
        bad = 0
        for st in self.plies:
            x = st.ply.x[:st.n3]
            if not np.all(np.isfinite(x)) or not np.all(np.isfinite(st.S)):
                bad = 1
            if st.bending and not np.all(np.isfinite(st.M)):
                bad = 1
        if self.comm.allreduce(bad, op=MPI.MAX):
            raise SolverError(f"the run diverged at step {self.step} (t = {self.time:.6g} s): "
                              f"non-finite positions or stresses; reduce solver.time_step_safety "
                              f"or check the scene")

    # the loop ---------------------------------------------------------------------------------
    def run(self, frame_writer=None) -> RunResult:
        n_steps = self.dt_info["steps"]
        frames = set()
        if frame_writer is not None and self.n_frames > 0:
            frames = {round(k * n_steps / self.n_frames) for k in range(self.n_frames + 1)}
        every = max(1, n_steps // max(1, self.spec.history_points))
        history = {"time": [], "reactions": {c.name: [] for c in self.clamps},
                   "clamp_displacement": {c.name: [] for c in self.clamps},
                   "probes": {name: [] for name in self.probes}, "energies": []}
        output_time = 0.0
        self.kernel_time = 0.0
        t0 = time.perf_counter()
        last_log = t0
        self.log(f"time step {self.dt:.4g} s ({n_steps} steps to {self.spec.end_time:g} s; "
                 f"critical {self.dt_info['critical']:.4g} s, limited by {self.dt_info['limited_by']}; "
                 f"wave-speed estimate {self.dt_info['wave_speed_estimate']:.4g} s)")
        if self.dt_info.get("bending_critical") is not None:
            self.log(f"stable steps: membrane {self.dt_info['membrane_critical']:.4g} s, "
                     f"bending {self.dt_info['bending_critical']:.4g} s "
                     f"-> limited by {self.dt_info['limited_by']}")
        self._set_loads(self.time)
        for st in self.plies:
            st.internal_force()
        self._external(self.time)
        # f_int at the start of a sampled step, for its reactions
        self._f_int_sample = [np.zeros_like(st.f_int) for st in self.plies]

        def write_frame():
            nonlocal output_time
            t_out = time.perf_counter()
            frame_writer(self, self.time)
            output_time += time.perf_counter() - t_out

        if 0 in frames:
            write_frame()
        while self.step < n_steps:
            sampled = (self.step + 1) % every == 0 or self.step + 1 == n_steps
            if sampled:
                for k, st in enumerate(self.plies):
                    self._f_int_sample[k][:] = st.f_int
            self.advance()
            if sampled:
                self.check_health()
                history["time"].append(self.time)
                for name, r in self.reactions().items():
                    history["reactions"][name].append(r)
                for c in self.clamps:
                    history["clamp_displacement"][c.name].append(c.translation(self.time))
                for name, probe in self.probes.items():
                    history["probes"][name].append(probe(self))
                history["energies"].append(self.energies())
            if self.step in frames:
                write_frame()
            if self.spec.progress_interval and self.step % 64 == 0:
                now = time.perf_counter()
                if now - last_log > self.spec.progress_interval:
                    last_log = now
                    self._progress(now - t0, n_steps, history)
        wall = time.perf_counter() - t0
        n_cells = self.comm.allreduce(sum(st.ply.cell_dofs.shape[0] for st in self.plies), op=MPI.SUM)
        per = 1e9 * self.comm.size / max(n_steps * n_cells, 1)   # ns per element-step per core
        final = history["energies"][-1] if history["energies"] else self.energies()
        perf = {"elements": int(n_cells), "ns_per_element_step": per * wall,
                "breakdown_ns": {"kernel_and_assembly": per * self.kernel_time,
                                 "update": per * (wall - self.kernel_time - output_time),
                                 "output": per * output_time,
                                 "contact_search": 0.0, "contact": 0.0}}
        return RunResult(steps=n_steps, time_step=self.dt, wall_time=wall, energies=final,
                         reactions={n: v[-1] for n, v in history["reactions"].items() if v},
                         probes={n: v[-1] for n, v in history["probes"].items() if v},
                         history=history, performance=perf, time_step_info=self.dt_info)

    def _progress(self, elapsed, n_steps, history) -> None:
        e = history["energies"][-1] if history["energies"] else self.energies()
        frac = self.step / n_steps
        eta = elapsed * (1 - frac) / max(frac, 1e-12)
        ratio = 100 * e["kinetic"] / e["internal"] if e["internal"] > 0 else float("nan")
        self.log(f"step {self.step}/{n_steps}  t = {self.time:.5g} s  {100 * frac:.0f} %  "
                 f"ETA {eta:.0f} s  K/U = {ratio:.2f} %", flush=True)
