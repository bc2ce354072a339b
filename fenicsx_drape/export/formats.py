"""The export formats and :func:`export_result`, the Python entry point of
``fenicsx-drape export RESULT_DIR --format F`` (docs/export.md).

    from fenicsx_drape.export.formats import export_result
    paths = export_result("results/hemisphere", "calculix")   # → results/hemisphere/export/
    paths = export_result("results/hemisphere", "nastran", onto="part.bdf")   # mapping.py
"""

from __future__ import annotations

from pathlib import Path

from fenicsx_drape.export.abaqus import write_inp
from fenicsx_drape.export.lsdyna import write_keyword
from fenicsx_drape.export.mapping import map_orientations
from fenicsx_drape.export.nastran import write_bulk
from fenicsx_drape.export.orientations import load_orientations
from fenicsx_drape.export.radioss import write_radioss
from fenicsx_drape.export.structural_mesh import read_structural_mesh
from fenicsx_drape.export.vtu import write_meshes

__all__ = ["FORMATS", "export_result", "write_format"]

#: format name → (file name suffix after the scene name, what it is)
FORMATS = {
    "abaqus": (".inp", "Abaqus .inp: S3, *ORIENTATION from element *DISTRIBUTION, composite"),
    "calculix": ("_ccx.inp", "CalculiX .inp: S6, per-element sets, orientations and composite"),
    "lsdyna": (".k", "LS-DYNA keyword: *ELEMENT_SHELL_COMPOSITE, angles from edge N1-N2"),
    "radioss": ("_drape.inc", "OpenRadioss include: /SH3N mesh, /PLY, /DRAPE slices"),
    "nastran": (".bdf", "NASTRAN bulk data: CTRIA3 with THETA, PCOMP per element"),
    "vtu": (".vtu", "VTU per ply with the export cell fields (meshio)"),
    "xdmf": (".xdmf", "XDMF + HDF5 per ply with the export cell fields (meshio)"),
}


def write_format(drape, file_format: str, directory, material_id: int = 1,
                 material: str = "YARN") -> list:
    """Write ``drape`` (orientations.DrapeOrientations) in one format into ``directory``."""
    if file_format not in FORMATS:
        raise ValueError(f"unknown export format {file_format!r}; known: {', '.join(FORMATS)}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if file_format in ("vtu", "xdmf"):
        return write_meshes(directory, drape, file_format)
    path = directory / f"{drape.scene}{FORMATS[file_format][0]}"
    if file_format in ("abaqus", "calculix"):
        return [write_inp(path, drape, dialect=file_format, material=material)]
    writer = {"lsdyna": write_keyword, "radioss": write_radioss, "nastran": write_bulk}[file_format]
    return [writer(path, drape, material_id=material_id)]


def export_result(result_dir, file_format: str, output=None, frame: int = -1,
                  warp_angles=None, thickness=None, onto=None, tolerance=None,
                  allow_unmapped: bool = False, **options) -> list:
    """Export one frame (default: the last) of a result directory; returns the written paths.

    ``output``: directory of the files (default RESULT_DIR/export); ``warp_angles``,
    ``thickness``: {ply: value} when the scene file of the result cannot be found; options:
    ``material_id`` (LS-DYNA, OpenRadioss, NASTRAN), ``material`` (Abaqus, CalculiX).

    ``onto``: a structural mesh file of the part's mid-surface; the plies are mapped onto it
    (mapping.py, files ``SCENE_on_MESH...``) within ``tolerance`` mm (default: the stack's
    thickness); unmapped elements raise mapping.UnmappedElements unless ``allow_unmapped``
    (then they are left out, with a mapping.UnmappedWarning)."""
    if file_format not in FORMATS:
        raise ValueError(f"unknown export format {file_format!r}; known: {', '.join(FORMATS)}")
    drape = load_orientations(result_dir, frame=frame, warp_angles=warp_angles, thickness=thickness)
    if onto is not None:
        mapped = map_orientations(drape, read_structural_mesh(onto), tolerance=tolerance)
        drape = mapped.orientations(allow_unmapped=allow_unmapped)
    out = Path(output) if output is not None else Path(result_dir) / "export"
    return write_format(drape, file_format, out, **options)
