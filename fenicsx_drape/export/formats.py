"""The export formats and :func:`export_result`, the Python entry point of
``fenicsx-drape export RESULT_DIR --format F`` (docs/export.md).

    from fenicsx_drape.export.formats import export_result
    paths = export_result("results/hemisphere", "calculix")   # → results/hemisphere/export/
    paths = export_result("results/hemisphere", "nastran", onto="part.bdf")   # mapping.py
    paths = export_result("results/hemisphere", "abaqus", onto="part.inp", composite=True)
"""

from __future__ import annotations

from pathlib import Path

from fenicsx_drape.export.abaqus import write_inp
from fenicsx_drape.export.composite import composite_layup
from fenicsx_drape.export.composite_decks import (write_composite_bulk, write_composite_inp,
                                                  write_composite_keyword)
from fenicsx_drape.export.lsdyna import write_keyword
from fenicsx_drape.export.mapping import map_orientations
from fenicsx_drape.export.nastran import write_bulk
from fenicsx_drape.export.orientations import load_orientations
from fenicsx_drape.export.radioss import write_radioss
from fenicsx_drape.export.structural_mesh import read_structural_mesh
from fenicsx_drape.export.vtu import write_meshes

__all__ = ["FORMATS", "COMPOSITE_FORMATS", "export_result", "write_format", "write_composite"]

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


#: formats with one composite section per element of a mapped mesh (composite_decks.py)
COMPOSITE_FORMATS = ("abaqus", "calculix", "lsdyna", "nastran")


def write_composite(layup, file_format: str, directory, name: str, title: str,
                    material_id: int = 1, material: str = "YARN") -> list:
    """Write a composite.CompositeLayup in one format into ``directory`` as
    ``NAME_composite`` plus the format's suffix."""
    if file_format not in COMPOSITE_FORMATS:
        raise ValueError(f"no composite layup in format {file_format!r}; "
                         f"composite formats: {', '.join(COMPOSITE_FORMATS)}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}_composite{FORMATS[file_format][0]}"
    if file_format in ("abaqus", "calculix"):
        return [write_composite_inp(path, layup, title, dialect=file_format, material=material)]
    writer = {"lsdyna": write_composite_keyword, "nastran": write_composite_bulk}[file_format]
    return [writer(path, layup, title, material_id=material_id)]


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
                  allow_unmapped: bool = False, composite: bool = False, **options) -> list:
    """Export one frame (default: the last) of a result directory; returns the written paths.

    ``output``: directory of the files (default RESULT_DIR/export); ``warp_angles``,
    ``thickness``: {ply: value} when the scene file of the result cannot be found; options:
    ``material_id`` (LS-DYNA, OpenRadioss, NASTRAN), ``material`` (Abaqus, CalculiX).

    ``onto``: a structural mesh file of the part's mid-surface; the plies are mapped onto it
    (mapping.py, files ``SCENE_on_MESH...``) within ``tolerance`` mm (default: the stack's
    thickness); unmapped elements raise mapping.UnmappedElements unless ``allow_unmapped``
    (then they are left out, with a mapping.UnmappedWarning). ``composite``: with ``onto``,
    one composite section of every ply per element of that mesh, its node and element numbers
    kept (composite.py, composite_decks.py; files ``SCENE_on_MESH_composite...``)."""
    if file_format not in FORMATS:
        raise ValueError(f"unknown export format {file_format!r}; known: {', '.join(FORMATS)}")
    if composite and (onto is None or file_format not in COMPOSITE_FORMATS):
        raise ValueError("a composite layup needs a structural mesh (onto) and one of the formats "
                         + ", ".join(COMPOSITE_FORMATS))
    drape = load_orientations(result_dir, frame=frame, warp_angles=warp_angles, thickness=thickness)
    out = Path(output) if output is not None else Path(result_dir) / "export"
    if composite:
        mapped = map_orientations(drape, read_structural_mesh(onto), tolerance=tolerance)
        layup = composite_layup(mapped, allow_unmapped=allow_unmapped)
        name = f"{drape.scene}_on_{mapped.mesh.name}"
        title = f"fenicsx-drape export of {drape.scene} at t = {drape.time:.9g} s on {mapped.mesh.name}"
        return write_composite(layup, file_format, out, name, title, **options)
    if onto is not None:
        mapped = map_orientations(drape, read_structural_mesh(onto), tolerance=tolerance)
        drape = mapped.orientations(allow_unmapped=allow_unmapped)
    return write_format(drape, file_format, out, **options)
