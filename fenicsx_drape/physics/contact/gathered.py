r"""The arrays of every ply that the kinematic ply–ply projection reads and writes
(:class:`PairSide`), and on several ranks their global-numbered copies on every rank
(:class:`GatheredPlies`), so that every rank makes the serial projection of the pairs and
takes back the entries it owns (:class:`~fenicsx_drape.physics.contact.model.ContactModel`,
docs/method.md §7, "Kinematic contact").

The projection is a Gauss–Seidel sweep over the slaves of each pair, each correction moving
the nodes of a triangle the next slave may read: split by ranks it would be another sweep.
Gathered, each rank holds the whole of every ply (x, v and what the kernels read), runs the
same sweeps over the same slaves in the same order (the pairs' slaves and triangles in an
order of the reference geometry, not of the node numbering), and so gets on every rank the
positions one process gets. Per sweep one allgather of the owned x, v and ``supported`` of
every ply (after the tools, which correct owned nodes only), and each rank copies its owned
entries back; the forces and pressures of the pairs are added to the owners' arrays once, at
the end of the projection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the per-node width of the fields :meth:`GatheredPlies.gather` moves
WIDTH = {"x": 3, "v": 3, "v_old": 3, "clamped": 3, "supported": 1, "pressed": 1}


@dataclass
class PairSide:
    """One ply's arrays as the kinematic pair kernels take them (flat, 3 entries a node, or
    one a node): positions, velocities (and those at the step's start), lumped mass, clamped
    entries, nodal area, the contact force and pressure the pairs add, the nodes lying on
    something (``supported``), the resting tools' load pressing each node (``pressed``) and
    zeros (``unpressed``, the sweeps after the first)."""

    x: np.ndarray
    v: np.ndarray
    v_old: np.ndarray
    mass: np.ndarray
    clamped: np.ndarray
    area: np.ndarray
    f: np.ndarray
    pressure: np.ndarray
    supported: np.ndarray
    pressed: np.ndarray
    unpressed: np.ndarray


def local_side(st, supported, pressed, unpressed) -> PairSide:
    """The ply's own arrays (one process)."""
    return PairSide(st.ply.x, st.v, st.v_old, st.ply.mass, st.clamped, st.area, st.f_c,
                    st.pressure, supported, pressed, unpressed)


#: mm: the reference coordinates are rounded to this before they order the nodes; the same
#: node's coordinates differ in their last bits between partitions, and the nodes of a
#: lattice column share their x, which must tie for y to decide (10⁻⁶ mm: far above
#: round-off, far below any mesh spacing)
ORDER_RESOLUTION = 1e-6


def canonical_order(X: np.ndarray) -> np.ndarray:
    """The nodes of reference coordinates X (n, 3) ordered by x, then y, then z (rounded to
    :data:`ORDER_RESOLUTION`): the same order whatever their numbering (the slaves' sweep
    order on any number of ranks)."""
    q = np.round(np.asarray(X) / ORDER_RESOLUTION)
    return np.lexsort((q[:, 2], q[:, 1], q[:, 0]))


class GatheredPlies:
    """Every ply's arrays in global node numbers on every rank (``sides``), filled from the
    owners (:meth:`gather`) and given back to them (:meth:`give_back`, :meth:`add_back`).

    ``glob``: per ply the maps of ContactModel._setup_global ("n", "entries" (the global
    entries of the owned ones of rank 0, 1, …, concatenated), "own_e", "own_nodes", "mass",
    "area")."""

    def __init__(self, comm, plies, glob):
        self.comm = comm
        self.glob = glob
        self.owned = [st.ply.n_owned for st in plies]
        counts = np.array(comm.allgather(self.owned))          # (ranks, plies)
        self.counts = counts
        self.sides = []
        for g in glob:
            n = g["n"]
            self.sides.append(PairSide(np.zeros(3 * n), np.zeros(3 * n), np.zeros(3 * n),
                                       g["mass"], np.zeros(3 * n, dtype=np.bool_), g["area"],
                                       np.zeros(3 * n), np.zeros(n), np.zeros(n, dtype=np.uint8),
                                       np.zeros(n), np.zeros(n)))
        self._plans = {}
        self.clamps_gathered = False

    def _plan(self, fields):
        """For a tuple of fields: the message length of every rank, and per (ply, field) the
        positions in the received buffer of its values in the order of ``entries``."""
        if fields in self._plans:
            return self._plans[fields]
        per_rank = self.counts @ np.ones(len(self.owned), dtype=np.int64)      # nodes a rank
        width = sum(WIDTH[f] for f in fields)
        lengths = width * per_rank
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        where = {}
        for k in range(len(self.owned)):
            for f in fields:
                parts = []
                for r in range(self.counts.shape[0]):
                    off = starts[r]
                    for kk in range(len(self.owned)):
                        for ff in fields:
                            m = WIDTH[ff] * self.counts[r, kk]
                            if kk == k and ff == f:
                                parts.append(np.arange(off, off + m))
                            off += m
                where[k, f] = np.concatenate(parts).astype(np.int64)
        plan = (lengths, where)
        self._plans[fields] = plan
        return plan

    def gather(self, plies, fields, supported=None, pressed=None) -> None:
        """The owned entries of ``fields`` (of :data:`WIDTH`) of every ply into ``sides`` on
        every rank: one allgather. ``supported``, ``pressed``: the per-ply local arrays of
        those fields."""
        lengths, where = self._plan(tuple(fields))
        parts = []
        for k, st in enumerate(plies):
            n = self.owned[k]
            for f in fields:
                if f == "x":
                    parts.append(st.ply.x[:3 * n])
                elif f == "v":
                    parts.append(st.v[:3 * n])
                elif f == "v_old":
                    parts.append(st.v_old[:3 * n])
                elif f == "clamped":
                    parts.append(st.clamped[:3 * n].astype(float))
                elif f == "supported":
                    parts.append(supported[k][:n].astype(float))
                else:
                    parts.append(pressed[k][:n])
        mine = np.concatenate(parts) if parts else np.zeros(0)
        every = np.empty(int(lengths.sum()))
        self.comm.Allgatherv(mine, [every, lengths])
        for k, (g, side) in enumerate(zip(self.glob, self.sides)):
            e3 = g["entries"]
            nodes = e3[0::3] // 3
            for f in fields:
                vals = every[where[k, f]]
                if WIDTH[f] == 3:
                    getattr(side, f)[e3] = vals
                else:
                    getattr(side, f)[nodes] = vals

    def give_back(self, plies, fields, supported=None, pressed=None) -> None:
        """The owned entries of ``fields`` from ``sides`` into every ply's own arrays."""
        for k, (st, g, side) in enumerate(zip(plies, self.glob, self.sides)):
            n = self.owned[k]
            for f in fields:
                if f == "x":
                    st.ply.x[:3 * n] = side.x[g["own_e"]]
                elif f == "v":
                    st.v[:3 * n] = side.v[g["own_e"]]
                elif f == "supported":
                    supported[k][:n] = side.supported[g["own_nodes"]]
                elif f == "pressed":
                    pressed[k][:n] = side.pressed[g["own_nodes"]]
                else:
                    raise ValueError(f"give_back: {f}")

    def add_back(self, plies) -> None:
        """The pairs' forces and pressures of the owned nodes added to every ply's f_c and
        pressure, and zeroed in ``sides``."""
        for k, (st, g, side) in enumerate(zip(plies, self.glob, self.sides)):
            n = self.owned[k]
            st.f_c[:3 * n] += side.f[g["own_e"]]
            st.pressure[:n] += side.pressure[g["own_nodes"]]
            side.f[:] = 0.0
            side.pressure[:] = 0.0
