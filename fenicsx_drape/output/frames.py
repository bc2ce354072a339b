"""Results: XDMF time series per ply (ParaView), results.json, and the staging directory.

Files of a run are written into ``DIR/.partial-<pid>/`` and moved into ``DIR`` only when the
run has finished, so a failed or interrupted run leaves no half-written result; results.json is
written last, atomically (temporary file + rename), by rank 0.

Layout of PLY.xdmf. dolfinx's XDMFFile writes one temporal collection per function; when the
file is closed it is rewritten (rank 0, :func:`merge_time_series`) into one temporal collection
in which every time step is one grid carrying all the fields of that time, so that ParaView
opens a ply as one data set (not one block per field). The mesh (``Topology``, ``Geometry``)
is written once, in the first step, and every later step refers to it by XInclude (as dolfinx
does to its mesh grid); the HDF5 file is dolfinx's. The geometry is the flat reference
mesh, (X, Y) without the ply's height z₀.

Every DG0 field is cell data (``Center="Cell"``, one value per cell), the 3-vectors
(``warp_direction``, ``N``, ``curvature``, …) too: dolfinx 0.9 writes them so, dolfinx 0.5.2
would write a DG0 vector at the mesh nodes, each node taking the value of one of its cells
(which one depends on the partition), so there each vector is written as its three DG0
components, scalars that 0.5.2 writes per cell (``NAME.0``, ``NAME.1``, ``NAME.2``), and the merge
joins them into one (cells, 3) dataset ``/Function/NAME/TIME`` of the HDF5 file, the path and
shape 0.9 writes (:func:`join_cell_vectors`). A degree-2 ply's ``midside_position`` (9 values per
cell) is written so on both versions, as its nine DG0 scalars ``midside_position.0`` …
``midside_position.8``, joined into one (cells, 9) ``Tensor`` attribute (:data:`JOINED`): one
layout whatever the version (docs/dolfinx-versions.md, pitfall 9).

Fields (per frame; on the flat mesh; in ParaView *Warp By Vector* with ``displacement`` gives
the formed ply exactly):

- ``displacement``: P1 vector x − (X, Y, 0), the current position less the flat mesh as written
  (z = 0), so the warped mesh is x; it differs from the displacement x − X of the probes in
  results.json by (0, 0, z₀) (the domain's ``Information`` ``displacement_reference`` says so,
  and ``reference_height`` holds z₀; result directories without them, written by earlier
  versions, hold x − X);
- ``position``: P1 vector x (vertex values of P2 positions);
- ``midside_position``: degree-2 plies only, with ``displacement`` or ``position``: the current
  positions of each cell's three mid-side nodes, 9 values per cell (value 3k + j: coordinate j
  of the node on edge k, the edges (1, 2), (0, 2), (0, 1) of the cell's vertices as the file's
  topology lists them), so that all P2 positions are in the file: the export rebuilds the
  6-node cells from them (export/orientations.py); an XDMF ``Tensor`` (9 components) of cell
  data, a name only (the nine values are not a 3 × 3 tensor);
- ``shear_angle``: DG0, degrees, from the current fibre vectors;
- ``warp_direction``, ``weft_direction``: DG0 unit 3-vectors F a_α⁰/|F a_α⁰|;
- ``N``: DG0 (warp tension [N]_g11, weft tension [N]_h22, shear [N]_g12 + [N]_h12), N/mm;
- ``fibre_strain``: DG0 (λ1 − 1, λ2 − 1, 0);
- ``curvature``: DG0 (κ11, κ22, κ12), 1/mm. P2 bending plies: the cell mean of κ_αβ = n·x,αβ
  in reference axes at the quadrature points. P1 plies with yarn bending (the hinges of
  physics/yarn_bending.py): κ11 = the mean of φ_h/ℓ_h over the warp hinges centred at the
  cell's three vertices, κ22 the same over the weft hinges (0 where a cell has none, e.g. at
  free yarn ends, which carry no hinge), κ12 = 0 (no twist on the lattice)
  (:meth:`~fenicsx_drape.physics.yarn_bending.YarnBending.cell_average`); zero without bending;
- ``M``: DG0 (M11, M22, M12) per reference length, N·mm/mm, averaged as ``curvature`` (P1:
  the hinges' M_h; M12 = 0);
- ``contact_pressure``: DG0 cell mean of the nodal contact pressure f_n/area (tools and
  ply–ply together; N/mm² = MPa; zero without [tooling]/[contact]).
- ``in_plane_stability_margin``: DG0 cell mean of C12(|γ|) + min(N_warp, N_weft), N/mm
  (material.in_plane_stability_margin): negative where a yarn is compressed beyond the shear
  stiffness, the range in which the ply has no in-plane stability and bands form along the
  yarn lines.
"""

from __future__ import annotations

import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
from dolfinx import fem, io
from mpi4py import MPI

from fenicsx_drape import compat
from fenicsx_drape.physics.membrane import deformation_gradients
from fenicsx_drape.physics.material import fibre_frame_resultants, in_plane_stability_margin
from fenicsx_drape.physics.yarn_bending import YarnBending

XINCLUDE = "http://www.w3.org/2001/XInclude"
ET.register_namespace("xi", XINCLUDE)
#: what every step of the merged collection but the first includes: the first one's mesh
MESH_XPOINTER = ("xpointer(/Xdmf/Domain/Grid[@CollectionType='Temporal'][1]/Grid[1]"
                 "/*[self::Topology or self::Geometry])")
#: the domain's Information of a merged file: ``displacement`` is x − (X, Y, 0)
DISPLACEMENT_REFERENCE = ("displacement_reference",
                          "flat mesh (X, Y, 0): displacement = position - (X, Y, 0)")
#: the DG0 3-vector fields (written as three DG0 scalars where dolfinx would write them at nodes)
CELL_VECTORS = ("warp_direction", "weft_direction", "N", "fibre_strain", "curvature", "M")
#: a degree-2 ply's cell field of its mid-side node positions (9 values per cell), always written
#: as its nine DG0 scalar components, on every version (dolfinx 0.5.2 would write a DG0 9-vector
#: at the nodes), so that both write the same file
MIDSIDE_POSITION = "midside_position"
#: the cell fields written as DG0 scalar components and joined by the merge into one attribute:
#: name -> (components, XDMF AttributeType)
JOINED = {**{name: (3, "Vector") for name in CELL_VECTORS}, MIDSIDE_POSITION: (9, "Tensor")}
#: the name of the DG0 scalar holding component k of a joined cell field NAME: NAME.k
COMPONENT = "{}.{}"


def staging_directory(final_dir: Path, comm) -> Path:
    """Create DIR and DIR/.partial-<id> (same name on every rank)."""
    tag = comm.bcast(os.getpid() if comm.rank == 0 else None, root=0)
    stage = Path(final_dir) / f".partial-{tag}"
    if comm.rank == 0:
        try:
            stage.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            err = f"output directory {final_dir} is not writable: {exc}"
        else:
            err = None
    else:
        err = None
    err = comm.bcast(err, root=0)
    if err:
        raise OSError(err)
    return stage


def commit_staging(stage: Path, final_dir: Path, comm) -> None:
    """Move every staged file into the output directory, then remove the staging directory."""
    comm.barrier()
    if comm.rank == 0:
        for f in stage.iterdir():
            os.replace(f, Path(final_dir) / f.name)
        stage.rmdir()
    comm.barrier()


def merge_time_series(path: Path, name: str, z0: float | None = None) -> bool:
    """Rewrite the XDMF file ``path`` as dolfinx wrote it (the ``Uniform`` grid of the mesh,
    then one temporal collection per function) into one temporal collection ``name``: one
    ``Uniform`` grid per time (in order of time) with its ``Time`` and the ``Attribute`` of
    every function written at that time; the first step holds the mesh's ``Topology`` and
    ``Geometry``, every later one an XInclude of them (:data:`MESH_XPOINTER`). The domain holds
    only that collection after the ``Information`` :data:`DISPLACEMENT_REFERENCE` and
    ``reference_height`` (the ply's z₀, mm; if ``z0`` is given): a separate mesh grid would be
    a block of its own, without fields, in ParaView's (legacy) XDMF reader.

    Times are grouped by their value; dolfinx 0.5 and 0.9 write the same elements (0.9 declares
    the XInclude namespace as https://www.w3.org/2001/XInclude: the includes are written anew,
    in the W3C's http:// namespace, which the readers know; attributes, data items and their
    HDF5 paths are kept as written, but a floating-point data item
    without a precision gets ``NumberType="Float" Precision="8"``: the data are dolfinx's
    float64, which ParaView's XDMF readers otherwise read as the XDMF default, float32). The
    HDF5 data are not touched, except that a cell field written as its components (``NAME.0``,
    ``NAME.1``, …, :data:`COMPONENT`, :data:`JOINED`) becomes one attribute ``NAME`` of one
    (cells, n) dataset (:func:`join_cell_vectors`). A file without a mesh grid or
    collections, or one already merged (it has the ``Information``), is left as it is; returns
    whether the file was rewritten."""
    root = ET.parse(path).getroot()
    domain = root.find("Domain")
    if domain is None:
        return False
    grids = domain.findall("Grid")
    mesh = next((g for g in grids if g.get("GridType") == "Uniform"), None)
    series = [g for g in grids if g.get("GridType") == "Collection"
              and g.get("CollectionType") == "Temporal"]
    if (mesh is None or mesh.find("Topology") is None or mesh.find("Geometry") is None
            or not series or domain.find("Information") is not None):
        return False
    steps = {}                          # time value -> (its text as written, {name: Attribute})
    for collection in series:
        for grid in collection.findall("Grid"):
            time = grid.find("Time")
            text = time.get("Value") if time is not None else "0"
            entry = steps.setdefault(float(text), (text, {}))
            for att in grid.findall("Attribute"):
                entry[1][att.get("Name")] = att
    join_cell_vectors(Path(path).parent, [attributes for _, attributes in steps.values()])
    new_domain = ET.Element("Domain")
    info = ET.SubElement(new_domain, "Information")
    info.set("Name", DISPLACEMENT_REFERENCE[0])
    info.set("Value", DISPLACEMENT_REFERENCE[1])
    if z0 is not None:
        ET.SubElement(new_domain, "Information", Name="reference_height", Value=repr(float(z0)))
    merged = ET.SubElement(new_domain, "Grid", Name=name, GridType="Collection",
                           CollectionType="Temporal")
    for k, t in enumerate(sorted(steps)):
        text, attributes = steps[t]
        grid = ET.SubElement(merged, "Grid", Name=name, GridType="Uniform")
        if k == 0:
            grid.extend([mesh.find("Topology"), mesh.find("Geometry")])
        else:
            ET.SubElement(grid, f"{{{XINCLUDE}}}include", xpointer=MESH_XPOINTER)
        ET.SubElement(grid, "Time", Value=text)
        grid.extend(attributes.values())
    for item in new_domain.iter("DataItem"):
        # dolfinx writes float64 data with no precision, which XDMF readers take as float32
        if item.get("DataType") is None and item.get("NumberType", "Float") == "Float":
            item.set("NumberType", "Float")
            item.set("Precision", item.get("Precision", "8"))
    new_root = ET.Element("Xdmf", {k: v for k, v in root.attrib.items()})
    new_root.append(new_domain)
    ET.indent(new_root, space="  ")
    text = ('<?xml version="1.0"?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n'
            + ET.tostring(new_root, encoding="unicode") + "\n")
    tmp = Path(path).with_name(Path(path).name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return True


def join_cell_vectors(directory: Path, steps) -> None:
    """Replace, in every ``{name: Attribute}`` of ``steps`` (one per time), the n attributes
    ``NAME.0`` … ``NAME.{n-1}`` of the DG0 scalar components of a cell field of :data:`JOINED`
    (a 3-vector, or the 9 mid-side positions) by one attribute ``NAME`` of its AttributeType
    (``Vector``, ``Tensor``), ``Center="Cell"``, at the place of the first, whose data item is
    the (cells, n) dataset ``/Function/NAME/TIME`` (the components' TIME) written
    into the HDF5 file in place of the components' datasets (the file is written anew, to a
    temporary file renamed over it: space deleted in an HDF5 file stays in it). Nothing to
    join: the file is not opened. Raises OSError for components that are incomplete, not per
    cell or not in the file."""
    jobs = []                           # (attributes, name, h5 file, components' datasets, new dataset)
    for attributes in steps:
        for name, (n, _) in JOINED.items():
            parts = [attributes.get(COMPONENT.format(name, k)) for k in range(n)]
            if all(a is None for a in parts):
                continue
            if any(a is None or a.get("Center") != "Cell" for a in parts):
                raise OSError(f"the components of {name} are incomplete or not cell data")
            refs = [a.find("DataItem").text.strip().partition(":") for a in parts]
            files = {r[0] for r in refs}
            if len(files) != 1:
                raise OSError(f"the components of {name} are in different HDF5 files {sorted(files)}")
            time = refs[0][2].rsplit("/", 1)[-1]
            jobs.append((attributes, name, refs[0][0], [r[2] for r in refs],
                         f"/Function/{name}/{time}"))
    if not jobs:
        return
    h5name = jobs[0][2]
    if any(job[2] != h5name for job in jobs):
        raise OSError(f"cell vectors in several HDF5 files ({h5name}, ...)")
    source, copy = directory / h5name, directory / f"{h5name}.tmp"
    values = {}
    with h5py.File(source, "r") as h5:
        for _, name, _, sources, target in jobs:
            missing = [s for s in sources if s not in h5]
            if missing:
                raise OSError(f"{h5name} has no {missing[0]} (a component of {name})")
            values[target] = np.column_stack([np.asarray(h5[s][...], dtype=np.float64).reshape(-1)
                                              for s in sources])
        # a copy without the components (deleted in place, their space would stay in the file)
        groups = {s.rsplit("/", 1)[0] for job in jobs for s in job[3]}
        with h5py.File(copy, "w") as out:
            out.attrs.update(h5.attrs)
            for key, obj in h5.items():
                if key != "Function" or not isinstance(obj, h5py.Group):
                    h5.copy(obj, out, name=key)
                    continue
                function = out.create_group(key)
                function.attrs.update(obj.attrs)
                for member in obj:
                    if f"/{key}/{member}" not in groups:
                        h5.copy(obj[member], function, name=member)
            for target, v in values.items():
                out.create_dataset(target, data=v)
    os.replace(copy, source)
    for attributes, name, h5name, _, target in jobs:
        first = attributes[COMPONENT.format(name, 0)]
        n, kind = JOINED[name]
        vector = ET.Element("Attribute", Name=name, AttributeType=kind, Center="Cell")
        item = ET.SubElement(vector, "DataItem", first.find("DataItem").attrib)
        item.set("Dimensions", f"{values[target].shape[0]} {n}")
        item.text = f"{h5name}:{target}"
        others = {COMPONENT.format(name, k) for k in range(1, n)}
        rebuilt = {}
        for key, att in attributes.items():
            if key == COMPONENT.format(name, 0):
                rebuilt[name] = vector
            elif key not in others:
                rebuilt[key] = att
        attributes.clear()
        attributes.update(rebuilt)


def discard_staging(stage: Path, comm) -> None:
    comm.barrier()
    if comm.rank == 0:
        shutil.rmtree(stage, ignore_errors=True)


class FrameWriter:
    """XDMF series of one run: one file per ply, written only at frames (collective).

    The written data of every frame is kept (``recorded``: [(t, {ply: {field: local array}})],
    a copy per frame, i.e. as much memory as the run's XDMF data) for checkpoints; a restarted
    run passes them as ``replay`` and they are written again first (checkpoint.py)."""

    def __init__(self, comm, solver, directory: Path, fields, replay=()):
        self.comm = comm
        self.fields = set(fields)
        self.files = []
        self.recorded = []
        for st in solver.plies:
            p = st.ply
            path = Path(directory) / f"{p.name}.xdmf"
            f = io.XDMFFile(comm, str(path), "w")
            f.write_mesh(p.msh)
            V1 = compat.position_space(p.msh, 1)
            D0 = compat.dg0_space(p.msh, 1)
            D3 = compat.dg0_space(p.msh, 3)
            fn = {
                "displacement": fem.Function(V1, name="displacement"),
                "position": fem.Function(V1, name="position"),
                "shear_angle": fem.Function(D0, name="shear_angle"),
                "warp_direction": fem.Function(D3, name="warp_direction"),
                "weft_direction": fem.Function(D3, name="weft_direction"),
                "N": fem.Function(D3, name="N"),
                "fibre_strain": fem.Function(D3, name="fibre_strain"),
                "curvature": fem.Function(D3, name="curvature"),
                "M": fem.Function(D3, name="M"),
                "contact_pressure": fem.Function(D0, name="contact_pressure"),
                "in_plane_stability_margin": fem.Function(D0, name="in_plane_stability_margin"),
            }
            if p.degree == 2:
                fn[MIDSIDE_POSITION] = fem.Function(compat.dg0_space(p.msh, 9), name=MIDSIDE_POSITION)
            ref = fem.Function(p.V)
            ref.x.array[:] = p.X
            ref1 = fem.Function(V1)
            compat.interpolate(ref1, ref)
            flat = ref1.x.array.copy()
            flat[2::3] = 0.0                # the mesh as written: (X, Y, 0)
            nc = p.cell_dofs.shape[0]
            # where dolfinx would write a DG0 vector at the nodes: its three components
            parts = {} if compat.xdmf_writes_dg0_vectors_per_cell() else {
                name: [fem.Function(D0, name=COMPONENT.format(name, k)) for k in range(3)]
                for name in CELL_VECTORS}
            if MIDSIDE_POSITION in fn:      # on every version: no 9-vector is cell data on 0.5.2
                parts[MIDSIDE_POSITION] = [fem.Function(D0, name=COMPONENT.format(MIDSIDE_POSITION, k))
                                           for k in range(9)]
            yarn = next((t for t in st.terms if isinstance(t, YarnBending)), None)
            z0 = comm.allreduce(float(p.X[2]) if len(p.X) else -np.inf, op=MPI.MAX)
            self.files.append({"file": f, "path": path, "name": p.name, "z0": z0, "fn": fn,
                               "parts": parts, "flat": flat,
                               "dg0": compat.cell_dofs(D0)[:nc, 0],
                               "F": np.zeros((p.n_points, 3, 2)), "yarn": yarn,
                               "nodes": fem.Function(p.V) if yarn is not None else None})
        for t, frame in replay:
            self._replay(solver, t, frame)

    def _replay(self, solver, t: float, frame: dict) -> None:
        """Write a recorded frame again (restart)."""
        for st, out in zip(solver.plies, self.files):
            data = frame[st.ply.name]
            for name in self._names(out["fn"]):
                out["fn"][name].x.array[:] = data[name]
                self._write(out, name, t)
        self.recorded.append((t, frame))

    def __call__(self, solver, t: float) -> None:
        frame = {}
        for st, out in zip(solver.plies, self.files):
            p, fn = st.ply, out["fn"]
            nc, nq = p.wdet.shape
            pos = fn["position"]
            compat.interpolate(pos, p.x_fn)
            fn["displacement"].x.array[:] = pos.x.array - out["flat"]
            cells = out["dg0"]
            if MIDSIDE_POSITION in fn:
                # P2 dofs of a cell: its vertices, then the nodes of the edges (1, 2), (0, 2), (0, 1)
                mid = p.x.reshape(-1, 3)[p.cell_dofs[:nc, 3:6]].reshape(nc, 9)
                fn[MIDSIDE_POSITION].x.array.reshape(-1, 9)[cells] = mid
                compat.scatter_forward(fn[MIDSIDE_POSITION])
            fn["shear_angle"].x.array[cells] = np.degrees(st.gamma.reshape(nc, nq).mean(axis=1))
            deformation_gradients(p.x, p.cell_dofs, p.dNdX, out["F"])
            npts = nc * nq
            N, stretch, fib = fibre_frame_resultants(out["F"], np.tile(p.a1, (npts, 1)),
                                                     np.tile(p.a2, (npts, 1)), st.state)
            for name, k in (("warp_direction", 0), ("weft_direction", 1)):
                d = fib[:, k, :].reshape(nc, nq, 3).mean(axis=1)
                d /= np.linalg.norm(d, axis=1)[:, None]
                fn[name].x.array.reshape(-1, 3)[cells] = d
            s = st.state.reshape(nc, nq, -1).mean(axis=1)
            fn["N"].x.array.reshape(-1, 3)[cells] = np.stack([s[:, 0], s[:, 4], s[:, 2] + s[:, 5]], axis=1)
            strain = np.zeros((nc, 3))
            strain[:, :2] = (stretch - 1.0).reshape(nc, nq, 2).mean(axis=1)
            fn["fibre_strain"].x.array.reshape(-1, 3)[cells] = strain
            if st.bending:
                fn["curvature"].x.array.reshape(-1, 3)[cells] = st.kappa.reshape(nc, nq, 3).mean(axis=1)
                fn["M"].x.array.reshape(-1, 3)[cells] = st.M.reshape(nc, nq, 3).mean(axis=1)
            elif out["yarn"] is not None and {"curvature", "M"} & self.fields:
                yarn, ghosts = out["yarn"], self._node_ghosts(out["nodes"])
                for name, values in (("curvature", yarn.kappa), ("M", yarn.M)):
                    fn[name].x.array.reshape(-1, 3)[cells, :2] = yarn.cell_average(
                        values, p.cell_dofs[:nc], ghosts)
            if getattr(st, "pressure", None) is not None:
                # nodal f_n/area (MPa = N/mm²) of all contacts of the ply, averaged per cell
                fn["contact_pressure"].x.array[cells] = st.pressure[p.cell_dofs].mean(axis=1)
            if "in_plane_stability_margin" in self.fields:
                margin = in_plane_stability_margin(st.state, st.gamma, p.law)
                fn["in_plane_stability_margin"].x.array[cells] = margin.reshape(nc, nq).mean(axis=1)
            for name in ("shear_angle", "warp_direction", "weft_direction", "N", "fibre_strain",
                         "curvature", "M", "contact_pressure", "in_plane_stability_margin"):
                compat.scatter_forward(fn[name])
            for name in self._names(fn):
                self._write(out, name, t)
            frame[p.name] = {name: fn[name].x.array.copy() for name in self._names(fn)}
        self.recorded.append((t, frame))

    @staticmethod
    def _write(out, name: str, t: float) -> None:
        """Write the field ``name`` of a ply at time t: the function, or its DG0 scalar
        components (a cell vector where dolfinx would write it at the nodes, the mid-side
        positions always)."""
        fn, parts = out["fn"][name], out["parts"].get(name)
        if parts is None:
            compat.write_xdmf_function(out["file"], fn, t)
            return
        values = fn.x.array.reshape(-1, len(parts))
        for k, part in enumerate(parts):
            part.x.array[:] = values[:, k]
            compat.write_xdmf_function(out["file"], part, t)

    @staticmethod
    def _node_ghosts(fn):
        """complete_ghosts for YarnBending.cell_average: the ghost-node rows of an
        (n_local, k) array from their owners, through the P1 Function ``fn`` (3 columns at a
        time)."""
        def complete(a):
            out = np.array(a, dtype=float)
            for j in range(0, out.shape[1], 3):
                k = min(3, out.shape[1] - j)
                v = fn.x.array.reshape(-1, 3)
                v[:] = 0.0
                v[:, :k] = out[:, j:j + k]
                compat.scatter_forward(fn)
                out[:, j:j + k] = v[:, :k]
            return out
        return complete

    def _names(self, fn):
        """The fields written for a ply (``fn``: its functions): the requested ones, and with
        ``displacement`` or ``position`` a degree-2 ply's mid-side positions."""
        names = []
        for f in ("displacement", "position"):
            if f in self.fields:
                names.append(f)
        if MIDSIDE_POSITION in fn and {"displacement", "position"} & self.fields:
            names.append(MIDSIDE_POSITION)
        if "shear_angle" in self.fields:
            names.append("shear_angle")
        if "fibre_directions" in self.fields:
            names += ["warp_direction", "weft_direction"]
        for f in ("N", "fibre_strain", "curvature", "M", "contact_pressure",
                  "in_plane_stability_margin"):
            if f in self.fields:
                names.append(f)
        return names

    def close(self) -> None:
        """Close every ply's file, then (rank 0) merge its collections into one
        (:func:`merge_time_series`). A restarted run writes its replayed frames and the new
        ones into new files, so this is each file's only and final close."""
        for out in self.files:
            out["file"].close()
        err = None
        if self.comm.rank == 0:
            try:
                for out in self.files:
                    merge_time_series(out["path"], out["name"], out["z0"])
            except (OSError, ET.ParseError) as exc:       # every rank raises, none waits
                err = f"{out['path']}: the XDMF time series could not be merged ({exc})"
        err = self.comm.bcast(err, root=0)
        self.files = []
        if err:
            raise OSError(err)
