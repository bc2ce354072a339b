"""Every dolfinx- and numba-version-specific call of fenicsx-drape, and nothing else.

Debian 12 ships dolfinx 0.5.2 and numba 0.56.4, Debian 13 ships dolfinx 0.9.0 and numba
0.61.2. The rest of the package calls only the functions below (or API that is identical on
both versions), so porting to another release means editing this one file. The facts used here
are recorded, with the pitfalls, in docs/dolfinx-versions.md; each function says which ones it
relies on. The numba part (:func:`fix_numba_inline_copies`, :func:`lock_numba_cache_saves`)
runs when the package is imported, before any kernel compiles.
"""

from __future__ import annotations

import copy
import fcntl
import itertools
import os

import numba
import numba.core.caching
import numba.core.inline_closurecall
import numba.core.ir
import numpy as np
import basix
import ufl
import dolfinx
from dolfinx import fem, io, la, mesh as dmesh

DOLFINX_VERSION: str = dolfinx.__version__
_MAJOR_MINOR = tuple(int(p) for p in DOLFINX_VERSION.split(".")[:2])
#: True on dolfinx >= 0.9 (Debian 13), False on 0.5.x (Debian 12).
NEW_API: bool = _MAJOR_MINOR >= (0, 9)
if _MAJOR_MINOR < (0, 5) or (0, 5) < _MAJOR_MINOR < (0, 9):
    raise ImportError(
        f"fenicsx-drape supports dolfinx 0.5.2 (Debian 12) and 0.9.0 (Debian 13), found {DOLFINX_VERSION}")


# --- numba -------------------------------------------------------------------------------------

NUMBA_VERSION: tuple = tuple(int(p) for p in numba.__version__.split(".")[:2])


class _BlockMemoDeepcopy:
    """``copy`` as seen by numba < 0.59's inliner, with statements copied once per block.

    numba 0.56–0.58 copy the IR of a function inlined with ``inline="always"`` block by block,
    then again statement by statement, each statement with a fresh memo: every copy of a
    statement copies the whole scope of the callee with it, so one inlined call costs
    (statements × variables) and a kernel built of nested helpers compiles for minutes (numba
    issue #8989; numba 0.59 copies each block once, PR #8990). Here a statement asked for just
    after its block was copied is the copy made with the block, which is what numba 0.59's
    ``copy_ir`` returns; anything else is an ordinary ``copy.deepcopy``. (numba kept the
    statement copies until 0.59 for its object-mode fallback, which 0.59 removed; the kernels
    here are all ``njit``, nopython only.)
    """

    def __init__(self):
        self._block_memo: dict = {}

    def deepcopy(self, x, memo=None):
        if memo is None:
            if isinstance(x, numba.core.ir.Block):
                self._block_memo = {}
                return copy.deepcopy(x, self._block_memo)
            done = self._block_memo.get(id(x))
            if done is not None:
                return done
        return copy.deepcopy(x, memo)

    def __getattr__(self, name):
        return getattr(copy, name)


def fix_numba_inline_copies() -> bool:
    """Give numba < 0.59 (Debian 12) numba 0.59's single copy of an inlined function's IR
    (:class:`_BlockMemoDeepcopy`). The results are the same (the 4-ply demo's state after its
    first steps bit for bit; the machine code differs in register allocation); its kernels
    compile in ≈ 15 s instead of ≈ 160 s (measured on numba 0.56.4, cold cache). Returns True
    if the fix is in place (False on numba ≥ 0.59, which does not need it)."""
    icc = numba.core.inline_closurecall
    if NUMBA_VERSION >= (0, 59):
        return False
    if not isinstance(icc.copy, _BlockMemoDeepcopy):
        icc.copy = _BlockMemoDeepcopy()
    return True


fix_numba_inline_copies()


def _locked_cache_save(self, key, data):
    """numba's ``IndexDataCacheFile.save`` with the cache directory locked (``fcntl.flock``)
    from reading the index to writing it, and the data file written before the index names it.

    numba (0.56 and 0.61 alike) saves an overload by reading the function's index, taking the
    first data file name ``<function>.<i>.nbc`` not in it, writing the index, then the data.
    Two processes that compile the same function for two signatures at once (two pytest-xdist
    workers, two MPI ranks on a cold cache) both read the empty index and both take ``.1.nbc``:
    the last index written lists one signature and the last data written may hold the other's
    machine code. A later process that loads that entry runs code compiled for other argument
    types (numba issue #4807): wrong results or a crash, in whichever kernel calls it. Under
    the lock each saver sees the entries of the savers before it, so every signature gets a
    file of its own; a reader never sees an index entry whose data is not yet written.
    Where the lock file cannot be made (a read-only cache directory), numba's own order."""
    try:
        fd = os.open(os.path.join(self._cache_path, "fenicsx-drape-numba-cache.lock"),
                     os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        return _NUMBA_CACHE_SAVE(self, key, data)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        overloads = self._load_index()
        data_name = overloads.get(key)
        if data_name is None:
            taken = set(overloads.values())
            data_name = next(name for name in map(self._data_name, itertools.count(1))
                             if name not in taken)
            self._save_data(data_name, data)
            overloads[key] = data_name
            self._save_index(overloads)
        else:                    # the same signature again: its file replaced (atomically)
            self._save_data(data_name, data)
    finally:
        os.close(fd)             # releases the lock


# numba's own save (kept on the function, so that importing this module again finds it)
_NUMBA_CACHE_SAVE = getattr(numba.core.caching.IndexDataCacheFile.save, "numba_save",
                            numba.core.caching.IndexDataCacheFile.save)
_locked_cache_save.numba_save = _NUMBA_CACHE_SAVE


def lock_numba_cache_saves() -> None:
    """Install :func:`_locked_cache_save` as numba's cache save (once; the package does it on
    import, before any kernel compiles)."""
    numba.core.caching.IndexDataCacheFile.save = _locked_cache_save


lock_numba_cache_saves()


# --- meshes -----------------------------------------------------------------------------------

def create_ply_mesh(comm, points: np.ndarray, cells: np.ndarray):
    """Distributed 2D triangle mesh (P1 geometry) from numpy arrays given on rank 0.

    Other ranks pass empty arrays. Ghost mode is ``shared_facet`` so that interior-facet (dS)
    integrals see both cells of a facet on a process boundary (docs/dolfinx-versions.md, pitfall 1).

    In parallel every ply is cut the same way, by position: the cells in order of their
    centroid's x (then y) split into equal runs (:func:`geometric_cell_order`), so that the
    plies of a stack, each on its own lattice, share their partition boundaries and a rank's
    nodes lie over the nodes of the neighbouring plies that it owns too (the ply–ply contact
    then exchanges only the nodes near the cut, solver.ContactModel). Repeatable, unlike the
    default partitioners.
    """
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    cells = np.ascontiguousarray(cells, dtype=np.int64).reshape(-1, 3)
    order = None
    if comm.size > 1:
        order = comm.bcast(geometric_cell_order(points, cells) if comm.rank == 0 else None,
                           root=0)
    if NEW_API:
        import basix.ufl
        domain = ufl.Mesh(basix.ufl.element("Lagrange", "triangle", 1, shape=(2,)))
        if comm.size == 1:
            partitioner = dmesh.create_cell_partitioner(dmesh.GhostMode.shared_facet)
        else:
            # the default partition is not repeatable either (seen on Debian 13: restarts on
            # 2 ranks refused): the same reverse Cuthill–McKee strips as on 0.5, with the
            # facet neighbours' ranks as ghosts (shared_facet)
            def partitioner(comm_, nparts, cell_types, cells_):
                return _repeatable_cell_partitioner_09(comm_, nparts, cell_types, cells_, order)
        return dmesh.create_mesh(comm, cells, points, domain, partitioner=partitioner)
    domain = ufl.Mesh(ufl.VectorElement("Lagrange", ufl.Cell("triangle", geometric_dimension=2), 1))
    # the default (PT-Scotch) partition differs from run to run on the same rank count (seen on
    # Debian 12): a deterministic one makes parallel runs repeatable and checkpoints restartable
    def graph_partitioner(comm_, nparts, graph, ghosting):
        return _repeatable_partitioner(comm_, nparts, graph, ghosting, order)
    partitioner = dmesh.create_cell_partitioner(graph_partitioner)
    return dmesh.create_mesh(comm, cells, points, domain, ghost_mode=dmesh.GhostMode.shared_facet,
                             partitioner=partitioner)


def geometric_cell_order(points, cells) -> np.ndarray:
    """The cells sorted by the x, then y, of their centroids (ties by index): cut into equal
    runs this gives slabs across x with the same boundaries for plies of the same outline."""
    c = points[cells].mean(axis=1)
    return np.lexsort((np.arange(cells.shape[0]), np.round(c[:, 1], 9), np.round(c[:, 0], 9)))


def _cell_parts(n, nparts, order, A):
    """Part of every cell: ``order`` (or, without one, reverse Cuthill–McKee of the dual graph
    A) cut into ``nparts`` equal runs."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    if order is None or len(order) != n:
        order = reverse_cuthill_mckee(A, symmetric_mode=True)
    part = np.empty(n, dtype=np.int32)
    part[order] = (np.arange(n, dtype=np.int64) * nparts // max(n, 1)).astype(np.int32)
    return part


def _repeatable_cell_partitioner_09(comm, nparts, cell_types, cells, order=None):
    """dolfinx 0.9 cell partitioner (called on every rank with its input cells): destinations of
    each local cell, owner first, then the other ranks of its facet neighbours (shared_facet
    ghosts), from reverse Cuthill–McKee strips of the cells' facet-dual graph (gathered)."""
    from dolfinx import graph as dgraph
    from scipy.sparse import csr_matrix

    local = np.asarray(cells[0], dtype=np.int64).reshape(-1, 3)
    counts = comm.allgather(local.shape[0])
    start = int(sum(counts[:comm.rank]))
    tri = np.concatenate(comm.allgather(local)).reshape(-1, 3)
    n = tri.shape[0]
    edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(n), 3)
    order_e = np.lexsort((edges[:, 1], edges[:, 0]))
    e, o = edges[order_e], owner[order_e]
    same = np.all(e[1:] == e[:-1], axis=1)
    a, b = o[:-1][same], o[1:][same]
    A = csr_matrix((np.ones(2 * a.size, dtype=np.int8), (np.r_[a, b], np.r_[b, a])), shape=(n, n))
    part = _cell_parts(n, nparts, order, A)
    dest, offs = [], [0]
    for i in range(start, start + local.shape[0]):
        own = int(part[i])
        dest += [own] + sorted(set(part[A.indices[A.indptr[i]:A.indptr[i + 1]]].tolist()) - {own})
        offs.append(len(dest))
    return dgraph.adjacencylist(np.asarray(dest, dtype=np.int32), np.asarray(offs, dtype=np.int32))


def _repeatable_partitioner(comm, nparts, graph, ghosting, order=None):
    """A graph partitioner with the same answer every time (dolfinx 0.5 signature): the cells in
    reverse Cuthill–McKee order of the (gathered) dual graph cut into ``nparts`` equal runs;
    with ghosting, every cell also goes to the parts of its facet neighbours. Compact strips,
    fine for the few ranks these runs use. (dolfinx 0.9: `_repeatable_cell_partitioner_09`.)"""
    from scipy.sparse import csr_matrix

    offsets = np.asarray(graph.offsets, dtype=np.int64)
    links = np.asarray(graph.array, dtype=np.int64)
    n_local = offsets.size - 1
    counts = comm.allgather(n_local)
    start = int(sum(counts[:comm.rank]))
    degrees = np.concatenate(comm.allgather(np.diff(offsets)))
    all_links = np.concatenate(comm.allgather(links))
    n = int(degrees.size)
    rows = np.repeat(np.arange(n), degrees)
    A = csr_matrix((np.ones(all_links.size, dtype=np.int8), (rows, all_links)), shape=(n, n))
    part = _cell_parts(n, nparts, order, A)
    dest, offs = [], [0]
    for i in range(start, start + n_local):
        own = int(part[i])
        d = [own]
        if ghosting:
            d += sorted(set(part[A.indices[A.indptr[i]:A.indptr[i + 1]]].tolist()) - {own})
        dest += d
        offs.append(len(dest))
    return dolfinx.cpp.graph.AdjacencyList_int32(np.asarray(dest, dtype=np.int32),
                                                 np.asarray(offs, dtype=np.int32))


def num_owned_cells(msh) -> int:
    return msh.topology.index_map(msh.topology.dim).size_local


def geometry_cell_nodes(msh) -> np.ndarray:
    """(num_cells, 3) indices into ``msh.geometry.x`` of each triangle's vertices."""
    dm = msh.geometry.dofmap
    if NEW_API:
        return np.asarray(dm).reshape(-1, 3)
    return dm.array.reshape(-1, 3)


def exterior_facets(msh) -> np.ndarray:
    """Local indices of the boundary edges of the ply."""
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim - 1, tdim)
    return dmesh.exterior_facet_indices(msh.topology)


# --- function spaces ---------------------------------------------------------------------------

def position_space(msh, degree: int):
    """Lagrange space of degree ``degree`` with 3 components on the 2D reference mesh."""
    if NEW_API:
        return fem.functionspace(msh, ("Lagrange", degree, (3,)))
    return fem.VectorFunctionSpace(msh, ("Lagrange", degree), dim=3)


def dg0_space(msh, components: int = 1):
    """Cell-wise constant space (scalar or ``components``-vector), for output fields."""
    if NEW_API:
        if components == 1:
            return fem.functionspace(msh, ("DG", 0))
        return fem.functionspace(msh, ("DG", 0, (components,)))
    if components == 1:
        return fem.FunctionSpace(msh, ("DG", 0))
    return fem.VectorFunctionSpace(msh, ("DG", 0), dim=components)


def quadrature_space(msh, degree: int, components: int):
    """Quadrature space with ``components`` values per point (default scheme, given degree).

    Symmetric 2x2 tensors are stored as 3-vectors (s11, s22, s12) and rebuilt with
    ``ufl.as_matrix``: 0.5.2's ``symmetry=True`` is broken (docs/dolfinx-versions.md, pitfall 2).
    """
    if NEW_API:
        import basix.ufl
        el = basix.ufl.quadrature_element("triangle", value_shape=(components,), scheme="default",
                                          degree=degree)
        return fem.functionspace(msh, el)
    el = ufl.VectorElement("Quadrature", msh.ufl_cell(), degree, dim=components, quad_scheme="default")
    return fem.FunctionSpace(msh, el)


def cell_dofs(V) -> np.ndarray:
    """(num_cells, dofs_per_cell) block-dof indices of every local cell (owned, then ghost)."""
    dl = V.dofmap.list
    if NEW_API:
        return np.asarray(dl)
    return dl.array.reshape(V.mesh.topology.index_map(2).size_local
                            + V.mesh.topology.index_map(2).num_ghosts, -1)


def num_owned_dofs(V) -> int:
    """Number of owned blocks (nodes) of ``V`` on this rank."""
    return V.dofmap.index_map.size_local


def ghost_layout(V):
    """How ``V``'s local array is shared between ranks: (n_owned blocks, block size, global
    block index of each ghost, owning rank of each ghost, first global index owned here).
    The array of a Function on V holds bs·(n_owned + n_ghosts) values, owned blocks first.
    (The same IndexMap attributes on 0.5.2 and 0.9.)"""
    imap = V.dofmap.index_map
    return (int(imap.size_local), int(V.dofmap.index_map_bs),
            np.asarray(imap.ghosts, dtype=np.int64), np.asarray(imap.owners, dtype=np.int64),
            int(imap.local_range[0]))


# --- reference element data (basix) ------------------------------------------------------------

def quadrature_rule(degree: int):
    """Points (n, 2) and weights (n,) of basix's default triangle rule of ``degree``.

    The same rule is used by the quadrature spaces above (``scheme="default"``).
    """
    pts, wts = basix.make_quadrature(basix.CellType.triangle, degree)
    return np.asarray(pts, dtype=np.float64), np.asarray(wts, dtype=np.float64)


def lagrange_tabulate(degree: int, points: np.ndarray, nderiv: int = 1) -> np.ndarray:
    """Lagrange basis on the reference triangle: array (1+2*nderiv..., npts, ndofs).

    dolfinx uses the same element, so the local dof order matches ``cell_dofs``. For degree 1
    and 2 every Lagrange variant has the same nodes (vertices and edge midpoints).
    """
    el = basix.create_element(basix.ElementFamily.P, basix.CellType.triangle, degree,
                              basix.LagrangeVariant.equispaced)
    tab = el.tabulate(nderiv, np.ascontiguousarray(points, dtype=np.float64))
    return np.asarray(tab)[..., 0]


# --- forms and expressions ---------------------------------------------------------------------

def eval_expression(expr, points: np.ndarray, msh, cells: np.ndarray) -> np.ndarray:
    """Evaluate a UFL expression at reference ``points`` of ``cells``: (num_cells, npts*size)."""
    e = fem.Expression(expr, points)
    if NEW_API:
        return e.eval(msh, cells)
    return e.eval(cells)


def scatter_reverse_add(u) -> None:
    """Add ghost contributions of ``u`` (a Function) into the owning process's entries."""
    if NEW_API:
        u.x.scatter_reverse(la.InsertMode.add)
    else:
        u.x.scatter_reverse(la.ScatterMode.add)


def scatter_forward(u) -> None:
    """Copy owned values of ``u`` (a Function) to the ghost copies on other processes."""
    u.x.scatter_forward()


def write_xdmf_function(xdmf: io.XDMFFile, u, t: float) -> None:
    """Write a P1 or DG0 function to an open XDMF file (same call on both versions)."""
    xdmf.write_function(u, t)


def xdmf_writes_dg0_vectors_per_cell() -> bool:
    """Whether ``XDMFFile.write_function`` writes a DG0 *vector* function as cell data (one
    value per cell, ``Center="Cell"``): 0.9 does. 0.5.2 writes it at the mesh nodes
    (``Center="Node"``), each node with the value of the last cell holding it that the writer
    visited, so the file depends on the partition; a DG0 scalar is cell data on both."""
    return NEW_API


def boundary_nodes(V) -> np.ndarray:
    """Local node (block) indices of ``V`` on the ply's boundary edges."""
    facets = exterior_facets(V.mesh)
    return np.asarray(fem.locate_dofs_topological(V, V.mesh.topology.dim - 1, facets),
                      dtype=np.int64)


def interpolate(u_to, u_from) -> None:
    """u_to ← interpolation of u_from (same mesh, e.g. P2 positions to P1 for output)."""
    u_to.interpolate(u_from)


# --- bending (added by the bending work) ---

def dg_space(msh, degree: int, components: int):
    """Discontinuous Lagrange space of ``degree`` with ``components`` values per node
    (bending: the 3-component facet moment field usable in dS integrals); scalar if 1."""
    if NEW_API:
        if components == 1:
            return fem.functionspace(msh, ("DG", degree))
        return fem.functionspace(msh, ("DG", degree, (components,)))
    if components == 1:
        return fem.FunctionSpace(msh, ("DG", degree))
    return fem.VectorFunctionSpace(msh, ("DG", degree), dim=components)


# --- bending numba kernel (facet topology, added by the bending-kernel work) ---

def facet_cell_topology(msh):
    """Facet–cell topology of the local mesh (owned and ghost cells) for hand-written facet loops.

    Returns ``(f2c_offsets, f2c_cells, c2f, n_owned_facets)``: the facet → cell adjacency as
    offsets/array (in dolfinx's order: its first cell is the '+' side of dS integrals), the
    cell → facet array (n_cells, 3) in the reference cell's facet order (local facet i is
    opposite vertex i) and the number of facets owned by this rank (indices below it). dolfinx
    assembles dS over the owned facets with two cells and tagged ds over the owned facets with
    one cell (0.5.2 Form::set_domains, 0.9 compute_integration_domains); the same on both.
    """
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim - 1, tdim)
    msh.topology.create_connectivity(tdim, tdim - 1)
    f2c = msh.topology.connectivity(tdim - 1, tdim)
    c2f = msh.topology.connectivity(tdim, tdim - 1)
    return (np.asarray(f2c.offsets, dtype=np.int64), np.asarray(f2c.array, dtype=np.int64),
            np.asarray(c2f.array, dtype=np.int64).reshape(-1, 3),
            int(msh.topology.index_map(tdim - 1).size_local))


def facet_midpoints(msh, facets: np.ndarray) -> np.ndarray:
    """Midpoints (n, 3) of the given local facets (a check of the facet numbering)."""
    return np.asarray(dmesh.compute_midpoints(msh, msh.topology.dim - 1,
                                              np.asarray(facets, dtype=np.int32)))


def facet_quadrature_rule(degree: int):
    """Points (n,) on [0, 1] and weights (n,) of basix's default interval rule of ``degree``:
    the rule FFCx uses for facet integrals (ds, dS) of that degree on triangles."""
    pts, wts = basix.make_quadrature(basix.CellType.interval, degree)
    return np.asarray(pts, dtype=np.float64)[:, 0], np.asarray(wts, dtype=np.float64)
