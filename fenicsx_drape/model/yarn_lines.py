r"""Warp and weft yarn lines of a fibre-aligned triangle lattice, and their hinges.

On the aligned lattice of :func:`fenicsx_drape.model.plies.aligned_lattice` every warp and
every weft yarn is a chain of lattice edges. This module finds those chains in a mesh given as
(points, cells) and turns them into the *hinges* of the rotation-free yarn bending
(:mod:`fenicsx_drape.physics.yarn_bending`, docs/method.md §4c): one hinge per interior node of
a chain, (previous node, node, next node) in the order of the yarn direction.

Pure numpy, no dolfinx and no MPI: the caller builds the lines on one rank from the whole
mesh and gives every rank its share.

Yarn edges. With the warp a1 = (cos θ, sin θ) and the weft a2 = (−sin θ, cos θ), a mesh edge e
is a warp (weft) edge if |e × a1| / |e| < tol (|e × a2| / |e| < tol), the criterion of
:func:`fenicsx_drape.model.plies.fibre_alignment`. On a lattice a node has at most one yarn
edge of a family ahead of it (e·a > 0) and one behind it; a *yarn line* is a maximal chain of
such edges, its nodes listed in the order of increasing X·a. Diagonal edges, and the edges of
the cut pieces of a lattice at a general angle that do not follow a yarn, belong to no line: a
yarn that meets such an edge ends there (a free end).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["YarnLines", "yarn_lines", "unheld_cells", "unheld_report", "Hinges", "yarn_hinges",
           "end_hinges", "nodal_areas", "WARP", "WEFT"]

WARP = 0
WEFT = 1

#: sine of the angle below which an edge counts as parallel to a yarn direction
PARALLEL_TOL = 1e-8


@dataclass
class YarnLines:
    """The lines of one yarn family as a ragged array: line k is
    ``nodes[offsets[k]:offsets[k + 1]]`` (at least two nodes, in the yarn direction)."""

    family: int               # WARP or WEFT
    direction: np.ndarray     # (2,) the reference yarn direction a1 or a2
    offsets: np.ndarray       # (n_lines + 1,) int64
    nodes: np.ndarray         # (offsets[-1],) int64

    @property
    def n_lines(self) -> int:
        return len(self.offsets) - 1

    def line(self, k: int) -> np.ndarray:
        return self.nodes[self.offsets[k]:self.offsets[k + 1]]

    def lengths(self) -> np.ndarray:
        """Number of nodes of every line."""
        return np.diff(self.offsets)

    def neighbours(self, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
        """(previous, next) node of every node on its line of this family, −1 where none."""
        prev = np.full(n_nodes, -1, dtype=np.int64)
        nxt = np.full(n_nodes, -1, dtype=np.int64)
        for k in range(self.n_lines):
            ln = self.line(k)
            prev[ln[1:]] = ln[:-1]
            nxt[ln[:-1]] = ln[1:]
        return prev, nxt


def yarn_directions(warp_angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """a1 = (cos θ, sin θ), a2 = (−sin θ, cos θ)."""
    t = np.deg2rad(float(warp_angle_deg))
    return np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])


def mesh_edges(cells) -> np.ndarray:
    """The unique edges (i < j) of a triangle mesh, (n_edges, 2) int64."""
    cells = np.asarray(cells, dtype=np.int64)
    e = np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def _chains(points, edges, a, family, tol) -> YarnLines:
    d = points[edges[:, 1]] - points[edges[:, 0]]
    length = np.linalg.norm(d, axis=1)
    sin = np.abs(d[:, 0] * a[1] - d[:, 1] * a[0]) / length
    par = edges[sin < tol]
    forward = (points[par[:, 1]] - points[par[:, 0]]) @ a > 0.0
    tail = np.where(forward, par[:, 0], par[:, 1])      # tail → head along +a
    head = np.where(forward, par[:, 1], par[:, 0])
    n = len(points)
    nxt = np.full(n, -1, dtype=np.int64)
    has_prev = np.zeros(n, dtype=bool)
    if np.unique(tail).size != tail.size or np.unique(head).size != head.size:
        raise ValueError("yarn lines: a node has two yarn edges of one family on the same side "
                         "(the mesh is not a fibre-aligned lattice)")
    nxt[tail] = head
    has_prev[head] = True
    starts = np.flatnonzero((nxt >= 0) & ~has_prev)
    # lines ordered by their offset across the yarn, then along it (independent of numbering)
    across = np.array([-a[1], a[0]])
    key = np.lexsort((points[starts] @ a, np.round(points[starts] @ across, 9)))
    starts = starts[key]
    offsets = [0]
    nodes = []
    for s in starts:
        i = s
        while i >= 0:
            nodes.append(i)
            i = nxt[i]
        offsets.append(len(nodes))
    if len(nodes) != np.count_nonzero((nxt >= 0) | has_prev):
        raise ValueError("yarn lines: the yarn edges of a family form a cycle")
    return YarnLines(family, a.copy(), np.asarray(offsets, dtype=np.int64),
                     np.asarray(nodes, dtype=np.int64))


def yarn_lines(points, cells, warp_angle_deg: float, tol: float = PARALLEL_TOL):
    """(warp lines, weft lines) of the mesh (points (N, 2), cells (M, 3)), see the module
    docstring. Every warp (weft) edge of the mesh is in exactly one warp (weft) line."""
    points = np.asarray(points, dtype=float)[:, :2]
    edges = mesh_edges(cells)
    a1, a2 = yarn_directions(warp_angle_deg)
    return _chains(points, edges, a1, WARP, tol), _chains(points, edges, a2, WEFT, tol)


def unheld_cells(cells, n_nodes: int, warp: YarnLines, weft: YarnLines) -> np.ndarray:
    """The triangles (indices into ``cells``, increasing) without an edge that is a segment of
    a warp line and one of a weft line.

    A triangle's fibre stretches λ_a = |F a| are those of its edges along a1 and a2, so on the
    lattice the two segments hold them; where one is missing, only the shear resists that
    fibre's stretch (the implicit tension's membrane has C11 = C22 = 0). On the aligned
    lattice there are none at 0°/90° and at 45° with sides fitting the node step (its
    corner quarter pieces are dropped, :func:`fenicsx_drape.model.plies.aligned_lattice`);
    at other angles they are the pieces cut by the sides."""
    cells = np.asarray(cells, dtype=np.int64)
    held = []
    for lines in (warp, weft):
        _, nxt = lines.neighbours(n_nodes)
        on = np.zeros(len(cells), dtype=bool)
        for a, b in ((0, 1), (1, 2), (2, 0)):
            i, j = cells[:, a], cells[:, b]
            on |= (nxt[i] == j) | (nxt[j] == i)
        held.append(on)
    return np.flatnonzero(~(held[0] & held[1])).astype(np.int64)


def unheld_report(points, cells, warp: YarnLines, weft: YarnLines, shown: int = 6):
    """None if every triangle has a warp and a weft segment (:func:`unheld_cells`), otherwise
    a sentence counting those that have not, with the reference positions (mm) of the centres
    of the first ``shown`` of them."""
    points = np.asarray(points, dtype=float)[:, :2]
    cells = np.asarray(cells, dtype=np.int64)
    bad = unheld_cells(cells, len(points), warp, weft)
    if not bad.size:
        return None
    centres = np.round(points[cells[bad[:shown]]].mean(axis=1), 6) + 0.0
    where = ", ".join(f"({x:.6g}, {y:.6g})" for x, y in centres)
    more = f" and {bad.size - shown} more" if bad.size > shown else ""
    return (f"{bad.size} of its {len(cells)} triangles have no warp or no weft yarn edge, "
            f"centred at {where}{more} mm")


def nodal_areas(points, cells) -> np.ndarray:
    """A_i = Σ_{T ∋ i} |T|/3, the lumped (row-sum) area of each node of a P1 mesh: the area a
    node's hinges stand for (Σ_i A_i = the ply area)."""
    points = np.asarray(points, dtype=float)[:, :2]
    cells = np.asarray(cells, dtype=np.int64)
    p = points[cells]
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    out = np.zeros(len(points))
    for k in range(3):
        np.add.at(out, cells[:, k], area / 3.0)
    return out


@dataclass
class Hinges:
    """The hinges of the yarn bending, one row per hinge (docs/method.md §4c).

    nodes (n, 5): (a, c, b, p, q): the yarn's previous, centre and next node (ordered along the
        yarn direction) and the cross chord w = x_q − x_p that orients the hinge (the other
        family's neighbours of c, p → q along the other yarn direction). An entry ≥ n_nodes
        (the mesh's) is a *virtual* node: a prescribed point (the clamp's continuation of the
        first segment), index − n_nodes into the virtual points.
    family (n,): WARP or WEFT.   ell (n,): reference Voronoi length ℓ = ½(|E₀| + |E₁|) (a
    clamp hinge: ½|E₁|, half of it).   area (n,): the reference area A = ℓ w the hinge stands
    for, w = ½ |(X_q − X_p)·a⊥| the width of yarn between the middles of the gaps to the
    neighbouring lines (half a gap on the ply's side), a⊥ the in-plane normal to the yarn.
    """

    nodes: np.ndarray
    family: np.ndarray
    ell: np.ndarray
    area: np.ndarray

    def __len__(self):
        return len(self.family)

    @staticmethod
    def concatenate(parts) -> "Hinges":
        parts = [p for p in parts if len(p)]
        if not parts:
            return Hinges(np.zeros((0, 5), np.int64), np.zeros(0, np.int64), np.zeros(0),
                          np.zeros(0))
        return Hinges(np.concatenate([p.nodes for p in parts]),
                      np.concatenate([p.family for p in parts]),
                      np.concatenate([p.ell for p in parts]),
                      np.concatenate([p.area for p in parts]))


def cross_chords(points, cells, lines: YarnLines, other: YarnLines, centres) -> np.ndarray:
    """(p, q) of the cross chord of each centre node: its neighbours on the other family's line
    (p = previous or the node itself, q = next or the node itself); where the node is on no
    line of the other family, the mesh neighbour whose edge is the most nearly along the other
    yarn direction, ordered p → q along it."""
    points = np.asarray(points, dtype=float)[:, :2]
    n = len(points)
    prev, nxt = other.neighbours(n)
    centres = np.asarray(centres, dtype=np.int64)
    p = np.where(prev[centres] >= 0, prev[centres], centres)
    q = np.where(nxt[centres] >= 0, nxt[centres], centres)
    lonely = np.flatnonzero(p == q)
    if lonely.size:
        edges = mesh_edges(cells)
        adj = [[] for _ in range(n)]
        for i, j in edges:
            adj[i].append(j)
            adj[j].append(i)
        b = other.direction
        for k in lonely:
            c = centres[k]
            d = points[adj[c]] - points[c]
            score = (d @ b) / np.linalg.norm(d, axis=1)
            j = int(np.argmax(np.abs(score)))
            if score[j] > 0.0:
                p[k], q[k] = c, adj[c][j]
            else:
                p[k], q[k] = adj[c][j], c
    return np.stack([p, q], axis=1)


def hinge_width(points, pq, lines: YarnLines) -> np.ndarray:
    """w = ½ |(X_q − X_p)·a⊥| of each cross chord (p, q) (the :class:`Hinges` docstring)."""
    a = lines.direction
    d = points[pq[:, 1]] - points[pq[:, 0]]
    return 0.5 * np.abs(d[:, 0] * (-a[1]) + d[:, 1] * a[0])


def yarn_hinges(points, cells, warp: YarnLines, weft: YarnLines) -> Hinges:
    """The interior hinges of every warp and weft line: node k of a line (0 < k < n − 1) with
    its neighbours k − 1, k + 1; ℓ = ½(|X_k − X_{k−1}| + |X_{k+1} − X_k|). The ends of a
    line carry no hinge (a free yarn end is moment-free)."""
    points = np.asarray(points, dtype=float)[:, :2]
    parts = []
    for lines, other in ((warp, weft), (weft, warp)):
        rows = []
        for k in range(lines.n_lines):
            ln = lines.line(k)
            if len(ln) >= 3:
                rows.append(np.stack([ln[:-2], ln[1:-1], ln[2:]], axis=1))
        if not rows:
            continue
        abc = np.concatenate(rows)
        pq = cross_chords(points, cells, lines, other, abc[:, 1])
        ell = 0.5 * (np.linalg.norm(points[abc[:, 1]] - points[abc[:, 0]], axis=1)
                     + np.linalg.norm(points[abc[:, 2]] - points[abc[:, 1]], axis=1))
        parts.append(Hinges(np.concatenate([abc, pq], axis=1).astype(np.int64),
                            np.full(len(abc), lines.family, dtype=np.int64), ell,
                            ell * hinge_width(points, pq, lines)))
    return Hinges.concatenate(parts)


def end_hinges(points, cells, warp: YarnLines, weft: YarnLines, clamped):
    """Hinges at the clamped ends of the lines, and the reference positions of their virtual
    nodes.

    A line whose first node is clamped (``clamped`` a boolean mask over the nodes) and whose
    second is not gets the hinge (v, X₀, X₁) with the virtual node at V = 2X₀ − X₁ (the
    reference continuation of the first segment, to be moved with the clamp, so the clamp
    prescribes the first segment's direction) and half a Voronoi length, ℓ = ½|X₁ − X₀|; the
    same at the last node, (X_{n−2}, X_{n−1}, v), V = 2X_{n−1} − X_{n−2}.
    Returns (Hinges with virtual entries numbered n_nodes + j, V (n_virtual, 2)).
    """
    points = np.asarray(points, dtype=float)[:, :2]
    n = len(points)
    clamped = np.asarray(clamped, dtype=bool)
    rows, fam, ell, virtual = [], [], [], []
    centres = {WARP: [], WEFT: []}
    for lines in (warp, weft):
        for k in range(lines.n_lines):
            ln = lines.line(k)
            for end, inner, first in ((ln[0], ln[1], True), (ln[-1], ln[-2], False)):
                if not clamped[end] or clamped[inner]:
                    continue
                v = n + len(virtual)
                virtual.append(2.0 * points[end] - points[inner])
                rows.append((v, end, inner) if first else (inner, end, v))
                fam.append(lines.family)
                ell.append(0.5 * np.linalg.norm(points[inner] - points[end]))
                centres[lines.family].append(len(rows) - 1)
    if not rows:
        return Hinges.concatenate([]), np.zeros((0, 2))
    rows = np.asarray(rows, dtype=np.int64)
    pq = np.zeros((len(rows), 2), dtype=np.int64)
    width = np.zeros(len(rows))
    for lines, other in ((warp, weft), (weft, warp)):
        idx = np.asarray(centres[lines.family], dtype=np.int64)
        if idx.size:
            pq[idx] = cross_chords(points, cells, lines, other, rows[idx, 1])
            width[idx] = hinge_width(points, pq[idx], lines)
    ell = np.asarray(ell)
    return (Hinges(np.concatenate([rows, pq], axis=1), np.asarray(fam, dtype=np.int64),
                   ell, ell * width), np.asarray(virtual))


def line_ends(lines: YarnLines) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(end node, its neighbour on the line, σ) of both ends of every line: σ = +1 at the last
    node (the yarn runs out of the ply along +a), −1 at the first."""
    first = lines.nodes[lines.offsets[:-1]]
    second = lines.nodes[lines.offsets[:-1] + 1]
    last = lines.nodes[lines.offsets[1:] - 1]
    before = lines.nodes[lines.offsets[1:] - 2]
    return (np.concatenate([first, last]), np.concatenate([second, before]),
            np.concatenate([-np.ones(len(first)), np.ones(len(last))]))
