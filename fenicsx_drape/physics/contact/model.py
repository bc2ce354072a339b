r"""Contact as a force term of all plies (:mod:`fenicsx_drape.physics.term`, "terms of several
plies"): rigid tools moved to t_{n+1} (its time update) and the contact forces of every
tool–ply and neighbouring ply–ply pair at (x_{n+1}, v_{n+½}) into each ply's f_c (its pass), in
parallel too (the kernels: :mod:`fenicsx_drape.physics.contact.tool_contact`,
:mod:`fenicsx_drape.physics.contact.ply_contact`; the tools and their motion:
:mod:`fenicsx_drape.tools`).

Its place in the energy balance (docs/method.md §7): the tools' work W_tool on the plies is
supplied, the friction and the springs' damping dissipated, the penalty and stick springs'
energy E_c stored, so that

    W_ext (loads, clamps) + W_tool = W_int + K + W_damping + D_friction + D_c + E_c;

its work on the plies, W_c = Σ f_c·Δₙ, is reported. Its bound on the step: the springs add
at most α_sum m/Δt² to a node's stiffness, which keeps the step stable while Δt/Δt_crit of the
plies stays below √(1 − α_sum/4) (:meth:`ContactModel.step_limit`, contact.penalty).

``[contact] method = "kinematic"`` (contact.kinematic): no springs; the contact is a
projection of the step's end (:meth:`ContactModel.project`, run by the integrator after the
predictor, the tools already at t_{n+1}; the tools and the ply pairs swept in turn), its
impulses the force f_k of the step in f_c, no bound on the step; the tools' work, friction and
the normal impulses' dissipation (reported as ``contact_damping``) close the balance, nothing
is stored. Ply–ply kinematic contact runs on one process only.
"""

from __future__ import annotations

import math
import time

import numpy as np
from mpi4py import MPI

from fenicsx_drape.errors import SolverError
from fenicsx_drape.halo import build_exchange, halo_exchange
from fenicsx_drape.physics.contact.kinematic import (KINEMATIC, SWEEP_TOLERANCE,
                                                     apply_load, impulse_work,
                                                     kinematic_ply_contact,
                                                     kinematic_tool_contact,
                                                     kinematic_tool_contact_accumulated,
                                                     load_friction,
                                                     residual_penetration, resting_distance,
                                                     touching_weights, transmit_load)
from fenicsx_drape.physics.contact.gathered import (GatheredPlies, canonical_order,
                                                    local_side)
from fenicsx_drape.physics.contact.law import ACC_DAMPING, ACC_FRICTION

#: the nodes a resting (force-driven, kinematic) tool presses: those within this fraction of the
#: ply thickness of its offset surface
RESTING_BAND = 1e-3
from fenicsx_drape.physics.contact.penalty import penalty_bound
from fenicsx_drape.physics.contact.ply_contact import (max_displacement, neighbour_pairs,
                                                       surface_triangles)
from fenicsx_drape.physics.contact.tool_contact import ToolContact
from fenicsx_drape.physics.term import CONTACT, DISSIPATED, REPORTED, STORED, SUPPLIED, Term


class ContactModel(Term):
    """Tool–ply contact for every (tool, ply) and ply–ply contact between neighbouring plies.

    Forces are evaluated at x_{n+1} with v_{n+½} (``evaluate``) into ``f_c`` of each ply and
    enter the next velocity update like f_ext. Only owned nodes are contact nodes; forces on
    ghost nodes of the master ply of a pair are reverse-scattered.

    Ply–ply in parallel (``parallel_pairs``): the pairs work on arrays in global node numbers
    (``glob``, one per ply), of which a rank fills per step only what its contact evaluation
    reads: its owned nodes (slaves and owned master nodes, copied once per ply and step) and,
    per pair, the master nodes of its Verlet list owned by another rank (``halos``,
    halo.NodeExchange: x, v from the owners, the forces on them sent back and summed there;
    the pairs' exchanges go as one message each way, halo.halo_exchange).
    The rebuild decision is collective (the largest motion of any node, the maximum over the
    ranks, so all ranks build together, at the steps one rank would; the same message sums the
    holder's reaction for the next step, ``_global_rebuild``); a build allgathers the master ply's
    positions (the search needs all its triangles) and makes the pair's exchange anew.

    ``dt``: the step the penalty springs are sized for (k = α m/Δt², kept when the step
    changes, :meth:`set_time_step`). A force-driven holder without a mass of its own gets the
    total (scaled) ply mass: every ply node under it adds at most k = α m/Δt², so with m_h the
    plies' mass ω_h² Δt² ≤ α_tool ≪ 4 and the step is not lowered.
    """

    name = "contact"
    adds_to = CONTACT

    def __init__(self, comm, plies, tools, spec, tool_friction, safety, thickness, dt):
        self.comm = comm
        self.plies = plies               # PlyState list
        self.tools = tools
        self.spec = spec
        bound = penalty_bound(safety)
        # the most springs one node carries (contact.penalty): one ply, die and holder at once
        # (2 α_tool); a stack, one tool plus slave and master of the pairs (α_tool + 4 α_ply)
        ply_pairs = spec.ply_contact and len(plies) > 1
        need = spec.alpha_tool + 4 * spec.alpha_ply if ply_pairs else 2 * spec.alpha_tool
        self.kinematic = getattr(spec, "method", "penalty") == KINEMATIC
        if self.kinematic:
            need = 0.0                   # no springs: nothing to bound
        if need > bound:
            raise SolverError(f"contact penalties (α_tool + 4 α_ply with ply-ply contact, 2 α_tool "
                              f"without) = {need:.3g} exceed "
                              f"4(1 − s²) = {bound:.3g} at solver.time_step_safety = {safety}: "
                              f"they would lower the stable step; reduce [contact] alpha_tool / "
                              f"alpha_ply or the safety")
        self.alpha_sum = need
        for st in plies:
            p = st.ply
            n = p.x.size // 3
            st.f_c = np.zeros(p.x.size)
            st.f_tot = np.zeros(p.x.size)
            st.pressure = np.zeros(n)
            st.area = p.mass[0::3] / (p.areal_density * p.mass_scaling)
            st.contact_work = 0.0
            st.has_clamps = bool(st.clamped.any())
        self.tool_pairs = []             # (tool, ply index, ToolContact)
        self._pair_tool = []             # the index in ``tools`` of each tool pair's tool
        for j, tool in enumerate(tools):
            for k, st in enumerate(plies):
                self._pair_tool.append(j)
                h = thickness[k]
                mu = tool_friction if tool.friction is None else tool.friction
                self.tool_pairs.append((tool, k, ToolContact(
                    st.ply.x.size // 3, mu, 0.5 * h, spec.alpha_tool, spec.alpha_tool,
                    spec.damping_ratio)))
                if self.kinematic:      # the tool's velocity over the last step (its work)
                    self.tool_pairs[-1][2].tool_velocity_old = np.zeros(3)
        self.pairs = []
        self.parallel_pairs = comm.size > 1
        # kinematic on several ranks: every rank projects the whole of every pair on the
        # plies' gathered arrays (contact.gathered)
        self.gathered = None
        self._local_sides = None         # one process: the plies' own arrays (_sides)
        if spec.ply_contact and len(plies) > 1:
            z = [st.ply.X[2] for st in plies]
            thick = list(thickness)
            if not self.parallel_pairs:
                slaves = [np.arange(st.ply.n_owned) for st in plies]
                if self.kinematic:      # swept in an order of the geometry (contact.gathered)
                    slaves = [canonical_order(st.ply.X.reshape(-1, 3)[:st.ply.n_owned])
                              for st in plies]
                tris = [surface_triangles(st.ply.cell_dofs) for st in plies]
            else:
                self._setup_global(plies)
                slaves = [g["owned_global"] for g in self.glob]
                if self.kinematic:
                    slaves = [canonical_order(g["X"]) for g in self.glob]
                    self.gathered = GatheredPlies(comm, plies, self.glob)
                tris = [g["triangles"] for g in self.glob]
            self.pairs = neighbour_pairs(z, thick, slaves, tris, mu=spec.ply_friction,
                                         skin=spec.skin, alpha_n=spec.alpha_ply,
                                         alpha_t=spec.alpha_ply, side=1.0,
                                         damping_ratio=spec.damping_ratio)
        self.halos = [None] * len(self.pairs)
        self._halo_motion = self._halo_forces = None    # all pairs' halos, made with them
        # kinematic: the friction and normal parts of a step's impulses per node, per tool pair
        # (with Σ f·v̄_T Δt) and per ply pair (slave and master side): zero between steps
        n3 = [st.ply.x.size for st in plies]
        self._impulses_tool = [(np.zeros(n3[k]), np.zeros(n3[k]), np.zeros(2))
                               for _, k, _ in self.tool_pairs] if self.kinematic else []
        n3_pairs = n3 if self.gathered is None else [s.x.size for s in self.gathered.sides]
        self._impulses_pair = [tuple(np.zeros(n3_pairs[k]) for k in (p.a, p.a, p.b, p.b))
                               for p in self.pairs] if self.kinematic else []
        # tool–ply Verlet lists, per ply: (positions at the build, {tool pair: (nodes, tool
        # position at the build)}); None: build at the next evaluation
        self.tool_lists = [None] * len(plies)
        # (contact step, {tool index: Σ_ranks f_z}) from the pairs' collective (_global_rebuild)
        self._summed_reaction = (-1, {})
        self._force_driven = [j for j, tool in enumerate(tools) if tool.motion == "force"]
        # kinematic: a force-driven tool rests on the plies (_place_resting_tools), its force a
        # load on the nodes it rests on (per tool pair, 3N: checkpointed with the pair)
        self._resting_pairs = {i for i, j in enumerate(self._pair_tool)
                               if self.kinematic and j in self._force_driven}
        for i in self._resting_pairs:
            tc = self.tool_pairs[i][2]
            tc.resting_load = np.zeros(3 * tc.n_nodes)      # on the nodes it rests on
        # the force of the resting tools' impulses on the plies in the last projection (the
        # reaction of their own motion, _place_resting_tools)
        self._push = {j: np.zeros(3) for j in self._force_driven}
        # per ply: the nodes in contact below at the last projection (1), for the resting loads
        self.supported = [np.zeros(st.ply.x.size // 3, dtype=np.uint8) for st in plies]
        self._scratch = [np.zeros(st.ply.x.size // 3, dtype=np.uint8) for st in plies]
        self._projected = False          # before the first projection: _initial_support
        # per ply: the force the resting tools' loads press each node with (this step's) and
        # zeros (the sweeps after the first)
        self._pressed = [np.zeros(st.ply.x.size // 3) for st in plies]
        self._unpressed = [np.zeros(st.ply.x.size // 3) for st in plies]
        self.time = 0.0
        # kinematic: projections, sweeps in all, the most sweeps of one, projections that
        # stopped at [contact] max_sweeps (since this process started: not checkpointed)
        self.sweep_counts = [0, 0, 0, 0]
        self._owned_nodes = [np.arange(st.ply.n_owned, dtype=np.int64) for st in plies]
        self.search_time = 0.0
        self.contact_time = 0.0
        self.step = 0
        self.dt = dt
        self.penalty_time_step = dt
        m_plies = comm.allreduce(sum(float(st.ply.mass[:st.n3:3].sum()) for st in plies),
                                 op=MPI.SUM)
        for tool in self.tools:
            if tool.motion == "force" and tool.mass <= 0.0:
                tool.mass = m_plies

    # parallel ply–ply: global arrays ------------------------------------------------------------
    def _setup_global(self, plies):
        self.glob = []
        for st in plies:
            p = st.ply
            imap = p.V.dofmap.index_map
            n_local = p.x.size // 3
            l2g = np.asarray(imap.local_to_global(np.arange(n_local, dtype=np.int32)),
                             dtype=np.int64)
            n_glob = int(imap.size_global)
            tris = l2g[surface_triangles(p.cell_dofs)]
            tris = np.concatenate(self.comm.allgather(tris)).reshape(-1, 3)
            owned = l2g[:p.n_owned]
            all_owned = self.comm.allgather(owned)
            order = np.concatenate(all_owned)
            mass = np.zeros(3 * n_glob)
            e3 = (3 * order[:, None] + np.arange(3)).ravel()
            mass[e3] = np.concatenate(self.comm.allgather(p.mass[:3 * p.n_owned]))
            area = np.zeros(n_glob)
            area[order] = np.concatenate(self.comm.allgather(st.area[:p.n_owned]))
            X = np.zeros((n_glob, 3))
            X[order] = np.concatenate(self.comm.allgather(p.X.reshape(-1, 3)[:p.n_owned]))
            owner = np.empty(n_glob, dtype=np.int64)
            owner[order] = np.repeat(np.arange(self.comm.size), [o.size for o in all_owned])
            g2l = np.full(n_glob, -1, dtype=np.int64)
            g2l[owned] = np.arange(p.n_owned)
            # dolfinx numbers a rank's owned nodes as one global range, in local order: then
            # the owned part of a global array is a slice (a copy, not a gather, every step)
            lo = int(owned[0]) if owned.size else 0
            if np.array_equal(owned, np.arange(lo, lo + owned.size)):
                own_nodes, own_e = slice(lo, lo + owned.size), slice(3 * lo, 3 * (lo + owned.size))
            else:
                own_nodes, own_e = owned, (3 * owned[:, None] + np.arange(3)).ravel()
            self.glob.append({"l2g": l2g, "n": n_glob, "triangles": tris, "owned_global": owned,
                              "entries": e3, "x": np.zeros(3 * n_glob), "v": np.zeros(3 * n_glob),
                              "f": np.zeros(3 * n_glob), "mass": mass, "area": area,
                              "pressure": np.zeros(n_glob), "owner": owner, "g2l": g2l, "X": X,
                              "own_nodes": own_nodes, "own_e": own_e})

    def _own_to_global(self) -> None:
        """Each ply's owned x, v into its global-numbered arrays (once per step), its force
        and pressure arrays zeroed."""
        for g, st in zip(self.glob, self.plies):
            g["x"][g["own_e"]] = st.ply.x[:st.n3]
            g["v"][g["own_e"]] = st.v[:st.n3]
            g["f"][:] = 0.0
            g["pressure"][:] = 0.0

    def _global_rebuild(self) -> list[bool]:
        """Per pair: rebuild its Verlet list (and exchange) if any node of its two plies, on
        any rank, moved more than the skin since its last build; sets the pair's motion δ
        (the same on all ranks). True for the pairs rebuilt.

        The same message sums the force-driven tools' reactions Σᵣ f_z,r (this step's tool
        contact, read by the next :meth:`move_tools`): one collective instead of two, each a
        point where the faster rank waits. An allgather of the vectors [δ of every pair,
        f_z of every force-driven tool], reduced here: δ = max over ranks, f_z = the sum over
        ranks in rank order."""
        local = [pair.motion(self.glob[pair.a]["x"], self.glob[pair.b]["x"],
                             self.glob[pair.a]["owned_global"], self.glob[pair.b]["owned_global"])
                 for pair in self.pairs]
        n = len(local)
        driven = self._force_driven
        mine = np.array(local + [float(self.tools[j].force_on_plies[2]) for j in driven])
        every = np.empty((self.comm.size, mine.size))
        self.comm.Allgather(mine, every)
        delta = every[:, :n].max(axis=0)
        summed = every[0, n:].copy()
        for r in range(1, self.comm.size):
            summed += every[r, n:]
        self._summed_reaction = (self.step, dict(zip(driven, summed.tolist())))
        rebuilt = []
        for i, pair in enumerate(self.pairs):
            t0 = time.perf_counter()
            pair.delta = float(delta[i])
            rebuilt.append(pair.delta > pair.skin)
            if rebuilt[-1]:
                self._rebuild_pair(pair)
                self.halos[i] = None
            if self.halos[i] is None:         # just built, or restarted from a checkpoint
                self.halos[i] = self._pair_halo(pair)
                self._halo_motion = None
            pair.search_time += time.perf_counter() - t0
        return rebuilt

    def _rebuild_pair(self, pair) -> None:
        """The Verlet list of ``pair`` with all of ply B's positions (allgathered)."""
        gb, B = self.glob[pair.b], self.plies[pair.b]
        gb["x"][gb["entries"]] = np.concatenate(self.comm.allgather(B.ply.x[:B.n3]))
        pair.rebuild(self.glob[pair.a]["x"], gb["x"])

    def _pair_halo(self, pair):
        """The exchange of the master nodes this rank's part of ``pair`` reads (its Verlet
        list's triangles and tracked ones) that another rank owns."""
        gb = self.glob[pair.b]
        return build_exchange(self.comm, pair.master_nodes_read(), gb["owner"], gb["g2l"])

    def forget_halos(self) -> None:
        """After the pairs' state was replaced (checkpoint restore): make the exchanges anew
        from the restored Verlet lists at the next evaluation, and the tool lists anew (the
        next tool motion sums the reactions itself)."""
        self.halos = [None] * len(self.pairs)
        self._halo_motion = self._halo_forces = None
        self.tool_lists = [None] * len(self.plies)
        self._summed_reaction = (-1, {})

    def _tool_candidates(self, i, k):
        """The nodes of ply k that tool pair i evaluates: a Verlet list of the nodes within
        offset + skin of the tool's (r, z) box (the tool's ``candidates``) at its build. The box
        distance of a node changes by at most its own motion plus the tool's, so while
        (largest node motion of the ply) + (tool motion) since the build ≤ skin, every node
        within the offset of the box now, hence every node that can touch the tool (g < offset,
        and g ≥ the box distance), is in the list; beyond, the ply's lists are built again.
        The forces do not depend on the list (nodes farther than the offset get none). (A radius
        of 2·offset + 1 mm + skin, kept from the first per-step culling, also listed the plies
        one ply away from the die and the holder: half the candidate nodes of the 4-ply demo
        and none of its contacts.)

        A meshed tool (tools.meshed.MeshedTool) gets, with its nodes, their Verlet lists of
        triangles within the same radius (``neighbours``): its gap is then the closest of those,
        exact for every node within the offset of the surface under the same skin criterion,
        instead of a full tree search per node and step. Returns (nodes, triangle lists or None, g, n):
        g (m,) and n (m, 3) the buffers the tool's ``gap_at_nodes`` fills each step, allocated
        with the list. (The tool positions are tuples of floats, the build's among them: the
        distance between two is one ``math.dist`` of Python floats.)"""
        entry = self.tool_lists[k]
        skin = self.spec.skin
        if entry is not None:
            if self._tool_motion[k] is None:          # once per ply and step
                self._tool_motion[k] = max_displacement(self.plies[k].ply.x, entry[0],
                                                        self._owned_nodes[k])
            nodes, p_ref, near, g, n = entry[1][i]
            pos = self._tool_positions[self._pair_tool[i]]
            if self._tool_motion[k] + math.dist(pos, p_ref) <= skin:
                return nodes, near, g, n
        # build the lists of all the tools on ply k, from its positions now
        t0 = time.perf_counter()
        st = self.plies[k]
        pts = st.ply.x[:st.n3].reshape(-1, 3)
        entry = (st.ply.x.copy(), {})
        self.tool_lists[k] = entry
        self._tool_motion[k] = 0.0
        for j, (tl, kj, tcj) in enumerate(self.tool_pairs):
            if kj == k:
                radius = tcj.offset + skin
                nodes = tl.geometry.candidates(pts, radius).astype(np.int64)
                near = (tl.geometry.neighbours(pts[nodes], radius)
                        if hasattr(tl.geometry, "neighbours") else None)
                entry[1][j] = (nodes, self._tool_positions[self._pair_tool[j]], near,
                               np.empty(nodes.size), np.empty((nodes.size, 3)))
        self._tool_search += time.perf_counter() - t0
        nodes, _, near, g, n = entry[1][i]
        return nodes, near, g, n

    def _evaluate_pairs_parallel(self, step) -> None:
        """Ply–ply contact on several ranks: this rank's slaves against its Verlet lists, the
        forces on master nodes of other ranks sent back to them."""
        self._own_to_global()
        rebuilt = self._global_rebuild()
        if self._halo_motion is None:       # the pairs' exchanges as one message each way
            masters = [(self.plies[pair.b], self.glob[pair.b]) for pair in self.pairs]
            self._halo_motion = halo_exchange(self.halos, [[B.ply.x, B.v] for B, _ in masters],
                                              [[gb["x"], gb["v"]] for _, gb in masters])
            self._halo_forces = halo_exchange(self.halos, [[B.f_c] for B, _ in masters],
                                              [[gb["f"]] for _, gb in masters])
        self._halo_motion.forward()
        for pair, new in zip(self.pairs, rebuilt):
            ga, gb = self.glob[pair.a], self.glob[pair.b]
            pair.forces(ga["x"], ga["v"], gb["x"], gb["v"], ga["mass"], gb["mass"], ga["area"],
                        self.dt, step, ga["f"], gb["f"], ga["pressure"], new)
        for g, st in zip(self.glob, self.plies):
            st.f_c[:st.n3] += g["f"][g["own_e"]]
            st.pressure[:st.ply.n_owned] += g["pressure"][g["own_nodes"]]
        self._halo_forces.reverse_add()

    def set_time_step(self, dt: float) -> None:
        """A new step: every penalty and stick spring keeps its stiffness k = α m/Δt₀² (Δt₀ the
        step the springs were sized for), i.e. α ← α (Δt/Δt₀)², so the stored contact energy
        does not jump and the springs stay within the stable step."""
        self.dt = dt
        scale = (dt / self.penalty_time_step) ** 2
        for _, _, tc in self.tool_pairs:
            tc.alpha_n = self.spec.alpha_tool * scale
            tc.alpha_t = self.spec.alpha_tool * scale
        for pair in self.pairs:
            pair.alpha_n = self.spec.alpha_ply * scale
            pair.alpha_t = self.spec.alpha_ply * scale

    # tools ---------------------------------------------------------------------------------------
    def move_tools(self, t_new: float, dt: float) -> None:
        """Tools to t_{n+1}; their work over the step with the force at tₙ (centred as the
        solver's W_ext: Δₙ = ½Δt(v_{n−½} + v_{n+½}))."""
        step, summed = self._summed_reaction
        for j, tool in enumerate(self.tools):
            if tool.motion == "fixed":
                continue                    # at rest: its velocity stays 0, it does no work
            if tool.motion == "force" and self.kinematic:
                continue                    # it rests on the plies (_place_resting_tools)
            old = np.asarray(tool.geometry.position, dtype=float)
            if tool.motion == "prescribed":
                new = tool.start + tool.prescribed.displacement(t_new)
            elif tool.motion == "force":
                # reaction of the plies on the holder (global), applied force F downwards;
                # summed over the ranks with the pairs' motion if this step had that message
                if step == self.step:
                    r = -summed[j]
                elif self.comm.size == 1:
                    r = -float(tool.force_on_plies[2])
                else:
                    r = -self.comm.allreduce(float(tool.force_on_plies[2]), op=MPI.SUM)
                acc = (r - tool.applied_force(t_new - dt)) / tool.mass
                vz = tool.velocity[2] + dt * acc
                new = old + np.array([0.0, 0.0, dt * vz])
            else:
                raise SolverError(f"tool {tool.name}: unknown motion {tool.motion!r}")
            v_new = (new - old) / dt
            if not self.kinematic:      # kinematic: the projection adds the impulses' work
                tool.work += float(tool.force_on_plies @ (0.5 * dt * (tool.velocity + v_new)))
            tool.velocity = v_new
            tool.geometry.set_position(new)

    def evaluate(self) -> None:
        """Contact forces at the current positions (x_{n+1}) and velocities (v_{n+½}).
        Kinematic: none (the step's impulses were the projection's, its f_c zeroed for the
        next predictor; the pressures and tool forces stay the projection's)."""
        t0 = time.perf_counter()
        self.step += 1
        step = self.step
        if self.kinematic:
            for st in self.plies:
                st.f_c[:] = 0.0
            if self._resting_pairs:
                self._place_resting_tools()
            self.contact_time += time.perf_counter() - t0
            return
        for st in self.plies:
            st.f_c[:] = 0.0
            st.pressure[:] = 0.0
        for tool in self.tools:
            tool.force_on_plies[:] = 0.0
        self._tool_motion = [None] * len(self.plies)     # largest node motion since the build
        self._tool_positions = [tuple(np.asarray(t.geometry.position, dtype=float).tolist())
                                for t in self.tools]
        self._tool_search = 0.0
        for i, (tool, k, tc) in enumerate(self.tool_pairs):
            nodes, near, g, n = self._tool_candidates(i, k)
            if nodes.size == 0:
                tc.stats[:] = 0.0
                continue
            st = self.plies[k]
            tool.geometry.gap_at_nodes(st.ply.x, nodes, g, n, near)
            tc.evaluate(nodes, g, n, st.v, tool.velocity, st.ply.mass, st.area, self.dt, step,
                        st.f_c, st.pressure)
            tool.force_on_plies += tc.stats[3:6]
        s0 = sum(pair.search_time for pair in self.pairs)
        if not self.parallel_pairs:
            for pair in self.pairs:
                A, B = self.plies[pair.a], self.plies[pair.b]
                pair.evaluate(A.ply.x, A.v, B.ply.x, B.v, A.ply.mass, B.ply.mass, A.area,
                              self.dt, step, A.f_c, B.f_c, A.pressure)
        elif self.pairs:
            self._evaluate_pairs_parallel(step)
        search = sum(pair.search_time for pair in self.pairs) - s0 + self._tool_search
        for st in self.plies:
            if st.has_clamps:
                st.f_c[st.clamped] = 0.0
        self.search_time += search
        self.contact_time += time.perf_counter() - t0 - search

    # the term (physics/term.py) ------------------------------------------------------------------
    def advance_time(self, t: float, dt: float) -> None:
        """The tools to t (:meth:`move_tools`)."""
        self.move_tools(t, dt)

    def cell_pass(self) -> None:
        """The contact forces at the plies' current state (:meth:`evaluate`)."""
        self.evaluate()

    def step_limit(self) -> float:
        """√(1 − α_sum/4): the largest Δt/Δt_crit of the plies under which the springs keep the
        step stable (contact.penalty); kinematic: inf (no springs, no bound)."""
        if self.kinematic:
            return math.inf
        return math.sqrt(max(1.0 - self.alpha_sum / 4.0, 0.0))

    # kinematic contact (contact.kinematic) ------------------------------------------------------
    def set_time(self, t: float) -> None:
        """The time of the next evaluation (a resting tool's force F(t))."""
        self.time = t

    def _initial_support(self) -> None:
        """Before the first projection: the nodes within RESTING_BAND of the thickness of a tool
        that holds them (not a resting one) and, ply by ply up the stack, of supported
        triangles of the ply below are ``supported``."""
        for i, (tool, k, tc) in enumerate(self.tool_pairs):
            if i in self._resting_pairs:
                continue
            nodes, near, g, n = self._tool_candidates(i, k)
            if nodes.size:
                tool.geometry.gap_at_nodes(self.plies[k].ply.x, nodes, g, n, near)
                near_tool = g - tc.offset <= RESTING_BAND * 2.0 * tc.offset
                self.supported[k][nodes[near_tool]] = 1
        sides = self._sides(("x", "v", "supported", "clamped"))
        for pair in sorted(self.pairs, key=lambda p: self.plies[p.a].ply.X[2]):
            A, B = sides[pair.a], sides[pair.b]
            pair.update(A.x, B.x)
            scratch = [np.zeros(A.x.size), np.zeros(A.x.size), np.zeros(B.x.size),
                       np.zeros(B.x.size)]
            seen = np.zeros(A.x.size // 3, dtype=np.uint8)
            kinematic_ply_contact(
                pair.slaves, pair.cand_ptr, pair.cand_tri, pair.cand_d0, 2.0 * pair.delta,
                pair.reach, pair.track, pair.triangles, A.x.copy(), A.v.copy(),
                B.x.copy(), B.v.copy(), A.mass, B.mass, A.clamped, B.clamped,
                A.area, self.dt, self.dt, 0.0, pair.offset, pair.side, pair.lateral_tol, 0.0,
                np.ones(A.x.size // 3), RESTING_BAND * 2.0 * pair.offset, True,
                np.zeros(A.x.size), np.zeros(B.x.size), *scratch,
                np.zeros(A.x.size // 3), seen, B.supported,
                np.zeros(pair.stats.size))
            A.supported[seen.astype(bool)] = 1
        if self.gathered is not None:
            self.gathered.give_back(self.plies, ("supported",), supported=self.supported)

    def _place_resting_tools(self) -> None:
        """Every force-driven tool moved to t_{n+1} (after the projection): by its own dynamics,
        z̈ = (R − F)/m with R the reaction of the impulses by which it pushed nodes lying on
        nothing (a wrinkle's crest: it pushes them as any tool does), but never below the
        nodes that lie on something below (``supported`` at the projection): there it rests
        (contact.kinematic.resting_distance), at rest, and the rest of its momentum balance,
        L = F(t) − R − m v_old/Δt (v_old its velocity over the last step: a landing's impulse
        is not dropped), is the load L a_i n_i/Σ a_j (−n_z,j) on the nodes it rests on (within
        RESTING_BAND of the thickness), passed down the stack to the die (transmit_load) as the cone of every
        interface's friction and of its own (load_friction), not a force of the predictor."""
        self._tool_motion = [None] * len(self.plies)
        self._tool_positions = [tuple(np.asarray(t.geometry.position, dtype=float).tolist())
                                for t in self.tools]
        self._tool_search = 0.0
        if not self._projected:
            self._initial_support()
        for j in self._force_driven:
            tool = self.tools[j]
            mine = [i for i in self._resting_pairs if self._pair_tool[i] == j]
            down = math.inf
            for i in mine:
                _, k, tc = self.tool_pairs[i]
                nodes, near, g, n = self._tool_candidates(i, k)
                if nodes.size:
                    st = self.plies[k]
                    tool.geometry.gap_at_nodes(st.ply.x, nodes, g, n, near)
                    down = min(down, resting_distance(nodes, g, n, tc.offset, st.clamped,
                                                      self.supported[k]))
            push = self._push[j]
            if self.comm.size > 1:
                down = self.comm.allreduce(down, op=MPI.MIN)
                push = self.comm.allreduce(push, op=MPI.SUM)
            force = tool.applied_force(self.time)
            reaction = -float(push[2])
            old = np.asarray(tool.geometry.position, dtype=float)
            v_old = tool.velocity[2]
            vz = v_old + self.dt * (reaction - force) / tool.mass
            rests = self.dt * vz <= -down
            new = old + np.array([0.0, 0.0, -down if rests else self.dt * vz])
            # resting, it is placed, not moved: at rest (a lift by a node pushed up into it is
            # no momentum of its own, which would throw it off the stack)
            tool.velocity = np.zeros(3) if rests else (new - old) / self.dt
            tool.geometry.set_position(new)
            self._tool_positions[j] = tuple(new.tolist())
            rows, total = [], 0.0
            for i in mine:
                _, k, tc = self.tool_pairs[i]
                nodes, near, g, n = self._tool_candidates(i, k)
                st = self.plies[k]
                w = np.zeros(nodes.size)
                if nodes.size:
                    tool.geometry.gap_at_nodes(st.ply.x, nodes, g, n, near)
                    if rests:
                        total += touching_weights(nodes, g, n, tc.offset, st.clamped,
                                                  self.supported[k], st.area,
                                                  RESTING_BAND * 2.0 * tc.offset, w)
                rows.append((i, nodes, g, n, w))
            if self.comm.size > 1:
                total = self.comm.allreduce(total, op=MPI.SUM)
            # resting: its momentum at the end of the step is 0, so the plies below take
            # m (0 − v_old)/Δt besides F − R: a landing's impulse (falling onto the stack from
            # a crest it pushed down) is the load of its step, not dropped
            landing = -tool.mass * float(v_old) / self.dt
            scale = max(force - reaction + landing, 0.0) / total if total > 0.0 else 0.0
            for i, nodes, g, n, w in rows:
                _, k, tc = self.tool_pairs[i]
                st = self.plies[k]
                tc.resting_load[:] = 0.0
                before = tc.stats[3:6].copy()
                apply_load(nodes, n, w, scale, tc.resting_load, tc.stats)
                if nodes.size:      # the penetration left at t_{n+1} (finish_projection)
                    tc.stats[1] = residual_penetration(nodes, g, tc.offset, st.clamped)
                tool.force_on_plies += tc.stats[3:6] - before

    def project(self, dt: float, dt_x: float, damping: float) -> None:
        """Kinematic contact after the predictor (solver.integrator ``implicit``; the tools
        already at t_{n+1}): every tool's penetrating candidate nodes of every ply onto its
        offset surface with the Coulomb impulse (:func:`kinematic_tool_contact`), its force
        f_k into the ply's f_c (zero until then: the step's contact work), the pressures, the
        tools' forces and work; then the penetration left, measured again. The three parts
        :meth:`begin_projection`, :meth:`projection_pass`, :meth:`finish_projection`."""
        if not self.kinematic:
            return
        step = self.begin_projection(dt, dt_x, damping)
        self.projection_pass(step)
        self.finish_projection(step)

    def begin_projection(self, dt: float, dt_x: float, damping: float) -> "ProjectionStep":
        """What a step's projection does once, before its passes: the pressures and tools'
        forces zeroed, the tools' velocities over the step, a resting tool's friction on the
        nodes it presses (its load from the last evaluation), the loads pressed down the
        stack. The step's state for the passes and :meth:`finish_projection`."""
        self._projected = True
        step = ProjectionStep(dt, dt_x, damping, time.perf_counter(),
                              sum(pair.search_time for pair in self.pairs))
        for st in self.plies:
            st.pressure[:] = 0.0
        for tool in self.tools:
            tool.force_on_plies[:] = 0.0
        self._tool_motion = [None] * len(self.plies)
        self._tool_positions = [tuple(np.asarray(t.geometry.position, dtype=float).tolist())
                                for t in self.tools]
        self._tool_search = 0.0
        step.listed = [self._tool_candidates(i, k) for i, (_, k, _) in enumerate(self.tool_pairs)]
        for tool, _, tc in self.tool_pairs:
            tc.stats[:] = 0.0
            v_tool = np.asarray(tool.velocity, dtype=float)
            step.v_tools.append((v_tool, 0.5 * (tc.tool_velocity_old + v_tool)))
            tc.tool_velocity_old[:] = v_tool
        for pair in self.pairs:
            pair.stats[:] = 0.0
        # a resting tool's friction on the nodes it presses (its load from the last evaluation)
        self._load_friction(step, step.listed, False)
        for sup in self.supported:
            sup[:] = 0
        for push in self._push.values():
            push[:] = 0.0
        # the force their loads press the nodes with, down the stack
        if self._resting_pairs:
            for pr in self._pressed:
                pr[:] = 0.0
            for i in self._resting_pairs:
                _, k, tc = self.tool_pairs[i]
                self._pressed[k] += np.linalg.norm(tc.resting_load.reshape(-1, 3), axis=1)
            sides = self._sides(("x", "pressed"))
            for pair in sorted(self.pairs, key=lambda p: -self.plies[p.a].ply.X[2]):
                A, B = sides[pair.a], sides[pair.b]
                transmit_load(pair.slaves, pair.track, pair.triangles, A.x, B.x,
                              pair.offset, RESTING_BAND * 2.0 * pair.offset,
                              A.pressed, B.pressed)
            if self.gathered is not None and self.pairs:
                self.gathered.give_back(self.plies, ("pressed",), pressed=self._pressed)
        if self.gathered is not None and self.pairs:    # the step's start: its work
            self._sides(("v_old", "clamped"))
        self.sweeps = 0
        return step

    def _load_friction(self, step: "ProjectionStep", listed, accumulate: bool) -> None:
        """Every resting tool's friction on the nodes it presses with its load
        (:func:`load_friction`; ``accumulate``: in a pass after others, the cone on the step's
        whole friction impulse)."""
        for i in sorted(self._resting_pairs):
            tool, k, tc = self.tool_pairs[i]
            nodes = listed[i][0]
            st = self.plies[k]
            ff, _, sums = self._impulses_tool[i]
            v_tool, v_mean = step.v_tools[i]
            tool.work += load_friction(nodes, tc.resting_load, st.ply.x, st.v, v_tool, v_mean,
                                       st.ply.mass, st.clamped, step.dt, step.dt_x,
                                       step.damping, tc.mu, st.f_c, ff, tc.stats, sums,
                                       accumulate)

    def _sides(self, fields=()) -> list:
        """Per ply the arrays the pair kernels work on (contact.gathered.PairSide): its own
        on one process; on several the gathered copies, ``fields`` of them filled from the
        owners first (the clamps once: they do not change)."""
        if self.gathered is None:
            if self._local_sides is None:
                self._local_sides = [local_side(st, self.supported[k], self._pressed[k],
                                                self._unpressed[k])
                                     for k, st in enumerate(self.plies)]
            return self._local_sides
        g = self.gathered
        if "clamped" in fields:
            if g.clamps_gathered:
                fields = tuple(f for f in fields if f != "clamped")
            g.clamps_gathered = True
        if fields:
            g.gather(self.plies, fields, supported=self.supported, pressed=self._pressed)
        return g.sides

    def projection_pass(self, step: "ProjectionStep") -> None:
        """The tools, then the pairs, again while a pair found a penetration beyond
        SWEEP_TOLERANCE of its offset (a stack on a tool); a resting tool's load widens the
        cones of the first sweep of the first pass. Several passes a step
        (solver.tension_step CoupledProjection: the implicit tension moves the nodes between
        them): the resting tools push every node they find in them in the first sweep of
        the first pass, and after it the nodes that lie on nothing only (:meth:`_project_tools`);
        in every sweep but the step's first (and in every one with ``step.accumulate``) the
        tools' impulses are those of :func:`kinematic_tool_contact_accumulated` and the pairs'
        those of :func:`kinematic_ply_contact` with ``accumulate``, whose Coulomb cone bounds
        the step's whole friction impulse by μ times its whole normal impulse and load, and a
        resting tool's friction on the nodes it presses is taken again the same way
        (:func:`load_friction`): the normal impulses of a stack are spread over the sweeps and
        the pairs move the nodes after the tools, so that a cone of one sweep's impulse, with
        the load in the first sweep only, gave the interfaces under a resting tool their load's
        friction once, before the pairs had coupled the plies' motion. Before
        every sweep but the step's first the tools' candidate lists are checked against the
        motion so far, the sweeps' own included (:meth:`_check_candidates`). On several ranks
        (``gathered``) the tools correct each rank's owned nodes, every rank sweeps the pairs
        on the gathered plies, and takes its owned nodes back."""
        dt, dt_x, damping = step.dt, step.dt_x, step.damping
        again = step.passes > 0
        converged = not self.pairs
        for sweep in range(self.spec.max_sweeps):
            pressed = self._pressed if sweep == 0 and not again else self._unpressed
            if sweep > 0 or again:
                self._check_candidates(step)
            if self._resting_pairs and (sweep > 0 or (again and step.accumulate)):
                # the pairs (or the tension solved since the last pass) moved the nodes a
                # resting tool presses: its friction taken again, on the step's whole impulse
                self._load_friction(step, step.listed, True)
            # after the first sweep the cones are the step's whole impulse's (the pairs' and
            # the tools' pushes spread over the sweeps, and the load's friction taken again
            # on the velocities the pairs left: else it acted only before the pairs coupled
            # the stack, once)
            accumulate = step.accumulate or sweep > 0
            first = sweep == 0 and not again
            self._project_tools(step.listed, step.v_tools, dt, dt_x, damping, pressed,
                                self._pressed if accumulate else None, first)
            self.sweeps += 1
            if not self.pairs:
                break
            if self.gathered is not None:     # the tools' corrections to every rank
                self._sides(("x", "v", "supported"))
            converged = self._project_pairs(dt, dt_x, damping, pressed, accumulate, first)
            if self.gathered is not None:     # the pairs' corrections of the owned nodes
                self.gathered.give_back(self.plies, ("x", "v", "supported"),
                                        supported=self.supported)
            if step.active is None:       # the nodes in contact: those of the first sweep
                step.active = ([tc.stats[0] for _, _, tc in self.tool_pairs],
                               [pair.stats[0] for pair in self.pairs])
            if converged:
                break
        self.sweep_counts[0] += 1
        self.sweep_counts[1] += sweep + 1
        self.sweep_counts[2] = max(self.sweep_counts[2], sweep + 1)
        self.sweep_counts[3] += 0 if converged else 1
        if step.active is None and not self.pairs:     # the nodes in contact: the first pass's
            step.active = ([tc.stats[0] for _, _, tc in self.tool_pairs], [])
        step.passes += 1

    def finish_projection(self, step: "ProjectionStep") -> None:
        """After a step's passes: the nodes in contact (those of the first sweep), the tools'
        forces, the dissipation of the step's impulses with the nodes' final velocities, the
        penetration left."""
        dt, dt_x, damping = step.dt, step.dt_x, step.damping
        active = step.active
        if active is not None:
            for (_, _, tc), n in zip(self.tool_pairs, active[0]):
                tc.stats[0] = n
            for pair, n in zip(self.pairs, active[1]):
                pair.stats[0] = n
        for tool, _, tc in self.tool_pairs:
            tool.force_on_plies += tc.stats[3:6]
        # the dissipation of the step's impulses, with the nodes' final velocities (over all
        # the ply's nodes: a list built again within the step may have lost one they moved)
        for (_, k, tc), (ff, fn, sums) in zip(self.tool_pairs, self._impulses_tool):
            st = self.plies[k]
            w_fric, w_norm = impulse_work(self._owned_nodes[k], ff, fn, st.v_old, st.v, dt)
            tc.acc[ACC_FRICTION] += sums[0] - w_fric
            tc.acc[ACC_DAMPING] += sums[1] - w_norm
            sums[:] = 0.0
        sides = self._sides()
        for pair, (fa, na, fb, nb) in zip(self.pairs, self._impulses_pair):
            A, B = sides[pair.a], sides[pair.b]
            wfa, wna = impulse_work(pair.slaves, fa, na, A.v_old, A.v, dt)
            wfb, wnb = impulse_work(pair.b_nodes, fb, nb, B.v_old, B.v, dt)
            pair.acc[ACC_FRICTION] -= wfa + wfb
            pair.acc[ACC_DAMPING] -= wna + wnb
        # what the corrections left (a node under two tools, a curved surface's projection),
        # over lists valid for the final positions; a resting tool's at its placement, where
        # it goes at t_{n+1} (_place_resting_tools: here it is still where it was at tₙ, on
        # the nodes it rests on that the tools below and the pairs moved up)
        self._check_candidates(step)
        for i, ((tool, k, tc), (nodes, near, g, n)) in enumerate(zip(self.tool_pairs,
                                                                     step.listed)):
            if nodes.size and i not in self._resting_pairs:
                st = self.plies[k]
                tool.geometry.gap_at_nodes(st.ply.x, nodes, g, n, near)
                tc.stats[1] = residual_penetration(nodes, g, tc.offset, st.clamped)
        for pair in self.pairs:
            pair.stats[1] = self._pair_kernel(pair, dt, dt_x, damping, False, self._unpressed)
        if self.gathered is not None and self.pairs:
            self.gathered.add_back(self.plies)
        search = self._tool_search + sum(pair.search_time for pair in self.pairs) - step.search0
        self.search_time += search
        self.contact_time += time.perf_counter() - step.t0 - search - step.elsewhere

    def _check_candidates(self, step: "ProjectionStep") -> None:
        """The tool pairs' candidate lists of the step (``step.listed``) checked again against
        the motion since their build, the projection's own included, and built again where it
        exceeds the skin (:meth:`_tool_candidates`): a sweep can move a node by more than the
        skin (a stack pushed down by a resting tool, a pair's correction), and a node that was
        farther than offset + skin from a tool at the build and not in its list would pass
        into the tool uncorrected and unreported."""
        self._tool_motion = [None] * len(self.plies)
        step.listed = [self._tool_candidates(i, k) for i, (_, k, _) in enumerate(self.tool_pairs)]

    def _project_tools(self, listed, v_tools, dt, dt_x, damping, pressed, cone=None,
                       first=True) -> None:
        """One pass of every tool over its candidate nodes (:func:`kinematic_tool_contact`;
        ``cone`` not None: :func:`kinematic_tool_contact_accumulated` with the loads ``cone``
        in every pass, ``first`` the step's first sweep, which counts them)."""
        # the resting tools first: the tools that hold the plies (the die) and the pairs have
        # the last word, a pinched node ends on the die. In the first sweep a resting tool
        # pushes every node it finds in it; in the later ones (and passes) only those that lie
        # on nothing (not ``supported`` by the sweeps so far: a wrinkle's crest, a fold of the
        # ply below), which it holds down as a wall in every sweep, else the pairs would put
        # them back into it (it rests on the others, :meth:`_place_resting_tools`)
        rows = list(enumerate(zip(self.tool_pairs, listed, v_tools, self._impulses_tool)))
        rows.sort(key=lambda r: r[0] not in self._resting_pairs)
        for i, ((tool, k, tc), (nodes, near, g, n), (v_tool, v_mean), (ff, fn, sums)) in rows:
            if nodes.size == 0:
                continue
            st = self.plies[k]
            tool.geometry.gap_at_nodes(st.ply.x, nodes, g, n, near)
            if i in self._resting_pairs and pressed is self._unpressed:
                free = self.supported[k][nodes] == 0
                nodes, g, n = nodes[free], g[free], n[free]
                if nodes.size == 0:
                    continue
            # a resting tool pushes what lies on nothing: its pushes neither support a node nor
            # use the load it rests with (its friction there: load_friction); their reaction is
            # that of its own motion
            resting = i in self._resting_pairs
            if resting:
                f0 = tc.stats[3:6].copy()
            kernel = kinematic_tool_contact
            load = self._unpressed[k] if resting else pressed[k]
            if cone is not None:
                kernel = kinematic_tool_contact_accumulated
                load = self._unpressed[k] if resting else cone[k]
            args = (nodes, g, n, st.ply.x, st.v, v_tool, v_mean, st.ply.mass, st.clamped,
                    st.area, dt, dt_x, damping, tc.offset, tc.mu, load,
                    RESTING_BAND * 2.0 * tc.offset, st.f_c, ff, fn, st.pressure,
                    self._scratch[k] if resting else self.supported[k], tc.stats, sums)
            if cone is not None:
                tool.work += kernel(*args, first)
            else:
                tool.work += kernel(*args)
            if resting:
                self._push[self._pair_tool[i]] += tc.stats[3:6] - f0

    def _project_pairs(self, dt, dt_x, damping, pressed, accumulate=False, first=True) -> bool:
        """One pass of every ply pair over its slaves (:func:`kinematic_ply_contact`); True
        when none found a penetration beyond SWEEP_TOLERANCE of its offset. ``accumulate``:
        the Coulomb cone on the step's whole impulse, the loads in every sweep (``first``:
        the step's first sweep, which counts the load in the pressure)."""
        converged = True
        for pair in self.pairs:
            worst = self._pair_kernel(pair, dt, dt_x, damping, True,
                                      self._pressed if accumulate else pressed, accumulate,
                                      first)
            converged &= worst <= SWEEP_TOLERANCE * pair.offset
        return converged

    def _pair_kernel(self, pair, dt, dt_x, damping, apply: bool, pressed, accumulate=False,
                     first=True) -> float:
        """:func:`kinematic_ply_contact` of one pair (its Verlet list updated first); the
        largest penetration it found."""
        sides = self._sides()
        A, B = sides[pair.a], sides[pair.b]
        fa, na, fb, nb = self._impulses_pair[self.pairs.index(pair)]
        pair.update(A.x, B.x)
        return kinematic_ply_contact(
            pair.slaves, pair.cand_ptr, pair.cand_tri, pair.cand_d0, 2.0 * pair.delta,
            pair.reach, pair.track, pair.triangles, A.x, A.v, B.x, B.v, A.mass,
            B.mass, A.clamped, B.clamped, A.area, dt, dt_x, damping, pair.offset, pair.side,
            pair.lateral_tol, pair.mu, A.pressed if pressed is self._pressed else A.unpressed,
            RESTING_BAND * 2.0 * pair.offset, apply, A.f, B.f, fa, na, fb, nb, A.pressure,
            A.supported, B.supported, pair.stats, accumulate, first,
            self.spec.support_fraction)

    def dead_load(self) -> float:
        """The force-driven tools' applied forces |F|."""
        return sum(abs(t.force) for t in self.tools if t.motion == "force")

    def energy(self) -> float:
        """The energy stored in the penalty and stick springs (summed over ranks)."""
        return self.summary()["energy"]

    def balance(self) -> list:
        """The tools' work (supplied), the work on the plies W_c = Σ f_c·Δ (reported), the
        springs' energy (stored), friction and spring damping (dissipated)."""
        c = self.summary()
        w_c = self.comm.allreduce(sum(st.contact_work for st in self.plies), op=MPI.SUM)
        return [("tool", SUPPLIED, c["tool_work"]), ("contact", REPORTED, w_c),
                ("contact_energy", STORED, c["energy"]), ("friction", DISSIPATED, c["friction"]),
                ("contact_damping", DISSIPATED, c["contact_damping"])]

    def history_start(self, history: dict) -> None:
        history["contact"] = []
        history["tools"] = {t.name: {"displacement": [], "force": []} for t in self.tools}

    def history_sample(self, history: dict) -> None:
        """The summary (:meth:`summary`) and each tool's displacement and force."""
        c = self.summary()
        for name, tv in c.pop("tools").items():
            history["tools"][name]["displacement"].append(tv["displacement"])
            history["tools"][name]["force"].append(tv["force"])
        history["contact"].append(c)

    def timings(self) -> dict:
        return {"contact_search": self.search_time, "contact": self.contact_time}

    def results(self, history: dict) -> dict:
        """results.json "contact": maxima over the samples, final values, tool curves."""
        hc = history["contact"]
        last = self.summary()
        out = {"max_penetration": max((h["max_penetration"] for h in hc), default=0.0),
               "max_penetration_tool": max((h["max_penetration_tool"] for h in hc), default=0.0),
               "max_penetration_ply": max((h["max_penetration_ply"] for h in hc), default=0.0),
               "max_active_tool_nodes": max((h["active_tool_nodes"] for h in hc), default=0),
               "max_active_ply_nodes": max((h["active_ply_nodes"] for h in hc), default=0),
               "active_tool_nodes": last["active_tool_nodes"],
               "active_ply_nodes": last["active_ply_nodes"],
               "friction_dissipation": last["friction"],
               "friction_dissipation_tool": last["friction_tool"],
               "friction_dissipation_ply": last["friction_ply"],
               "ply_pairs": [[self.plies[p.a].ply.name, self.plies[p.b].ply.name]
                             for p in self.pairs],
               "ply_pair_builds": [int(p.n_builds) for p in self.pairs],
               "penalty_alpha_sum": None if self.kinematic else self.alpha_sum,
               "method": getattr(self.spec, "method", "penalty"),
               "parallel_ply_contact": "allgather" if self.pairs and self.comm.size > 1
               else None,
               "projection_sweeps": self._sweep_summary(),
               "tools": {}}
        for tool in self.tools:
            h = history["tools"][tool.name]
            f = np.array(h["force"]).reshape(-1, 3)
            out["tools"][tool.name] = {
                "motion": tool.motion, "final": last["tools"][tool.name],
                "max_force_z": float(np.abs(f[:, 2]).max()) if f.size else 0.0,
                "mass": tool.mass if tool.motion == "force" else None}
        # K/U: early in a stroke U is still ~0 (the ratio says nothing); reported over the second
        # half of the run, and at the end
        t_end = history["time"][-1] if history["time"] else 0.0
        ratios = [e["kinetic"] / e["internal"] for t, e in zip(history["time"], history["energies"])
                  if t >= 0.5 * t_end and e["internal"] > 0]
        out["kinetic_internal_ratio_max"] = float(max(ratios)) if ratios else None
        e = history["energies"][-1] if history["energies"] else None
        out["kinetic_internal_ratio_end"] = (e["kinetic"] / e["internal"]
                                             if e and e["internal"] > 0 else None)
        return out

    # statistics ----------------------------------------------------------------------------------
    def _sweep_summary(self) -> dict | None:
        """Kinematic: the sweeps of tools and pairs per projection pass (mean, most), the
        passes that stopped at ``[contact] max_sweeps`` (unconverged), and the tolerance
        (results.json ``contact.projection_sweeps``; None for the penalty)."""
        if not self.kinematic:
            return None
        n, total, most, capped = self.sweep_counts
        return {"passes": n, "mean": total / n if n else 0.0, "max": most,
                "unconverged": capped, "max_sweeps": self.spec.max_sweeps,
                "tolerance": SWEEP_TOLERANCE}

    def summary(self) -> dict:
        """Global: active nodes, max penetration, stored energy, friction/damping dissipation,
        tool forces (on the tools), positions, work and friction dissipation (each tool's: the
        sum over the plies it touches)."""
        loc = np.zeros(4)
        pen = 0.0
        tool_f = np.zeros((len(self.tools), 3))
        tool_w = np.zeros(len(self.tools))
        for tool, k, tc in self.tool_pairs:
            loc += [tc.stats[0], tc.stats[2], tc.acc[0], tc.acc[1]]
            pen = max(pen, tc.stats[1])
        ply_loc = np.zeros(4)
        # gathered (kinematic, several ranks): every rank made the whole of every pair
        for pair in self.pairs if self.gathered is None or self.comm.rank == 0 else ():
            ply_loc += [pair.stats[0], pair.stats[2], pair.acc[0], pair.acc[1]]
        tool_fric = np.zeros(len(self.tools))
        for i, tool in enumerate(self.tools):
            tool_f[i] = -tool.force_on_plies
            tool_w[i] = tool.work
        for (_, _, tc), j in zip(self.tool_pairs, self._pair_tool):
            tool_fric[j] += tc.acc[ACC_FRICTION]
        loc = self.comm.allreduce(loc, op=MPI.SUM)
        # every rank evaluates its own (owned) slaves: the sums over ranks are disjoint
        ply_loc = self.comm.allreduce(ply_loc, op=MPI.SUM)
        pen = self.comm.allreduce(pen, op=MPI.MAX)
        pen_ply = self.comm.allreduce(max([p.stats[1] for p in self.pairs], default=0.0),
                                      op=MPI.MAX)
        tool_f = self.comm.allreduce(tool_f, op=MPI.SUM)
        tool_w = self.comm.allreduce(tool_w, op=MPI.SUM)
        tool_fric = self.comm.allreduce(tool_fric, op=MPI.SUM)
        return {"active_tool_nodes": int(loc[0]), "active_ply_nodes": int(ply_loc[0]),
                "max_penetration_tool": float(pen), "max_penetration_ply": float(pen_ply),
                "max_penetration": float(max(pen, pen_ply)),
                "energy": float(loc[1] + ply_loc[1]),
                "friction": float(loc[2] + ply_loc[2]),
                "friction_tool": float(loc[2]), "friction_ply": float(ply_loc[2]),
                "contact_damping": float(loc[3] + ply_loc[3]),
                "tool_work": float(tool_w.sum()),
                "tools": {tool.name: {"force": tool_f[i].tolist(),
                                      "position": np.asarray(tool.geometry.position).tolist(),
                                      "displacement": tool.displacement().tolist(),
                                      "work": float(tool_w[i]),
                                      "friction": float(tool_fric[i])}
                          for i, tool in enumerate(self.tools)}}


class ProjectionStep:
    """The state of one step's kinematic projection between its passes
    (:meth:`ContactModel.begin_projection`): the steps and damping, the candidates of every
    tool pair (``listed``) and the tools' velocities over the step (``v_tools``), the nodes in
    contact at the first sweep (``active``), the passes made; ``accumulate``: the tools'
    kernel of the later passes in every pass (solver.tension_step CoupledProjection);
    ``elsewhere``: seconds between :meth:`ContactModel.begin_projection` and
    :meth:`ContactModel.finish_projection` spent outside the contact (the implicit tension's
    solves between passes), which the contact's timer leaves out."""

    def __init__(self, dt, dt_x, damping, t0, search0):
        self.dt, self.dt_x, self.damping = dt, dt_x, damping
        self.t0, self.search0 = t0, search0
        self.elsewhere = 0.0
        self.listed = []
        self.v_tools = []
        self.active = None
        self.passes = 0
        self.accumulate = False
