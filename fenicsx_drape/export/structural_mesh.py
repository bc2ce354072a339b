r"""The user's structural shell mesh of the part's mid-surface, read for mapping (mapping.py).

Formats, by file name suffix:

- ``.inp`` (Abaqus / CalculiX), ``.msh`` (gmsh), ``.vtu``, ``.vtk``, ``.xdmf``: read by meshio;
- ``.bdf``, ``.nas``, ``.dat``, ``.blk``, ``.bulk`` (NASTRAN bulk data): read here
  (:func:`read_bulk_mesh`), since meshio does not read large-field element cards: ``GRID``,
  ``CTRIA3``, ``CQUAD4`` (also ``CTRIAR``, ``CQUADR``, and the corners of ``CTRIA6``,
  ``CQUAD8``) in small (8 columns), large (16 columns, ``*`` continuation) and free
  (comma-separated) field format. Grids must be given in the basic system (CP blank or 0).

Shell elements are kept: triangles and quadrilaterals, of any order (their corner nodes: the
mapping uses the element's centroid and plane). Each element is written out by the export
writers as triangles (a quadrilateral as the two triangles (1, 2, 3), (1, 3, 4)), each carrying
its element's orientation (mapping.py).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import meshio
import numpy as np

__all__ = ["StructuralMesh", "read_structural_mesh", "read_bulk_mesh", "bulk_cards",
           "nastran_real", "BULK_SUFFIXES"]

BULK_SUFFIXES = (".bdf", ".nas", ".dat", ".blk", ".bulk")

#: meshio cell type → number of corner nodes (triangles and quadrilaterals of any order)
SHELL_CORNERS = {"triangle": 3, "triangle6": 3, "triangle7": 3,
                 "quad": 4, "quad8": 4, "quad9": 4}

#: NASTRAN element card → number of corner grids
BULK_CORNERS = {"CTRIA3": 3, "CTRIAR": 3, "CTRIA6": 3, "CQUAD4": 4, "CQUADR": 4, "CQUAD8": 4}


@dataclass
class StructuralMesh:
    """Shell elements of a mid-surface mesh.

    points (n, 3); corners (M, 4) corner node indices of every element, the fourth −1 for a
    triangle; element_ids (M,) the element numbers of the file (1..M where it has none);
    node_ids (n,) the node numbers of the file (NASTRAN GRID ids; 1..n in file order for the
    formats meshio reads); name: the file's stem."""

    name: str
    points: np.ndarray
    corners: np.ndarray
    element_ids: np.ndarray
    node_ids: np.ndarray = None

    def __post_init__(self):
        if self.node_ids is None:
            self.node_ids = np.arange(1, self.points.shape[0] + 1)

    @property
    def n_elements(self) -> int:
        return int(self.corners.shape[0])

    @property
    def is_quad(self) -> np.ndarray:
        return self.corners[:, 3] >= 0

    def triangles(self):
        """Triangles of the elements, (m, 3), and the element of each (m,): a triangle is
        itself, a quadrilateral (1, 2, 3, 4) the two triangles (1, 2, 3), (1, 3, 4)."""
        c = self.corners
        quad = self.is_quad
        tri = np.concatenate([c[:, :3], c[quad][:, [0, 2, 3]]])
        owner = np.concatenate([np.arange(c.shape[0]), np.flatnonzero(quad)])
        order = np.argsort(owner, kind="stable")
        return tri[order], owner[order]

    def centroids(self) -> np.ndarray:
        """Mean of the corner nodes of every element, (M, 3)."""
        c = self.corners
        quad = self.is_quad
        p = self.points[c[:, :3]].sum(axis=1)
        p[quad] += self.points[c[quad, 3]]
        return p / np.where(quad, 4.0, 3.0)[:, None]

    def normals(self) -> np.ndarray:
        """Unit normal of every element, (M, 3): (x₂ − x₁) × (x₃ − x₁) on a triangle, the cross
        product of the diagonals (x₃ − x₁) × (x₄ − x₂) on a quadrilateral (its mean plane)."""
        p, c = self.points, self.corners
        n = np.cross(p[c[:, 1]] - p[c[:, 0]], p[c[:, 2]] - p[c[:, 0]])
        quad = self.is_quad
        n[quad] = np.cross(p[c[quad, 2]] - p[c[quad, 0]], p[c[quad, 3]] - p[c[quad, 1]])
        norm = np.linalg.norm(n, axis=1)
        if np.any(norm == 0.0):
            bad = self.element_ids[np.flatnonzero(norm == 0.0)[:5]]
            raise ValueError(f"{self.name}: degenerate elements (zero area), e.g. {list(bad)}")
        return n / norm[:, None]


def _shell_mesh(name, points, blocks, node_ids=None):
    """StructuralMesh from [(corner count, connectivity, ids or None)]."""
    corners, ids = [], []
    for k, conn, eids in blocks:
        c = np.full((conn.shape[0], 4), -1, dtype=np.int64)
        c[:, :k] = conn[:, :k]
        corners.append(c)
        ids.append(eids if eids is not None else np.zeros(conn.shape[0], dtype=np.int64))
    if not corners:
        raise ValueError(f"{name}: no shell elements (triangles or quadrilaterals) in the mesh")
    corners, ids = np.concatenate(corners), np.concatenate(ids)
    if not np.any(ids):
        ids = np.arange(1, corners.shape[0] + 1)
    else:                                   # in the order of the file's element numbers
        order = np.argsort(ids, kind="stable")
        corners, ids = corners[order], ids[order]
    pts = np.zeros((points.shape[0], 3))
    pts[:, :points.shape[1]] = points
    return StructuralMesh(name=name, points=pts, corners=corners, element_ids=ids,
                          node_ids=node_ids)


def read_structural_mesh(path) -> StructuralMesh:
    """The shell elements of a mesh file (.inp, .msh, .vtu, ... or NASTRAN bulk data)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"structural mesh {path} not found")
    if path.suffix.lower() in BULK_SUFFIXES:
        return read_bulk_mesh(path)
    m = meshio.read(path)
    blocks = [(SHELL_CORNERS[c.type], np.asarray(c.data, dtype=np.int64), None)
              for c in m.cells if c.type in SHELL_CORNERS]
    return _shell_mesh(path.stem, np.asarray(m.points, dtype=float), blocks)


_IMPLICIT_EXPONENT = re.compile(r"^([+-]?(?:\d+\.?\d*|\.\d+))([+-]\d+)$")


def nastran_real(field: str) -> float:
    """A NASTRAN real field: ``1.5``, ``1.5E-3``, ``1.5D-3`` or the short form ``1.5-3``."""
    s = field.strip().upper().replace("D", "E")
    m = _IMPLICIT_EXPONENT.match(s)
    return float(f"{m.group(1)}e{m.group(2)}" if m else s)


def _fields(line: str, width: int, count: int) -> list:
    body = line[8:8 + width * count].ljust(width * count)
    return [body[k:k + width].strip() for k in range(0, width * count, width)]


def bulk_cards(text: str) -> list:
    """Cards of bulk data as (name, [fields]) with continuations joined.

    Small field: name in columns 1-8, eight fields of 8 columns, continuation lines starting
    with ``+`` (or blank columns 1-8). Large field: name ending in ``*``, four fields of 16
    columns, continuations starting with ``*``. Free field: comma-separated, continuations
    starting with ``+``, ``*`` or ``,``. ``$`` starts a comment; cards before ``BEGIN BULK``
    (executive and case control) are skipped when that line is present."""
    lines = text.splitlines()
    start = next((k + 1 for k, l in enumerate(lines) if l.upper().startswith("BEGIN BULK")), 0)
    cards = []
    for raw in lines[start:]:
        line = raw.split("$", 1)[0].rstrip().expandtabs(8)
        if not line.strip():
            continue
        if line.upper().startswith("ENDDATA"):
            break
        head = line[:8]
        if "," in line:
            parts = [s.strip() for s in line.split(",")]
            if parts[0][:1] in ("+", "*", "") and cards:
                cards[-1][1].extend(parts[1:])
            else:
                cards.append((parts[0].rstrip("*").upper(), parts[1:]))
        elif head[:1] == "*" and cards:
            cards[-1][1].extend(_fields(line, 16, 4))
        elif (head[:1] == "+" or not head.strip()) and cards:
            cards[-1][1].extend(_fields(line, 8, 8))
        elif head.strip().endswith("*"):
            cards.append((head.strip()[:-1].upper(), _fields(line, 16, 4)))
        else:
            cards.append((head.strip().upper(), _fields(line, 8, 8)))
    return cards


def read_bulk_mesh(path) -> StructuralMesh:
    """GRID and shell element cards of a NASTRAN bulk data file (see the module doc)."""
    path = Path(path)
    grids, elems = {}, {k: [] for k in BULK_CORNERS}
    for name, f in bulk_cards(path.read_text()):
        if name == "GRID":
            if f[1] not in ("", "0"):
                raise ValueError(f"{path}: GRID {f[0]} is given in coordinate system {f[1]}; "
                                 "only the basic system (CP blank or 0) is read")
            grids[int(f[0])] = [nastran_real(v) if v else 0.0 for v in f[2:5]]
        elif name in elems:
            k = BULK_CORNERS[name]
            elems[name].append([int(f[0])] + [int(v) for v in f[2:2 + k]])
    if not grids:
        raise ValueError(f"{path}: no GRID cards")
    gid = np.array(sorted(grids))
    index = {g: k for k, g in enumerate(gid)}
    points = np.array([grids[g] for g in gid], dtype=float)
    blocks = []
    for name, rows in elems.items():
        if rows:
            rows = np.array(rows, dtype=np.int64)
            try:
                conn = np.vectorize(index.__getitem__)(rows[:, 1:])
            except KeyError as exc:
                raise ValueError(f"{path}: {name} refers to grid {exc} which is not defined") from None
            blocks.append((BULK_CORNERS[name], conn.reshape(rows.shape[0], -1), rows[:, 0]))
    return _shell_mesh(path.stem, points, blocks, node_ids=gid)
