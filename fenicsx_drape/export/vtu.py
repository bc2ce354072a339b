"""VTU or XDMF files, one per ply, with the per-element export fields (written by meshio).

Cell fields of each ply's draped triangle mesh (points: the current positions):

- ``warp_direction``, ``weft_direction``, ``normal``: unit 3-vectors f₁, f₂, n;
- ``shear_angle``: γ = asin(f₁·f₂), degrees;
- ``warp_angle_edge``, ``weft_angle_edge``: ψ(f₁), ψ(f₂), degrees from the first element edge
  about n, in [−90°, 90°) (the convention of the LS-DYNA and NASTRAN files);
- ``thickness`` t = t₀ A₀/A (mm) and ``thinning`` t/t₀;
- ``result_cell``: the cell of the result mesh the triangle belongs to.

Every time step of these files carries all fields on one grid, so ParaView colours the draped
shape by any of them directly.
"""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from fenicsx_drape.export.orientations import edge_angles

__all__ = ["write_meshes", "ply_mesh", "FORMATS"]

FORMATS = {"vtu": ".vtu", "xdmf": ".xdmf"}


def ply_mesh(ply) -> meshio.Mesh:
    """One ply as a meshio mesh with the cell fields listed in the module doc."""
    warp_edge, weft_edge = edge_angles(ply)
    fields = {"warp_direction": ply.warp, "weft_direction": ply.weft, "normal": ply.normal,
              "shear_angle": ply.shear_angle, "warp_angle_edge": warp_edge,
              "weft_angle_edge": weft_edge, "thickness": ply.thickness, "thinning": ply.thinning,
              "result_cell": ply.parent.astype(np.int64)}
    return meshio.Mesh(ply.points, [("triangle", ply.triangles)],
                       cell_data={k: [np.ascontiguousarray(v)] for k, v in fields.items()})


def write_meshes(directory, drape, file_format: str = "vtu", stem: str | None = None) -> list:
    """Write ``<stem>_<ply>.vtu`` (or ``.xdmf`` + ``.h5``) per ply into ``directory``."""
    if file_format not in FORMATS:
        raise ValueError(f"file_format must be one of {tuple(FORMATS)}, got {file_format!r}")
    directory = Path(directory)
    stem = stem or drape.scene
    paths = []
    for ply in drape.plies:
        path = directory / f"{stem}_{ply.name}{FORMATS[file_format]}"
        meshio.write(path, ply_mesh(ply), file_format=file_format)
        paths.append(path)
    return paths
