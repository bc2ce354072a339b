"""Sparse exchange of node values between the owner of a node and the ranks that need it
(for the parallel ply–ply contact, solver.ContactModel).

A rank evaluates the contact of its owned slave nodes against the master ply's triangles of
its Verlet list; it needs the positions and velocities of those triangles' nodes, most of
which it owns, a few of which (along the partition boundary) another rank owns. A
:class:`NodeExchange`, built once per Verlet-list build from the global node numbers a rank
needs, lists the nodes whose values go per step from their owners to it (x, v) and back to
the owners, summed there (the forces on them): O(nodes near the partition boundary) per step
instead of the whole ply.

Values are 3 per node, node-major (entries 3i, 3i+1, 3i+2 of node i), as the solver's x, v, f.

:func:`ghost_exchange` does dolfinx's own ghost updates (``scatter_forward``, ``scatter_reverse``
with add) of several Functions' arrays in one message: the step of a 4-ply stack made 16 of
those (positions and moments forward, membrane and bending forces reverse, per ply), and each
is a point where the faster rank waits for the slower; :func:`halo_exchange` does the same for
the contact halos of all ply pairs. Both are an :class:`EntryExchange`. A term with halo
nodes of its own (the P1 yarn bending's hinges read nodes other ranks own) lists its entries as
:class:`ExchangeLists`, and the solver sends them in the messages of the ghost updates
(``ghost_exchange(..., halos=...)``) instead of the term making two messages of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
from mpi4py import MPI


@dataclass
class NodeExchange:
    """Who sends which node to whom (the values move in :func:`halo_exchange`).

    send_local: local indices (owned nodes) this rank sends, grouped by destination rank
    (send_counts[r] nodes to rank r); recv_global: global indices of the nodes this rank
    receives, grouped by owner (recv_counts[r] nodes from rank r)."""

    comm: MPI.Comm
    send_local: np.ndarray
    send_counts: np.ndarray
    recv_global: np.ndarray
    recv_counts: np.ndarray


def build_exchange(comm, needed_global, owner, global_to_local) -> NodeExchange:
    """The exchange that brings this rank the nodes ``needed_global`` (global indices, any
    order, repeats allowed) it does not own. owner (n_global,): owning rank of every node;
    global_to_local (n_global,): this rank's local index of the nodes it owns (−1 elsewhere).
    Collective: every rank calls it."""
    needed = np.unique(np.asarray(needed_global, dtype=np.int64))
    needed = needed[owner[needed] != comm.rank]
    recv_global = needed[np.argsort(owner[needed], kind="stable")]
    recv_counts = np.bincount(owner[recv_global], minlength=comm.size).astype(np.int64)
    requested, send_counts = _ask_owners(comm, recv_global, recv_counts)
    send_local = global_to_local[requested]
    if (send_local < 0).any():
        raise RuntimeError("halo exchange: a node was requested from a rank that does not own it")
    return NodeExchange(comm, send_local, send_counts, recv_global, recv_counts)


def _ask_owners(comm, wanted, counts):
    """Tell each owner which of its global indices this rank wants: ``wanted`` grouped by
    owning rank, counts[r] of them owned by rank r. Returns (the indices the other ranks want
    of this one, grouped by asking rank in increasing order, each group in that rank's order;
    how many each rank asks). Collective."""
    asked_counts = np.empty(comm.size, dtype=np.int64)
    comm.Alltoall(counts, asked_counts)
    asked = np.empty(int(asked_counts.sum()), dtype=np.int64)
    comm.Alltoallv([wanted, (counts, _displacements(counts)), MPI.INT64_T],
                   [asked, (asked_counts, _displacements(asked_counts)), MPI.INT64_T])
    return asked, asked_counts


def _displacements(counts) -> np.ndarray:
    """Offsets of the per-rank blocks: 0, c₀, c₀ + c₁, …"""
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)


@dataclass
class EntryExchange:
    """Values sent between ranks, entry by entry, for a list of arrays, in one Alltoallv.

    Array a has an owner side ``sources[a]`` and a receiving side ``targets[a]`` (the same
    array for dolfinx ghosts; a ply's local array and its global-numbered copy for the contact
    halos). ``source_entries[a]`` / ``target_entries[a]``: the entries this rank sends as owner /
    receives, grouped by the other rank; ``source_pos[a]`` / ``target_pos[a]``: where they sit
    in the owner-side / receiving-side buffer, whose message to each rank holds array 0's
    entries, then array 1's, …:

    - :meth:`forward`:      targets[a][target entry] ← sources[a][source entry] on its owner
    - :meth:`reverse_add`:  sources[a][source entry] += Σᵣ targets[a]_r[target entry], the
      ranks r in increasing order; the receiving side keeps its values.

    On one rank there is nothing to exchange and both calls return at once."""

    comm: MPI.Comm
    sources: tuple
    source_entries: tuple
    source_pos: tuple
    targets: tuple
    target_entries: tuple
    target_pos: tuple
    source_buffer: np.ndarray
    target_buffer: np.ndarray
    source_spec: list = field(repr=False)
    target_spec: list = field(repr=False)

    def forward(self) -> None:
        """Owners' values to the receiving ranks (ghosts, halo nodes)."""
        if self.comm.size == 1 or not self.sources:
            return
        _pack(self.sources, self.source_entries, self.source_pos, self.source_buffer)
        self.comm.Alltoallv(self.source_spec, self.target_spec)
        _unpack(self.target_buffer, self.target_pos, self.targets, self.target_entries, False)

    def reverse_add(self) -> None:
        """The receiving ranks' values added into their owners' entries (assembled forces)."""
        if self.comm.size == 1 or not self.sources:
            return
        _pack(self.targets, self.target_entries, self.target_pos, self.target_buffer)
        self.comm.Alltoallv(self.target_spec, self.source_spec)
        _unpack(self.source_buffer, self.source_pos, self.sources, self.source_entries, True)


@numba.njit(cache=True)
def _pack(arrays, entries, pos, buffer):
    """buffer[pos[a][i]] = arrays[a][entries[a][i]] for every array a (one call for all)."""
    for a in range(len(arrays)):
        u, e, p = arrays[a], entries[a], pos[a]
        for i in range(e.size):
            buffer[p[i]] = u[e[i]]


@numba.njit(cache=True)
def _unpack(buffer, pos, arrays, entries, add):
    """arrays[a][entries[a][i]] = (or += with ``add``) buffer[pos[a][i]], i in order."""
    for a in range(len(arrays)):
        u, e, p = arrays[a], entries[a], pos[a]
        if add:
            for i in range(e.size):
                u[e[i]] += buffer[p[i]]
        else:
            for i in range(e.size):
                u[e[i]] = buffer[p[i]]


@dataclass
class ExchangeLists:
    """The arguments of :func:`entry_exchange` before the exchange is made: for each array a,
    the owner-side array ``sources[a]``, the entries it sends (``source_entries[a]``, grouped
    by the receiving rank) and their number per rank (``source_counts[a]``), and the same of
    the receiving side (``targets``, ``target_entries``, ``target_counts``). Lists of several
    terms and plies are joined with ``+`` and sent as one message (:func:`exchange_of`)."""

    sources: list
    source_entries: list
    source_counts: list
    targets: list
    target_entries: list
    target_counts: list

    def __add__(self, other: "ExchangeLists") -> "ExchangeLists":
        return ExchangeLists(*(a + b for a, b in zip(self.lists(), other.lists())))

    def lists(self) -> tuple:
        return (list(self.sources), list(self.source_entries), list(self.source_counts),
                list(self.targets), list(self.target_entries), list(self.target_counts))


def no_exchange() -> ExchangeLists:
    """Lists of no array (the start of a sum of them)."""
    return ExchangeLists([], [], [], [], [], [])


def exchange_of(comm, lists: ExchangeLists) -> EntryExchange:
    """The :class:`EntryExchange` of all the arrays of ``lists``, one message each way."""
    return entry_exchange(comm, *lists.lists())


def entry_exchange(comm, sources, source_entries, source_counts, targets, target_entries,
                   target_counts) -> EntryExchange:
    """The :class:`EntryExchange` of the arrays; ``*_counts[a][r]``: the entries of array a
    shared with rank r (those of ``*_entries[a]`` are grouped by r in increasing order)."""
    for u in list(sources) + list(targets):
        if not (isinstance(u, np.ndarray) and u.ndim == 1 and u.dtype == np.float64
                and u.flags.c_contiguous and u.flags.writeable):
            raise TypeError("entry_exchange: every array must be a writeable contiguous 1-D "
                            "float64 array (one numba call packs them all)")
    source_pos, source_buffer, source_spec = _buffer_layout(source_counts, comm.size)
    target_pos, target_buffer, target_spec = _buffer_layout(target_counts, comm.size)
    return EntryExchange(comm, tuple(sources), _indices(source_entries), _indices(source_pos),
                         tuple(targets), _indices(target_entries), _indices(target_pos),
                         source_buffer, target_buffer, source_spec, target_spec)


def _indices(arrays) -> tuple:
    """A tuple of int64 index arrays (the numba loops take one tuple per kind)."""
    return tuple(np.ascontiguousarray(a, dtype=np.int64) for a in arrays)


def halo_exchange(halos, local_arrays, global_arrays) -> EntryExchange:
    """The exchanges of several :class:`NodeExchange` (one per ply pair) as one message:
    halos[h] moves the nodes of local_arrays[h][j] (owner side) into global_arrays[h][j]
    (the global-numbered copy that reads them); ``forward`` brings the values to the ranks
    that read them, ``reverse_add`` sums their values (the forces) back into the owners'."""
    comm = halos[0].comm
    sources, s_entries, s_counts, targets, t_entries, t_counts = [], [], [], [], [], []
    for h, locs, globs in zip(halos, local_arrays, global_arrays):
        for loc, glob in zip(locs, globs):
            sources.append(loc)
            s_entries.append(block_entries(h.send_local, 3))
            s_counts.append(3 * h.send_counts)
            targets.append(glob)
            t_entries.append(block_entries(h.recv_global, 3))
            t_counts.append(3 * h.recv_counts)
    return entry_exchange(comm, sources, s_entries, s_counts, targets, t_entries, t_counts)


def ghost_exchange(comm, functions, halos=()) -> EntryExchange:
    """dolfinx's ghost updates of the arrays of ``functions`` (Functions on ``comm``, any
    spaces) as one :class:`EntryExchange` (:func:`ghost_lists`), with the entries of the
    :class:`ExchangeLists` ``halos`` (the terms' own halo nodes) in the same message.
    Collective."""
    return exchange_of(comm, sum(halos, ghost_lists(comm, functions)))


def ghost_lists(comm, functions) -> ExchangeLists:
    """dolfinx's ghost updates of the arrays of ``functions`` as :class:`ExchangeLists`,
    owned entries as sources and ghost entries as targets of the same array:

    - ``forward``:      u[ghost] ← u[owner's block]           (dolfinx ``scatter_forward``)
    - ``reverse_add``:  u[owned] += Σᵣ u_r[ghost of it on r]  (``scatter_reverse``, add);
      ghost entries keep their values, as with dolfinx.

    Collective: every rank calls it with its Functions in the same order. Each owner learns
    which of its blocks every other rank ghosts, in that rank's order (ghosts sorted by
    owner), so both sides of a message list the same entries in the same order."""
    from fenicsx_drape import compat
    size = comm.size
    arrays, owned_e, ghost_e, owned_n, ghost_n = [], [], [], [], []
    for fn in functions:
        n_own, bs, ghosts, owners, start = compat.ghost_layout(fn.function_space)
        u = fn.x.array
        if u.size != bs * (n_own + ghosts.size):
            raise RuntimeError(f"ghost_exchange: {fn.name} holds {u.size} values, its space "
                               f"{bs * (n_own + ghosts.size)}")
        order = np.argsort(owners, kind="stable")
        g_counts = np.bincount(owners, minlength=size).astype(np.int64)
        requested, o_counts = _ask_owners(comm, np.ascontiguousarray(ghosts[order]), g_counts)
        blocks = requested - start
        if blocks.size and (blocks.min() < 0 or blocks.max() >= n_own):
            raise RuntimeError(f"ghost_exchange: {fn.name}: a rank ghosts a block this rank "
                               "does not own")
        arrays.append(u)
        owned_e.append(block_entries(blocks, bs))
        ghost_e.append(block_entries(n_own + order, bs))
        owned_n.append(bs * o_counts)
        ghost_n.append(bs * g_counts)
    return ExchangeLists(arrays, owned_e, owned_n, list(arrays), ghost_e, ghost_n)


def block_entries(blocks, bs) -> np.ndarray:
    """The array entries bs·b + c (c < bs) of the blocks b, block after block."""
    return (bs * np.asarray(blocks, dtype=np.int64)[:, None] + np.arange(bs)).ravel()


def _buffer_layout(counts, size):
    """counts[a][r]: entries of array a shared with rank r. The message of rank r holds array
    0's entries, then array 1's, …: (per array, each entry's position in the buffer; the
    buffer; its MPI spec)."""
    counts = np.array(counts, dtype=np.int64).reshape(len(counts), size)   # (arrays, ranks)
    per_rank = counts.sum(axis=0)
    start = _displacements(per_rank) + np.cumsum(counts, axis=0) - counts  # (arrays, ranks)
    pos = []
    for a in range(counts.shape[0]):
        rank = np.repeat(np.arange(counts.shape[1]), counts[a])
        first = np.cumsum(counts[a]) - counts[a]          # entry offsets of each rank in a
        pos.append(start[a][rank] + np.arange(rank.size) - first[rank])
    buffer = np.zeros(int(per_rank.sum()))
    return pos, buffer, [buffer, (per_rank, _displacements(per_rank)), MPI.DOUBLE]
