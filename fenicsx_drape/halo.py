"""Sparse exchange of node values between the owner of a node and the ranks that need it
(issue 5: the parallel ply–ply contact, solver.ContactModel).

A rank evaluates the contact of its owned slave nodes against the master ply's triangles of
its Verlet list; it needs the positions and velocities of those triangles' nodes, most of
which it owns, a few of which (along the partition boundary) another rank owns. A
:class:`NodeExchange`, built once per Verlet-list build from the global node numbers a rank
needs, sends per step only those nodes' values from their owners (``gather``) and the forces
on them back, summed at the owner (``add_back``): O(nodes near the partition boundary) per
step instead of the whole ply.

Values are 3 per node, node-major (entries 3i, 3i+1, 3i+2 of node i), as the solver's x, v, f.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
from mpi4py import MPI


@dataclass
class NodeExchange:
    """Who sends which node to whom.

    send_local: local indices (owned nodes) this rank sends, grouped by destination rank
    (send_counts[r] nodes to rank r); recv_global: global indices of the nodes this rank
    receives, grouped by owner (recv_counts[r] nodes from rank r). The message buffers are
    made at the first exchange of each width and reused: no allocation per step."""

    comm: MPI.Comm
    send_local: np.ndarray
    send_counts: np.ndarray
    recv_global: np.ndarray
    recv_counts: np.ndarray
    _buffers: dict = field(default_factory=dict, repr=False)

    def _messages(self, key, n_send, send_counts, n_recv, recv_counts, width):
        """(send, recv, send spec, recv spec) buffers of ``width`` values per node, cached."""
        if key not in self._buffers:
            send = np.empty((n_send, width))
            recv = np.empty((n_recv, width))
            sc, rc = send_counts * width, recv_counts * width
            self._buffers[key] = (send, recv, [send, (sc, _displacements(sc)), MPI.DOUBLE],
                                  [recv, (rc, _displacements(rc)), MPI.DOUBLE])
        return self._buffers[key]

    def gather(self, local_arrays, global_arrays) -> None:
        """Owner → needing rank: for each (local, global) pair of arrays, the received nodes'
        entries of the global-numbered array are set to the owner's values of its local one."""
        width = 3 * len(local_arrays)
        send, recv, s_spec, r_spec = self._messages(
            ("gather", width), self.send_local.size, self.send_counts, self.recv_global.size,
            self.recv_counts, width)
        for j, a in enumerate(local_arrays):
            _pack(a, self.send_local, send, 3 * j)
        self.comm.Alltoallv(s_spec, r_spec)
        for j, g in enumerate(global_arrays):
            _unpack(recv, 3 * j, self.recv_global, g)

    def add_back(self, global_array, local_array) -> None:
        """Needing rank → owner: the received nodes' entries of ``global_array`` (forces
        computed here on nodes another rank owns) are added to the owner's ``local_array``,
        summed over the ranks in rank order."""
        send, recv, s_spec, r_spec = self._messages(
            ("add_back", 3), self.recv_global.size, self.recv_counts, self.send_local.size,
            self.send_counts, 3)
        _pack(global_array, self.recv_global, send, 0)
        self.comm.Alltoallv(s_spec, r_spec)
        _add(recv, self.send_local, local_array)


@numba.njit(cache=True)
def _pack(values, nodes, out, col):
    """out[i, col:col+3] = the 3 values of node nodes[i]."""
    for i in range(nodes.size):
        for c in range(3):
            out[i, col + c] = values[3 * nodes[i] + c]


@numba.njit(cache=True)
def _unpack(buf, col, nodes, values):
    """The 3 values of node nodes[i] = buf[i, col:col+3]."""
    for i in range(nodes.size):
        for c in range(3):
            values[3 * nodes[i] + c] = buf[i, col + c]


@numba.njit(cache=True)
def _add(buf, nodes, values):
    """values of node nodes[i] += buf[i] in row order (a node sent by several ranks gets their
    sums in rank order)."""
    for i in range(nodes.size):
        for c in range(3):
            values[3 * nodes[i] + c] += buf[i, c]


def build_exchange(comm, needed_global, owner, global_to_local) -> NodeExchange:
    """The exchange that brings this rank the nodes ``needed_global`` (global indices, any
    order, repeats allowed) it does not own. owner (n_global,): owning rank of every node;
    global_to_local (n_global,): this rank's local index of the nodes it owns (−1 elsewhere).
    Collective: every rank calls it."""
    needed = np.unique(np.asarray(needed_global, dtype=np.int64))
    needed = needed[owner[needed] != comm.rank]
    recv_global = needed[np.argsort(owner[needed], kind="stable")]
    recv_counts = np.bincount(owner[recv_global], minlength=comm.size).astype(np.int64)
    send_counts = np.empty(comm.size, dtype=np.int64)
    comm.Alltoall(recv_counts, send_counts)
    requested = np.empty(int(send_counts.sum()), dtype=np.int64)
    comm.Alltoallv([recv_global, (recv_counts, _displacements(recv_counts)), MPI.INT64_T],
                   [requested, (send_counts, _displacements(send_counts)), MPI.INT64_T])
    send_local = global_to_local[requested]
    if (send_local < 0).any():
        raise RuntimeError("halo exchange: a node was requested from a rank that does not own it")
    return NodeExchange(comm, send_local, send_counts, recv_global, recv_counts)


def _displacements(counts) -> np.ndarray:
    """Offsets of the per-rank blocks: 0, c₀, c₀ + c₁, …"""
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
