r"""The yarn-bending hinges of a P1 ply, built once on the whole lattice and shared out to the
ranks (docs/method.md §4c).

Rank 0 holds the reference lattice (points, cells) before it is distributed. There it finds the
warp and weft lines (:func:`fenicsx_drape.model.yarn_lines.yarn_lines`), their interior hinges,
the hinges at the line ends held by a ``slope = "clamped"`` clamp (with their virtual nodes,
each moved by the clamp that holds its line end), the line ends of every edge moment and the
stable-step bound of all hinges (:func:`~fenicsx_drape.physics.yarn_bending.
chain_eigenvalue_bound`, with the P1 lumped mass ρ_A Σ_{T ∋ i} |T|/3). All of it, in the
lattice's own node numbering, is broadcast.

Every rank then finds the lattice number of each of its nodes by its reference coordinates
(the P1 dofs sit at the lattice points), learns which rank owns every lattice node, and keeps
the hinges whose centre node it owns and the moment ends whose end node it owns. The other
nodes those read (line neighbours and cross-chord ends on another rank: dolfinx's ghost layer
of shared facets need not hold them) are its *halo*, exchanged by the term itself
(:class:`~fenicsx_drape.physics.yarn_bending.HaloSpec`). Local numbering of the hinge tables:
owned node i → i; virtual node j → n_owned + j; halo node k → n_owned + n_virtual + k.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from fenicsx_drape.halo import build_exchange
from fenicsx_drape.model.yarn_lines import (Hinges, cross_chords, end_hinges, hinge_width,
                                            line_ends, nodal_areas, yarn_hinges, yarn_lines)
from fenicsx_drape.physics.yarn_bending import (FAMILY_SIGN, HaloSpec, HingeData, MomentEnds,
                                                chain_eigenvalue_bound)

#: tolerance of the clamp and edge-moment boxes (mm), as model.build's node selection
BOX_TOL = 1e-9


@dataclass
class NodeSet:
    """A clamp's or an edge moment's node selection on the lattice: a box {xmin, xmax, ymin,
    ymax} (missing keys: unbounded) and/or every boundary node."""

    name: str
    box: dict | None = None
    boundary: bool = False
    slope: bool = True           # a clamp holding the slope of its line ends
    held: bool = True            # all three components held (left out of the stable-step bound)


@dataclass
class YarnLayout:
    """This rank's share of a P1 ply's yarn bending, numbered locally (module docstring)."""

    hinges: HingeData
    virtual: np.ndarray               # (n_v, 3) reference positions of all virtual nodes
    virtual_clamp: list               # name of the clamp that moves each virtual node
    n_owned: int
    halo: HaloSpec
    moment_ends: MomentEnds
    moment_names: list
    eigenvalue: float                 # λ_max bound of the whole ply's hinges
    n_hinges_global: int = 0
    lattice_index: np.ndarray = field(default=None, repr=False)   # lattice number of each local node


def in_box(points, box) -> np.ndarray:
    """Mask of the points (N, 2) inside ``box`` (each bound ± BOX_TOL; a missing one open)."""
    b = box or {}
    x, y = points[:, 0], points[:, 1]
    return ((x >= b.get("xmin", -np.inf) - BOX_TOL) & (x <= b.get("xmax", np.inf) + BOX_TOL)
            & (y >= b.get("ymin", -np.inf) - BOX_TOL) & (y <= b.get("ymax", np.inf) + BOX_TOL))


def boundary_nodes(cells, n: int) -> np.ndarray:
    """Mask of the nodes on an edge of only one triangle."""
    cells = np.asarray(cells, dtype=np.int64)
    e = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), axis=1)
    edges, count = np.unique(e, axis=0, return_counts=True)
    mask = np.zeros(n, dtype=bool)
    mask[edges[count == 1].ravel()] = True
    return mask


def node_set_mask(points, cells, s: NodeSet) -> np.ndarray:
    mask = in_box(points, s.box) if s.box is not None else np.zeros(len(points), dtype=bool)
    if s.boundary:
        mask |= boundary_nodes(cells, len(points))
    return mask


def global_layout(points, cells, warp_angle, D11, D22, z, areal_density, clamps, moments):
    """Everything of the ply's yarn bending in lattice numbering (on the rank that holds the
    lattice): a dict of arrays (module docstring). ``clamps``: :class:`NodeSet` of every clamp
    of the ply (the slope ones get end hinges; those holding all three components are held in
    the stable-step bound, a partial clamp's nodes are not: their free components move);
    ``moments``: :class:`NodeSet` of its edge moments (their boxes). Hinges of a family with
    D = 0 are left out."""
    points = np.asarray(points, dtype=float)[:, :2]
    n = len(points)
    warp, weft = yarn_lines(points, cells, warp_angle)
    held = np.zeros(n, dtype=bool)
    sloped = np.zeros(n, dtype=bool)
    masks = []
    for c in clamps:
        m = node_set_mask(points, cells, c)
        if c.held:
            held |= m
        if c.slope:
            sloped |= m
            masks.append((c.name, m))
    h_end, V = end_hinges(points, cells, warp, weft, sloped)
    # the clamp that moves each virtual node: the first slope clamp holding its line end
    centre = h_end.nodes[:, 1] if len(h_end) else np.zeros(0, np.int64)
    virtual_clamp = [next(name for name, m in masks if m[c]) for c in centre]
    h = Hinges.concatenate([yarn_hinges(points, cells, warp, weft), h_end])
    hd = HingeData.from_hinges(h, D11, D22)
    keep = hd.D > 0.0
    hd = HingeData(np.ascontiguousarray(hd.nodes[keep]), hd.sign[keep], hd.inv_ell[keep],
                   hd.width[keep], hd.D[keep])
    X = np.column_stack([points, np.full(n, float(z))])
    mass = areal_density * nodal_areas(points, cells)
    lam = chain_eigenvalue_bound(X, hd, mass, n, held)
    # moment ends: lines whose end node is in the box and whose next node is not
    ends, sign, width, load = [], [], [], []
    for k, s in enumerate(moments):
        box = node_set_mask(points, cells, s)
        for lines, other in ((warp, weft), (weft, warp)):
            if lines.n_lines == 0:
                continue
            end, inner, sig = line_ends(lines)
            sel = box[end] & ~box[inner]
            if not sel.any():
                continue
            pq = cross_chords(points, cells, lines, other, end[sel])
            ends.append(np.column_stack([inner[sel], end[sel], pq]))
            sign.append(np.column_stack([np.full(sel.sum(), FAMILY_SIGN[lines.family]),
                                         sig[sel]]))
            width.append(hinge_width(points, pq, lines))
            load.append(np.full(sel.sum(), k))
    cat = (lambda a, shape: np.concatenate(a) if a else np.zeros(shape))   # noqa: E731
    return {"points": points, "nodes": hd.nodes, "sign": hd.sign, "inv_ell": hd.inv_ell,
            "width": hd.width, "D": hd.D,
            "virtual": np.column_stack([V, np.full(len(V), float(z))]) if len(V) else
            np.zeros((0, 3)), "virtual_clamp": virtual_clamp, "eigenvalue": lam,
            "ends": cat(ends, (0, 4)).astype(np.int64), "end_sign": cat(sign, (0, 2)),
            "end_width": cat(width, (0,)), "end_load": cat(load, (0,)).astype(np.int64),
            "moment_names": [s.name for s in moments]}


def lattice_numbers(X_local, points, tol: float) -> np.ndarray:
    """The lattice number of each local node, found by its reference coordinates (N, 2)."""
    if len(X_local) == 0:
        return np.zeros(0, dtype=np.int64)
    dist, idx = cKDTree(points).query(X_local)
    if dist.max() > tol:
        raise ValueError(f"yarn bending: a node of the distributed ply is {dist.max():.3g} mm "
                         f"from every lattice point")
    return idx.astype(np.int64)


def distribute(comm, g: dict, X_local, n_owned: int) -> YarnLayout:
    """This rank's :class:`YarnLayout` from the broadcast global layout ``g``
    (:func:`global_layout`) and the reference coordinates X_local (n_local, 2) of its nodes
    (owned first). Collective."""
    points = g["points"]
    n = len(points)
    n_v = len(g["virtual"])
    spacing = np.inf
    if len(g["inv_ell"]):
        spacing = 1.0 / float(np.max(g["inv_ell"]))
    lat = lattice_numbers(np.asarray(X_local)[:, :2], points, 1e-6 * min(spacing, 1.0))
    owned = lat[:n_owned]
    owner = np.full(n, -1, dtype=np.int64)
    for r, nodes in enumerate(comm.allgather(owned)):
        if (owner[nodes] >= 0).any():
            raise ValueError("yarn bending: a lattice node is owned by two ranks")
        owner[nodes] = r
    if (owner < 0).any():
        raise ValueError("yarn bending: a lattice node is owned by no rank")
    to_local = np.full(n, -1, dtype=np.int64)
    to_local[owned] = np.arange(n_owned)
    nodes = g["nodes"]
    mine = owner[nodes[:, 1]] == comm.rank
    ends = g["ends"]
    my_ends = owner[ends[:, 1]] == comm.rank if len(ends) else np.zeros(0, dtype=bool)
    read = np.concatenate([nodes[mine].ravel(), ends[my_ends].ravel()])
    read = read[read < n]
    ex = build_exchange(comm, read, owner, to_local)
    halo_slot = np.full(n, -1, dtype=np.int64)
    halo_slot[ex.recv_global] = np.arange(len(ex.recv_global))

    def local(idx):
        idx = np.asarray(idx, dtype=np.int64)
        out = np.where(idx >= n, n_owned + idx - n, -1)
        real = idx < n
        r = idx[real]
        out[real] = np.where(to_local[r] >= 0, to_local[r], n_owned + n_v + halo_slot[r])
        if (out < 0).any():
            raise RuntimeError("yarn bending: a hinge reads a node this rank neither owns nor "
                               "receives")
        return out

    hd = HingeData(np.ascontiguousarray(local(nodes[mine]).reshape(-1, 5)), g["sign"][mine],
                   g["inv_ell"][mine], g["width"][mine], g["D"][mine])
    load = g["end_load"][my_ends]
    order = np.argsort(load, kind="stable")
    offsets = np.searchsorted(load[order], np.arange(len(g["moment_names"]) + 1))
    me = MomentEnds(np.ascontiguousarray(local(ends[my_ends][order]).reshape(-1, 4)),
                    g["end_sign"][my_ends][order], g["end_width"][my_ends][order], offsets)
    halo = HaloSpec(ex.send_local, ex.send_counts, np.arange(len(ex.recv_global)),
                    ex.recv_counts, len(ex.recv_global))
    return YarnLayout(hd, g["virtual"], list(g["virtual_clamp"]), n_owned, halo, me,
                      list(g["moment_names"]), float(g["eigenvalue"]), len(nodes), lat)


def yarn_layout(comm, points, cells, X_local, n_owned, warp_angle, D11, D22, z,
                areal_density, clamps=(), moments=()) -> YarnLayout:
    """:func:`global_layout` on rank 0 (which holds points, cells), broadcast, then
    :func:`distribute`. A mesh that is not a fibre-aligned lattice raises ValueError on every
    rank."""
    g = None
    if comm.rank == 0:
        try:
            g = global_layout(points, cells, warp_angle, D11, D22, z, areal_density,
                              list(clamps), list(moments))
        except ValueError as exc:
            g = str(exc)
    g = comm.bcast(g, root=0)
    if isinstance(g, str):
        raise ValueError(g)
    return distribute(comm, g, X_local, n_owned)
