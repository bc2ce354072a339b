r"""The whole lattice of a distributed P1 ply on rank 0, and the per-step moves of its node
values between the ranks and rank 0: the parallel scheme of the implicit yarn tension
(docs/implicit-tension.md, "On several processes").

A yarn line crosses the partitions, and its tridiagonal solve is sequential along it. Rank 0
therefore holds every line whole: the ply's nodes in the *gathered numbering*, the owned nodes
of rank 0, then those of rank 1, … (each lattice node is owned by exactly one rank), and its
triangles likewise, the owned cells of rank 0, then rank 1, …. Built once
(:class:`LatticeGather`, collective): every rank sends the reference coordinates of its nodes
(owned first, then ghosts) and its owned cells in its local numbering; rank 0 numbers the owned
nodes in rank order and finds the gathered number of every rank's ghosts by their reference
coordinates (the P1 dofs sit at the lattice points).

Per step: :meth:`LatticeGather.gather` brings the 3 entries of every owned node to rank 0
(one ``Gatherv``), :meth:`LatticeGather.scatter` sends rank 0's values of the gathered array
back to their owners (one ``Scatterv``; :meth:`LatticeGather.scatter_two` two arrays in one
message); :meth:`LatticeGather.scatter_cells` sends values per owned cell. The ghosts are the caller's: the time loop's next ghost update brings them.

On one process the gathered numbering is the local one and the moves are copies.
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI
from scipy.spatial import cKDTree


def displacements(counts) -> np.ndarray:
    """Offsets of the per-rank blocks: 0, c₀, c₀ + c₁, …"""
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)


class LatticeGather:
    """The ply's lattice gathered on rank 0 (module docstring). On rank 0: ``points`` (N, 2)
    reference coordinates and ``cells`` (M, 3) in the gathered numbering; on every rank
    ``n_nodes`` = N and ``n_cells`` = M. ``X_local`` (n_local, 2) the reference coordinates
    of this rank's nodes (owned first), ``cells_local`` its owned cells (local node indices).
    Collective."""

    def __init__(self, comm, X_local, n_owned: int, cells_local, tol: float = 1e-9):
        self.comm = comm
        self.root = comm.rank == 0
        X_local = np.ascontiguousarray(np.asarray(X_local, dtype=float)[:, :2])
        cells_local = np.asarray(cells_local, dtype=np.int64)
        self.n_owned = int(n_owned)
        self.n_local_cells = len(cells_local)
        parts = comm.gather((X_local, self.n_owned, cells_local), root=0)
        self.points = self.cells = None
        counts = cell_counts = None
        err = None
        if self.root:
            counts = np.array([p[1] for p in parts], dtype=np.int64)
            cell_counts = np.array([len(p[2]) for p in parts], dtype=np.int64)
            self.points = np.concatenate([p[0][:p[1]] for p in parts])
            tree = cKDTree(self.points)
            cells = []
            for X, n, c in parts:
                dist, idx = tree.query(X) if len(X) else (np.zeros(0), np.zeros(0, np.int64))
                if len(X) and dist.max() > tol:
                    err = (f"implicit yarn tension: a node of the distributed ply is "
                           f"{dist.max():.3g} mm from every owned lattice point")
                    break
                cells.append(np.asarray(idx, dtype=np.int64)[c] if len(c) else
                             np.zeros((0, 3), np.int64))
            if err is None:
                self.cells = np.concatenate(cells)
        err = comm.bcast(err, root=0)
        if err:
            raise ValueError(err)
        counts, cell_counts = comm.bcast((counts, cell_counts), root=0)
        self.counts = counts
        self.cell_counts = cell_counts
        self.n_nodes = int(counts.sum())
        self.n_cells = int(cell_counts.sum())
        self._entries = (3 * counts, displacements(3 * counts))
        self._pairs = None           # rank 0: the entries of scatter_two's message, rank by rank

    def gather(self, owned, out) -> None:
        """Rank 0's ``out`` (3N,) ← every rank's ``owned`` (3 n_owned entries, node-major)
        (``out`` ignored elsewhere). Collective."""
        send = np.ascontiguousarray(owned[:3 * self.n_owned])
        if self.comm.size == 1:
            out[:] = send
            return
        recv = [out, self._entries, MPI.DOUBLE] if self.root else None
        self.comm.Gatherv(send, recv, root=0)

    def gather_bool(self, owned) -> np.ndarray | None:
        """Every rank's boolean ``owned`` entries (3 n_owned) on rank 0 (None elsewhere)."""
        out = np.zeros(3 * self.n_nodes, dtype=np.float64) if self.root else None
        self.gather(np.asarray(owned[:3 * self.n_owned], dtype=np.float64), out)
        return out.astype(np.bool_) if self.root else None

    def scatter(self, values, out) -> None:
        """Every rank's ``out[:3 n_owned]`` ← rank 0's ``values`` (3N,) of its owned nodes.
        Collective."""
        if self.comm.size == 1:
            out[:3 * self.n_owned] = values
            return
        recv = np.empty(3 * self.n_owned)
        send = [values, self._entries, MPI.DOUBLE] if self.root else None
        self.comm.Scatterv(send, recv, root=0)
        out[:3 * self.n_owned] = recv

    def scatter_two(self, a, b, out_a, out_b) -> None:
        """:meth:`scatter` of two arrays of rank 0 (3N each) in one message: every rank's
        ``out_a[:3 n_owned]``, ``out_b[:3 n_owned]`` ← its owned entries of ``a``, ``b``.
        Collective."""
        n3 = 3 * self.n_owned
        if self.comm.size == 1:
            out_a[:n3] = a
            out_b[:n3] = b
            return
        recv = np.empty(2 * n3)
        send = None
        if self.root:
            if self._pairs is None:
                N3 = 3 * self.n_nodes
                self._pairs = np.concatenate(
                    [np.concatenate([np.arange(o, o + c), N3 + np.arange(o, o + c)])
                     for c, o in zip(*self._entries)]).astype(np.int64)
            send = [np.concatenate([a, b])[self._pairs],
                    (2 * self._entries[0], 2 * self._entries[1]), MPI.DOUBLE]
        self.comm.Scatterv(send, recv, root=0)
        out_a[:n3] = recv[:n3]
        out_b[:n3] = recv[n3:]

    def scatter_cells(self, values) -> np.ndarray:
        """This rank's rows of rank 0's per-cell ``values`` (M, k) (its owned cells, in its
        order). Collective."""
        k = self.comm.bcast(values.shape[1] if self.root else None, root=0)
        out = np.empty((self.n_local_cells, k))
        if self.comm.size == 1:
            out[:] = values
            return out
        counts = k * self.cell_counts
        send = ([np.ascontiguousarray(values), (counts, displacements(counts)), MPI.DOUBLE]
                if self.root else None)
        self.comm.Scatterv(send, out, root=0)
        return out
