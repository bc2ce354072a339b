"""From a validated :class:`~fenicsx_drape.scene.Scene` to the objects of the step loop.

Meshes every ply on rank 0 (fibre-aligned lattice by default, docs/method.md §5), distributes
it, selects the clamps' node sets, locates the probes and builds each ply's force terms.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
from dolfinx import mesh as dmesh
from mpi4py import MPI

from fenicsx_drape import compat
from fenicsx_drape.physics.material import C12_POLYNOMIAL, C12_TABLE, FabricLaw, shear_angle
from fenicsx_drape.model.plies import (aligned_lattice, fibre_alignment, mesh_quality, read_mesh_file,
                    unstructured_mesh)
from fenicsx_drape.scene import CLAMP_COMPONENTS, MaterialSpec, Scene, SceneError
from fenicsx_drape.model.discretisation import build_ply
from fenicsx_drape.model.outline import outline_lattice
from fenicsx_drape.model.placement import hemisphere_tooling
from fenicsx_drape.physics.bending import BendingTerm
from fenicsx_drape.physics.inplane_bending import InPlaneBendingTerm
from fenicsx_drape.physics.loads import (Clamp, EdgeMoment, EdgeMomentTerm, GravityTerm,
                                         clamp_conflicts)
from fenicsx_drape.physics.membrane import MembraneTerm
from fenicsx_drape.physics.yarn_bending import YarnBending, YarnEdgeMoment
from fenicsx_drape.physics.yarn_inplane_bending import YarnInPlaneBending
from fenicsx_drape.model.yarn_layout import NodeSet, global_layout, yarn_layout
from fenicsx_drape.tools.meshed import MeshedTool, ToolMeshError
from fenicsx_drape.tools.motion import STEEL_DENSITY, PrescribedMotion, Tool


def fabric_law(m: MaterialSpec, tension_scaling: float = 1.0) -> FabricLaw:
    """The kernel's parameters for a scene material (C11, C22 times ``tension_scaling``,
    solver.tension_stiffness_scaling)."""
    C11, C22 = m.C11 * tension_scaling, m.C22 * tension_scaling
    if m.C12_table is not None:
        return FabricLaw(C11=C11, C22=C22, c12_kind=C12_TABLE, c12_table=np.array(m.C12_table),
                         compression_factor=m.compression_factor, D11=m.D11, D22=m.D22, D12=m.D12,
                         in_plane_bending_warp=m.in_plane_bending[0],
                         in_plane_bending_weft=m.in_plane_bending[1])
    return FabricLaw(C11=C11, C22=C22, c12_kind=C12_POLYNOMIAL,
                     c12_coeffs=np.array(m.C12_polynomial), compression_factor=m.compression_factor,
                     D11=m.D11, D22=m.D22, D12=m.D12,
                     in_plane_bending_warp=m.in_plane_bending[0],
                     in_plane_bending_weft=m.in_plane_bending[1])


def ply_mesh(spec, log=print):
    """Reference mesh (points, cells) of one ply, on the calling rank."""
    if spec.mesh.kind == "aligned" and getattr(spec, "outline", None) is not None:
        points, cells = outline_lattice(spec.outline, spec.warp_angle, spec.mesh.size,
                                        spec.mesh.diagonals)
    elif spec.mesh.kind == "aligned":
        points, cells = aligned_lattice(spec.size, spec.origin, spec.warp_angle, spec.mesh.size,
                                        spec.mesh.diagonals)
    elif spec.mesh.kind == "file":
        try:
            points, cells = read_mesh_file(spec.mesh.path)
        except ValueError as exc:
            raise SceneError(f"ply '{spec.name}': {exc}") from None
        frac = fibre_alignment(points, cells, spec.warp_angle)
        if frac < 0.99:
            log(f"warning: ply '{spec.name}': mesh file {spec.mesh.path} is {100 * frac:.0f} % "
                f"fibre-aligned: expect membrane shear locking (docs/method.md §5)")
    else:
        points, cells = unstructured_mesh(spec.size, spec.origin, spec.mesh.size)
        frac = fibre_alignment(points, cells, spec.warp_angle)
        log(f"warning: ply '{spec.name}' uses an unstructured mesh ({100 * frac:.0f} % of the "
            f"triangles fibre-aligned): expect membrane shear locking (docs/method.md §5)")
    check_mesh(spec.name, points, cells)
    return points, cells


def check_mesh(name, points, cells) -> None:
    """Refuse an empty mesh or one with inverted (clockwise) or degenerate triangles."""
    if len(cells) == 0:
        raise SceneError(f"ply '{name}': the mesh is empty")
    q = mesh_quality(points, cells)
    if q["num_inverted"] or not q["min_area"] > 0.0:
        raise SceneError(f"ply '{name}': mesh has {q['num_inverted']} inverted or degenerate "
                         f"triangle(s) (min area {q['min_area']:.3g} mm²)")


def build_plies(scene: Scene, comm, log=print):
    plies = []
    for spec in scene.plies:
        mat = scene.materials[spec.material]
        if comm.rank == 0:
            points, cells = ply_mesh(spec, log)
        else:
            points, cells = np.zeros((0, 2)), np.zeros((0, 3), dtype=np.int64)
        law = fabric_law(mat, scene.solver.tension_stiffness_scaling)
        ply = build_ply(spec.name, comm, points, cells, spec.mesh.degree, law,
                        mat.areal_density, spec.warp_angle, spec.z, scene.solver.mass_scaling)
        if ply.degree == 1 and ply.has_bending:
            ply.yarns = ply_yarn_layout(scene, spec, ply, comm, points, cells)
        if ply.degree == 1 and ply.has_in_plane_bending:
            ply.in_plane_yarns = ply_yarn_layout(scene, spec, ply, comm, points, cells,
                                                 in_plane=True)
        plies.append(ply)
    return plies


def ply_yarn_layout(scene: Scene, spec, ply, comm, points, cells, in_plane: bool = False):
    """The yarn hinges of a P1 bending ply (model/yarn_layout.py), with the line ends its
    clamps and edge moments select (the same boxes as :func:`build_clamps` and
    :func:`build_edge_moments`). ``in_plane``: the hinges of its in-plane yarn bending instead
    (D = in_plane_bending of each family; interior hinges only: no clamp holds the yarns'
    in-plane direction and no edge moment acts on them; its stable-step bound the larger of
    the two families', the clamped nodes left out)."""
    clamps = [NodeSet(c.name, c.box, c.boundary, c.slope == "clamped" and not in_plane,
                      held=c.components == CLAMP_COMPONENTS)
              for c in scene.clamps if c.ply == spec.name]
    moments = ([] if in_plane else
               [NodeSet(e.name, e.box) for e in scene.edge_moments if e.ply == spec.name])
    law = ply.law
    D = ((law.in_plane_bending_warp, law.in_plane_bending_weft) if in_plane
         else (law.D11, law.D22))
    rho = ply.areal_density * ply.mass_scaling
    try:
        layout = yarn_layout(comm, points, cells, ply.X.reshape(-1, 3)[:, :2], ply.n_owned,
                             spec.warp_angle, *D, spec.z, rho, clamps, moments)
    except ValueError as exc:
        raise SceneError(f"ply '{spec.name}': degree 1 with bending: {exc}") from None
    if in_plane:
        # the two families' in-plane hinges act on orthogonal dofs: the larger of their bounds
        # (physics/yarn_inplane_bending.family_eigenvalue_bound), on the whole lattice
        lam = None
        if comm.rank == 0:
            lam = max(global_layout(points, cells, spec.warp_angle, Dw, Df, spec.z, rho,
                                    clamps, [])["eigenvalue"]
                      for Dw, Df in ((D[0], 0.0), (0.0, D[1])))
        layout = dataclasses.replace(layout, eigenvalue=float(comm.bcast(lam, root=0)))
    return layout


def _box_marker(box, tol=1e-9):
    def marker(x):
        return ((x[0] >= box["xmin"] - tol) & (x[0] <= box["xmax"] + tol)
                & (x[1] >= box["ymin"] - tol) & (x[1] <= box["ymax"] + tol))
    return marker


def boundary_facets_in(ply, box=None, boundary=False) -> np.ndarray:
    """Local boundary facets (edges) of the ply whose vertices all lie in ``box`` (then, the
    edge being straight and the box convex, all its P2 nodes too), or every boundary facet if
    ``boundary``."""
    msh = ply.msh
    if boundary:
        return np.asarray(compat.exterior_facets(msh), dtype=np.int32)
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim - 1, tdim)
    return np.asarray(dmesh.locate_entities_boundary(msh, tdim - 1, _box_marker(box)),
                      dtype=np.int32)


def build_edge_moments(scene: Scene, plies, comm) -> list:
    index = {p.name: k for k, p in enumerate(plies)}
    out = []
    for e in scene.edge_moments:
        k = index[e.ply]
        facets = boundary_facets_in(plies[k], e.box)
        if comm.allreduce(int(facets.size), op=MPI.SUM) == 0:
            raise SceneError(f"{scene.path}: [edge_moment '{e.name}'] selects no boundary edge of "
                             f"ply '{e.ply}' (box {e.box})")
        out.append(EdgeMoment(name=e.name, ply=k, facets=facets, moment=e.moment, ramp=e.ramp,
                              ramp_time=e.ramp_time or scene.solver.end_time))
    return out


def build_clamps(scene: Scene, plies, comm) -> list:
    index = {p.name: k for k, p in enumerate(plies)}
    clamps = []
    for c in scene.clamps:
        k = index[c.ply]
        ply = plies[k]
        X = ply.X.reshape(-1, 3)
        mask = np.zeros(X.shape[0], dtype=bool)
        if c.box is not None:
            b, tol = c.box, 1e-9
            mask |= ((X[:, 0] >= b["xmin"] - tol) & (X[:, 0] <= b["xmax"] + tol)
                     & (X[:, 1] >= b["ymin"] - tol) & (X[:, 1] <= b["ymax"] + tol))
        if c.boundary:
            mask[compat.boundary_nodes(ply.V)] = True
        nodes = np.flatnonzero(mask)
        owned = nodes < ply.n_owned
        if comm.allreduce(int(owned.sum()), op=MPI.SUM) == 0:
            raise SceneError(f"{scene.path}: [clamp '{c.name}'] selects no node of ply '{c.ply}' "
                             f"(box {c.box}, boundary = {c.boundary})")
        z = scene.plies[k].z
        A = np.eye(3)
        if c.affine_matrix is not None:
            A[:2, :2] = c.affine_matrix
        clamps.append(Clamp(name=c.name, ply=k, nodes=nodes, owned=owned, X=X[nodes].copy(),
                            center=np.array([c.center[0], c.center[1], z]), A=A,
                            displacement=np.array(c.displacement),
                            rotation_axis=np.array(c.rotation_axis),
                            rotation_angle=np.deg2rad(c.rotation_angle), ramp=c.ramp,
                            ramp_time=c.ramp_time or scene.solver.end_time,
                            affine_path=c.affine_path,
                            facets=(boundary_facets_in(ply, c.box, c.boundary)
                                    if ply.has_bending else None),
                            slope=c.slope == "clamped",
                            components=tuple(CLAMP_COMPONENTS.index(a) for a in c.components)))
    conflicts = clamp_conflicts(clamps, [p.name for p in plies], comm)
    if conflicts:
        raise SceneError(f"{scene.path}: " + "; ".join(conflicts))
    return clamps


def cells_containing(ply, point, tol: float = 1e-10):
    """The local cells of ``ply`` whose flat reference triangle contains ``point`` (X, Y).

    With X = X₀ + J ξ the affine map of a cell (J = [X₁ − X₀, X₂ − X₀]), the point's reference
    coordinates are ξ = J⁻¹ (P − X₀) and it is inside when ξ₁, ξ₂ ≥ −tol and ξ₁ + ξ₂ ≤ 1 + tol.
    Returns (cells, ξ (n_local, 2), J (n_local, 2, 2), vertex coordinates (n_local, 3, 2)) —
    ξ, J and the vertices for every local cell, indexed by the entries of ``cells``."""
    nodes = compat.geometry_cell_nodes(ply.msh)[:ply.cell_dofs.shape[0]]
    xy = ply.msh.geometry.x[:, :2][nodes]
    J = np.stack([xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0]], axis=-1)
    xi = (np.linalg.solve(J, (np.asarray(point) - xy[:, 0])[..., None])[..., 0] if len(xy)
          else np.zeros((0, 2)))
    inside = np.flatnonzero((xi[:, 0] >= -tol) & (xi[:, 1] >= -tol) & (xi.sum(axis=1) <= 1 + tol))
    return inside, xi, J, xy


def shape_functions_at(ply, xi, J):
    """φ_i(ξ) and their reference-plane gradients ∇_X φ_i = (∂φ_i/∂ξ) J⁻¹ (n_dofs, 2) for the
    dofs of a cell of ``ply`` with Jacobian J, at the reference point ξ."""
    tab = compat.lagrange_tabulate(ply.degree, np.asarray(xi)[None, :], 1)[:, 0, :]   # (3, n_dofs)
    return tab[0], np.stack([tab[1], tab[2]], axis=-1) @ np.linalg.inv(J)


class Probe:
    """Position, displacement and shear angle at a reference point of a ply.

    The owning rank evaluates x(P) = Σ φ_i(ξ) x_i and F(P) = Σ x_i ⊗ ∇φ_i(ξ) in the cell that
    contains P (ξ its reference coordinates), γ from :func:`material.shear_angle`; the values
    are then shared with all ranks.
    """

    def __init__(self, name, ply_index, ply, point, z, comm):
        self.name, self.k, self.comm = name, ply_index, comm
        self.X = np.array([point[0], point[1], z])
        inside, xi, J, xy = cells_containing(ply, point, 1e-10)
        # a point on an edge or vertex lies in several cells (F jumps between them): take the
        # one with the lexicographically smallest centroid, whatever the partition
        key = (np.inf, np.inf, comm.rank)
        if inside.size:
            cen = xy[inside].mean(axis=1)
            best = np.lexsort((cen[:, 1], cen[:, 0]))[0]
            key = (float(cen[best, 0]), float(cen[best, 1]), comm.rank)
            inside = inside[best:best + 1]
        key = min(comm.allgather(key))
        if not np.isfinite(key[0]):
            raise SceneError(f"probe '{name}': point {list(point)} is not inside ply '{ply.name}'")
        self.owner = key[2]
        if comm.rank == self.owner:
            c = inside[0]
            self.phi, self.dNdX = shape_functions_at(ply, xi[c], J[c])
            self.dofs = ply.cell_dofs[c]
            self.a1, self.a2 = ply.a1, ply.a2

    def __call__(self, solver) -> dict:
        vals = np.zeros(4)
        if self.comm.rank == self.owner:
            x = solver.plies[self.k].ply.x.reshape(-1, 3)[self.dofs]
            pos = self.phi @ x
            F = x.T @ self.dNdX
            vals[:3] = pos
            vals[3] = np.degrees(shear_angle(F[None], self.a1[None], self.a2[None])[0])
        vals = self.comm.bcast(vals, root=self.owner)
        return {"position": vals[:3].tolist(), "displacement": (vals[:3] - self.X).tolist(),
                "shear_angle_deg": float(vals[3])}


def build_probes(scene: Scene, plies, comm) -> dict:
    index = {p.name: k for k, p in enumerate(plies)}
    z = {p.name: p.z for p in scene.plies}
    return {p.name: Probe(p.name, index[p.ply], plies[index[p.ply]], p.point, z[p.ply], comm)
            for p in scene.probes}


def build_tools(scene: Scene, comm, out_dir=None, log=print) -> list:
    """The solver's tools (punch: prescribed stroke; die: fixed; holder: gap or force) for a
    scene's [tooling], as exact primitives or (representation = "mesh") gmsh surfaces meshed
    by meshes/hemisphere_tooling.py on rank 0 and read by every rank."""

    t = scene.tooling
    if t is None:
        return mesh_file_tools(scene)
    ht = hemisphere_tooling(scene)
    if t.representation == "analytic":
        punch, die, holder = ht.tools()
    else:
        script = Path(__file__).resolve().parents[2] / "meshes" / "hemisphere_tooling.py"
        base = Path(out_dir or scene.output.directory)
        directory = base.parent / f"{base.name}_tooling"   # outside the run's staged directory
        paths = None
        if comm.rank == 0:
            spec = importlib.util.spec_from_file_location("_hemisphere_tooling", script)
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            paths = {k: str(v) for k, v in mod.build_tooling(ht, directory, size=t.mesh_size).items()}
            log(f"tooling meshed at {t.mesh_size:g} mm into {directory}")
        paths = comm.bcast(paths, root=0)
        punch, die, holder = (MeshedTool.from_file(paths[k], name=k)
                              for k in ("punch", "die", "holder"))
    duration = t.punch_time or scene.solver.end_time
    motion = PrescribedMotion(t.punch_stroke, duration, (0.0, 0.0, -1.0), t.punch_ramp)
    tools = [Tool("punch", punch, motion="prescribed", prescribed=motion),
             Tool("die", die, motion="fixed")]
    if t.holder.mode == "force":
        # mass 0: a steel ring of the holder's dimensions (HemisphereTooling.holder_mass)
        tools.append(Tool("holder", holder, motion="force", force=t.holder.force,
                          force_ramp_time=t.holder.ramp_time,
                          mass=t.holder.mass if t.holder.mass > 0.0 else ht.holder_mass()))
    else:
        tools.append(Tool("holder", holder, motion="fixed"))
    return tools + mesh_file_tools(scene)


def mesh_file_tools(scene: Scene) -> list:
    """The solver's tools of the scene's [[tool]] tables: each surface mesh file read by every
    rank (:class:`tools.MeshedTool`, checked for orientation and closedness), placed at its
    ``translation``, with its motion and friction (not given: None, the solver's tool friction,
    i.e. [tooling] tool_friction or 0.2)."""

    out = []
    for ts in scene.tools:
        where = f"{scene.path}: [tool '{ts.name}']"
        try:
            geometry = MeshedTool.from_file(ts.path, name=ts.name, translation=ts.translation,
                                            flip=ts.flip)
        except ToolMeshError as exc:
            raise SceneError(f"{where} file: {exc}") from None
        if ts.motion == "prescribed":
            d = np.asarray(ts.displacement, dtype=float)
            stroke = float(np.linalg.norm(d))
            motion = PrescribedMotion(stroke, ts.time or scene.solver.end_time,
                                      tuple(d / stroke) if stroke > 0.0 else (0.0, 0.0, -1.0),
                                      ts.ramp)
            out.append(Tool(ts.name, geometry, motion="prescribed", prescribed=motion,
                            friction=ts.friction))
        elif ts.motion == "force":
            mass = ts.mass
            if mass <= 0.0:
                if not geometry.closed:
                    raise SceneError(f"{where} mass: a force-controlled tool needs a mass: its mesh "
                                     f"is an open surface, so it has no volume to take it from")
                mass = STEEL_DENSITY * geometry.enclosed_volume
            out.append(Tool(ts.name, geometry, motion="force", force=ts.force,
                            force_ramp_time=ts.ramp_time, mass=mass, friction=ts.friction))
        else:
            out.append(Tool(ts.name, geometry, motion="fixed", friction=ts.friction))
    return out


def check_tool_clearance(scene: Scene, plies, tools, comm) -> None:
    """Refuse a ply that starts inside a [[tool]]: a node whose mid-surface is closer to the
    tool than half the ply thickness (beyond 5 % of it, the penetration limit of the contact)
    would start with a penalty force of order α m/Δt² · h and blow the ply away."""
    names = {ts.name for ts in scene.tools}
    for tool in tools:
        if tool.name not in names:
            continue
        for k, p in enumerate(plies):
            h = scene.materials[scene.plies[k].material].thickness
            X = p.X.reshape(-1, 3)[:p.n_owned]
            g = tool.geometry.gap(X)[0] if len(X) else np.zeros(0)
            pen = (0.5 * h - g) / h if len(g) else np.zeros(0)
            if not tool.geometry.closed:
                # behind an open surface, far from it, a node is not in contact (the search
                # radius is a few thicknesses): only nodes through the sheet count
                pen[g < -2.0 * h] = -np.inf
            i = int(np.argmax(pen)) if len(pen) else -1
            worst = (float(pen[i]), list(map(float, X[i]))) if i >= 0 else (-np.inf, None)
            worst = max(comm.allgather(worst), key=lambda w: w[0])
            if worst[0] > 0.05:
                raise SceneError(
                    f"{scene.path}: [tool '{tool.name}'] ply '{p.name}' starts inside the tool: "
                    f"at X = [{', '.join(f'{c:g}' for c in worst[1])}] its surface is "
                    f"{worst[0] * h:.3g} mm into it ({100 * worst[0]:.0f} % of the ply "
                    f"thickness {h:g} mm; move the tool (translation) or the ply (ply.z))")


def ply_terms(state, solver_spec, gravity, slope_clamps=(), moments=()) -> list:
    """The force terms of one ply (physics/term.py), in the order their passes run: the
    membrane (with the law), out-of-plane bending (plies with D11, D22 or D12 > 0; its cell
    term fused into the membrane pass), in-plane yarn bending (fused into both where it can),
    gravity and the edge moments. A new term is one more line here.

    ``slope_clamps``: the ply's clamps that hold the slope of their edges (bending plies);
    ``moments``: its :class:`loads.EdgeMoment` loads."""
    ply = state.ply
    if ply.degree == 1 and (ply.has_bending or ply.has_in_plane_bending):
        return p1_ply_terms(state, solver_spec, gravity, slope_clamps, moments)
    alpha = getattr(solver_spec, "bending_penalty", 8.0)
    assembly = getattr(solver_spec, "bending_assembly", "numba")
    membrane = MembraneTerm(state, solver_spec.assembly)
    terms = [membrane]
    bending = None
    if ply.has_bending:
        bending = BendingTerm(state, slope_clamps, [m.facets for m in moments], alpha, assembly)
        membrane.bending = bending
        terms.append(bending)
    if ply.has_in_plane_bending:
        terms.append(InPlaneBendingTerm(state, alpha, assembly, membrane, bending))
    terms.append(GravityTerm(ply, gravity))
    if moments:
        terms.append(EdgeMomentTerm(bending, moments))
    return terms


def p1_ply_terms(state, solver_spec, gravity, slope_clamps=(), moments=()) -> list:
    """The force terms of a P1 ply with bending: the membrane, the rotation-free yarn bending
    of its yarn lines (physics/yarn_bending.py; the virtual nodes of its slope clamps' line
    ends move with those clamps; plies with D11 or D22 > 0), the in-plane yarn bending of its
    hinges (physics/yarn_inplane_bending.py; plies with in_plane_bending > 0), gravity and the
    edge moments on its line ends."""
    ply = state.ply
    comm = ply.msh.comm
    membrane = MembraneTerm(state, solver_spec.assembly)
    terms = [membrane]
    bending = None
    if ply.has_bending:
        y = ply.yarns
        if y is None:
            raise ValueError(f"ply '{ply.name}': degree 1 with bending needs its yarn hinges "
                             f"(model.build.ply_yarn_layout)")
        by_name = {c.name: c for c in slope_clamps}
        names = np.asarray(y.virtual_clamp, dtype=object)
        virtual_clamps = [(by_name[name], np.flatnonzero(names == name))
                          for name in dict.fromkeys(y.virtual_clamp) if name in by_name]
        bending = YarnBending(ply, y.hinges, y.virtual, virtual_clamps, y.n_owned, y.halo,
                              y.eigenvalue, comm)
        terms.append(bending)
    if ply.has_in_plane_bending:
        g = ply.in_plane_yarns
        if g is None:
            raise ValueError(f"ply '{ply.name}': degree 1 with in-plane bending needs its yarn "
                             f"hinges (model.build.ply_yarn_layout)")
        terms.append(YarnInPlaneBending(ply, g.hinges, g.n_owned, g.halo, g.eigenvalue, comm,
                                        membrane))
    terms.append(GravityTerm(ply, gravity))
    if moments:
        y = ply.yarns
        loads = {m.name: m for m in moments}
        terms.append(YarnEdgeMoment(bending, y.moment_ends,
                                    [loads[name] for name in y.moment_names], comm))
    return terms
