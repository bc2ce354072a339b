r"""The mapped plies as one composite layup per element of the user's structural mesh.

mapping.py finds, for every element E of the structural mesh and every ply k of the stack
(bottom first), the draped triangle holding the closest point of ply k. Here the plies are put
together into one laminate per element: sub-ply 2k is ply k's warp, sub-ply 2k + 1 its weft
(a woven ply as two sub-plies of half its draped thickness, warp below weft), so the layup of
E lists, bottom to top,

    (f₁⁰, t⁰/2), (f₂⁰, t⁰/2), (f₁¹, t¹/2), (f₂¹, t¹/2), …

with f the draped yarn direction of the source triangle projected onto the plane of E and
normalised, f' = (f − (f·n_E) n_E)/|f − (f·n_E) n_E| (n_E: structural_mesh.normals(), the
triangle's normal (x₂ − x₁) × (x₃ − x₁), the mean plane's (x₃ − x₁) × (x₄ − x₂) on a
quadrilateral), and t^k = t₀ A₀/A the draped thickness there. On a triangle this is exactly
the direction the per-ply export writes (mapping.py, step 3).

Element axis (the angle origin of the NASTRAN and LS-DYNA decks): the first edge projected
onto the element's plane,

    e₁ = g/|g|,  g = (x₂ − x₁) − ((x₂ − x₁)·n_E) n_E,   e₂ = n_E × e₁,

and a sub-ply's angle is ψ = atan2(f'·e₂, f'·e₁), reduced modulo 180° to [−90°, 90°). On a
triangle e₁ is the edge itself (orientations.element_frame).

The laminate's mid-surface is the structural mesh (the mapping's offsets o_k put ply k's
centre at o_k from it): every section is centred on its element. An element where a ply is
unmapped keeps the plies found there (allow_unmapped); an element without any is left out.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from fenicsx_drape.export.mapping import (PROJECTION_FLOOR, MappedDrape, UnmappedElements,
                                          UnmappedWarning)
from fenicsx_drape.export.orientations import angle_in_frame, keyword_name

__all__ = ["CompositeLayup", "composite_layup"]


@dataclass
class CompositeLayup:
    """Per element of a structural mesh, the sub-plies of the stack, bottom first.

    mesh: structural_mesh.StructuralMesh; layers: L = 2 × plies sub-ply labels
    (``PLY_WARP``, ``PLY_WEFT``); direction (M, L, 3) unit yarn directions in the element's
    plane; thickness (M, L) mm; present (M, L) bool (the ply is mapped there); normal, axis
    (M, 3) n_E and e₁ (module doc); written (M,) bool: the elements with a sub-ply."""

    mesh: object
    layers: list
    direction: np.ndarray
    thickness: np.ndarray
    present: np.ndarray
    normal: np.ndarray
    axis: np.ndarray

    @property
    def written(self) -> np.ndarray:
        return self.present.any(axis=1)

    def angles(self) -> np.ndarray:
        """ψ (M, L), degrees in [−90°, 90°): each sub-ply's direction from e₁ about n_E."""
        e2 = np.cross(self.normal, self.axis)
        m, n_layers = self.thickness.shape
        out = np.empty((m, n_layers))
        for k in range(n_layers):
            out[:, k] = angle_in_frame(self.direction[:, k], self.axis, e2)
        return out


def _unit_rows(v):
    return v / np.linalg.norm(v, axis=1)[:, None]


def element_axes(mesh):
    """n_E and e₁ of every element of ``mesh`` (module doc)."""
    n = mesh.normals()
    c = mesh.corners
    edge = mesh.points[c[:, 1]] - mesh.points[c[:, 0]]
    return n, _unit_rows(edge - np.einsum("ij,ij->i", edge, n)[:, None] * n)


def composite_layup(mapped: MappedDrape, allow_unmapped: bool = False) -> CompositeLayup:
    """The layup of every element of ``mapped.mesh`` (module doc).

    Any unmapped element raises mapping.UnmappedElements (the mapping's report), unless
    ``allow_unmapped``: then an UnmappedWarning, and each element keeps the plies found there."""
    mesh = mapped.mesh
    normal, axis = element_axes(mesh)
    m = mesh.n_elements
    layers, directions, thickness, present = [], [], [], []
    for pm, ply in zip(mapped.plies, mapped.drape.plies):
        ok = pm.mapped.copy()
        for label, field in (("WARP", ply.warp), ("WEFT", ply.weft)):
            f = field[pm.source]
            g = f - np.einsum("ij,ij->i", f, normal)[:, None] * normal
            norm = np.linalg.norm(g, axis=1)
            ok &= norm >= PROJECTION_FLOOR
            directions.append(g / np.where(norm > 0.0, norm, 1.0)[:, None])
            layers.append(f"{keyword_name(ply.name)}_{label}")
        t = 0.5 * ply.thickness[pm.source]
        thickness += [t, t]
        present += [ok, ok]
    present = np.column_stack(present) if present else np.zeros((m, 0), dtype=bool)
    if not present.all():
        report = mapped.report() or "elements with a yarn normal to their plane"
        if not allow_unmapped:
            raise UnmappedElements(report)
        warnings.warn(report, UnmappedWarning, stacklevel=2)
    return CompositeLayup(mesh=mesh, layers=layers, direction=np.stack(directions, axis=1),
                          thickness=np.column_stack(thickness), present=present,
                          normal=normal, axis=axis)
