"""Export of draped fibre orientations to structural solvers (docs/export.md).

Per ply, at the last frame of a result directory, every element carries its shear angle, both
yarn directions and its thickness (orientations.py). Writers, one per format, put them in the
solver's own convention:

- abaqus.py: Abaqus / CalculiX ``.inp`` (``*ORIENTATION``, ``*SHELL SECTION, COMPOSITE``);
- lsdyna.py: LS-DYNA keyword (``*ELEMENT_SHELL_COMPOSITE``);
- radioss.py: OpenRadioss starter blocks (``/SH3N``, ``/PLY``, ``/DRAPE`` slices);
- nastran.py: NASTRAN bulk data (``CTRIA3`` with THETA, ``PCOMP``);
- vtu.py: VTU / XDMF with per-ply cell fields (meshio);
- cards.py: the fixed-width fields of the card formats;
- composite.py, composite_decks.py: plies mapped onto the user's mesh (mapping.py) as one
  composite section of every ply per element, in the .inp, LS-DYNA and NASTRAN formats;
- formats.py: the registry of these and :func:`formats.export_result`, the Python entry point
  behind ``fenicsx-drape export RESULT_DIR --format F``.

A woven ply is written as two sub-plies of half its thickness, warp then weft, where a format
has no woven ply of its own.
"""
