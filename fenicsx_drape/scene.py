"""Scene files (TOML, docs/scene-format.md) → validated dataclasses.

One scene file describes one run, in mm, N, s, t. Unknown keys are errors; every error names
the file, the table and the key. The scene is parsed once here and passed on as data.

``--set a.b=value`` overrides any key by its dotted path before validation. Arrays of tables are
addressed by index or by their ``name``: ``ply.0.warp_angle=45`` or ``ply.ply0.warp_angle=45``;
the value is read as a TOML value (``1e-3``, ``[1, 2]``, ``"smooth"``), or as a string.

Every default of a key is written once, in the dataclasses below; the validation reads it from
there (:func:`spec_default`). Where the plies start (the stack on the die) is the model's
(fenicsx_drape/model/placement.py), not the scene's.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fenicsx_drape.model.outline import OutlineError, check_outline, read_dxf_outline
from fenicsx_drape.physics.contact.penalty import (ALPHA_PLY, ALPHA_TOOL, PLY_FRICTION, SKIN,
                                                   penalty_bound)
from fenicsx_drape.physics.contact.kinematic import (MAX_SWEEPS, METHODS as CONTACT_METHODS,
                                                     PENALTY, SUPPORT_FRACTION)
from fenicsx_drape.tools.hemisphere import HemisphereTooling


class SceneError(ValueError):
    """A scene that cannot be run: the message names the file and the offending key."""


# --- dataclasses -------------------------------------------------------------------------------

@dataclass
class MaterialSpec:
    name: str
    areal_density: float           # t/mm²
    thickness: float               # mm
    C11: float                     # N/mm
    C22: float
    C12_polynomial: list | None    # N/mm, coefficients in |γ| (rad), lowest power first
    C12_table: list | None         # [[γ (rad), C12 (N/mm)], ...]
    D11: float = 0.0               # N·mm
    D22: float = 0.0
    D12: float = 0.0
    compression_factor: float = 1.0
    in_plane_bending: tuple = (0.0, 0.0)   # N·mm, (warp, weft): in-plane yarn bending


@dataclass
class MeshSpec:
    kind: str = "aligned"          # "aligned" (fibre-aligned lattice), "unstructured" (gmsh), "file"
    size: float = 2.5              # mm
    degree: int = 1
    path: str | None = None        # kind = "file": a flat triangle mesh (gmsh .msh, … via meshio)
    diagonals: str = "one_way"     # kind = "aligned": "one_way" | "centre" (plies.aligned_lattice)


@dataclass
class PlySpec:
    name: str
    material: str
    size: tuple[float, float]
    origin: tuple[float, float] = (0.0, 0.0)
    z: float = 0.0
    warp_angle: float = 0.0        # degrees from the x axis; weft at +90°
    mesh: MeshSpec = field(default_factory=MeshSpec)
    # ((x, y), ...) counter-clockwise reference polygon (mm) when the ply is cut to an outline
    # (model/outline.py); size and origin are then its bounding box
    outline: tuple | None = None


#: the displacement components a clamp can hold (ClampSpec.components), in this order
CLAMP_COMPONENTS = ("x", "y", "z")


@dataclass
class ClampSpec:
    """Prescribed motion of a node set: x(t) = c + Q(s·θ) (I + s(A − I)) (X − c) + s·u.

    ``s(t)`` is the ramp (smooth step, linear, or 1), A the in-plane affine map (identity by
    default), u the translation reached at the end of the ramp and Q(s·θ) an optional rigid
    rotation about ``rotation_axis`` through the centre c (ramped with the same s). Only the
    ``components`` of the nodes follow it (a symmetry or guide condition when fewer than three);
    the others are free nodes' components.
    """

    name: str
    ply: str
    box: dict | None = None        # {xmin, xmax, ymin, ymax} in reference coordinates
    boundary: bool = False         # all boundary nodes of the ply
    displacement: tuple = (0.0, 0.0, 0.0)
    affine_matrix: np.ndarray | None = None
    center: tuple = (0.0, 0.0)
    affine_path: str = "linear"    # "linear": (I + s(A − I)); "pinned_frame": columns turn at ramped length
    rotation_axis: tuple = (0.0, 0.0, 1.0)
    rotation_angle: float = 0.0    # degrees
    ramp: str = "smooth"
    ramp_time: float | None = None
    slope: str = "clamped"         # bending plies: "clamped" (edge tangent prescribed) or "free"
    # the components of x̂(t) the nodes follow (the others are free); fewer than three: no
    # rotation, slope "free", no displacement along a free component
    components: tuple = CLAMP_COMPONENTS


@dataclass
class EdgeMomentSpec:
    """A moment per unit reference length on the ply's boundary edges inside ``box`` (all of
    an edge's nodes in the box), N·mm/mm, ramped like a clamp: m(t) = s(t)·moment. A follower
    moment about the edge tangent; positive rolls the edge towards the ply's +z (reference
    normal) side. Needs a bending ply."""

    name: str
    ply: str
    box: dict
    moment: float
    ramp: str = "smooth"
    ramp_time: float | None = None


@dataclass
class ProbeSpec:
    name: str
    ply: str
    point: tuple[float, float]


@dataclass
class SolverSpec:
    end_time: float
    time_step_safety: float = 0.9
    time_step: float = 0.0         # 0: automatic
    mass_scaling: float = 1.0
    damping: float = 0.0           # 1/s, mass-proportional
    assembly: str = "fast"         # "fast" (numba cell loops) or "ufl" (dolfinx assembly)
    history_points: int = 200      # samples of reactions/probes/energies over the run
    progress_interval: float = 5.0  # seconds of wall time between progress lines (0: off)
    bending_penalty: float = 8.0   # α of the interior-penalty edge terms (docs/method.md §4b)
    # bending force: "numba" (hand-written cell loops) or "ufl" (dolfinx assembly of the forms,
    # the definition; same force to round-off)
    bending_assembly: str = "numba"
    # multiplies C11 and C22 of every material (tension-stiffness scaling, docs/method.md §6): a
    # stated speed-up for problems governed by bending and shear (static cantilevers), whose
    # effect is measured by tests/test_cantilever.py (independence of the tip from C11, C22)
    tension_stiffness_scaling: float = 1.0
    # the yarn tension (C11, C22): "explicit" in the membrane force, or "implicit", resolved
    # after the explicit predictor of every other force along each warp and weft line
    # (docs/implicit-tension.md; P1 aligned-lattice plies, any number of processes), so that it no longer
    # bounds the step; its line solve stops at this residual (a strain) or after this many
    # warp/weft sweeps
    yarn_tension: str = "explicit"
    yarn_tension_tolerance: float = 1e-7
    yarn_tension_max_sweeps: int = 50
    # with the kinematic contact: the rounds of tension solve and contact pass a step
    # (solver.tension_step.CoupledProjection); 0: up to yarn_tension_max_sweeps of them where
    # there is neither ply–ply contact nor a force-controlled tool, the two one after the other
    # (one pass each) where there is; N ≥ 1: at most N rounds in every scene
    yarn_tension_contact_rounds: int = 0
    # run health (checked at every history sample; a breach stops the run, naming it):
    max_fibre_strain: float = 0.2      # |λ − 1| of warp or weft at any point
    min_area_ratio: float = 0.02       # J = current / reference area at any point (collapse)
    max_energy_error: float = 0.1      # |W_ext − W_int − K − W_damp − …| / W_ext
    max_kinetic_ratio: float = 0.0     # K/U after the first 10 % of the run (0: off; monitors.py)
    # lower the step when shear or stretch brings the critical step of the deformed plies below
    # it (checked at every history sample; solver.time_step.follow_stable_step)
    adaptive_time_step: bool = True
    # ... but a run whose stable step falls below this fraction of its first step stops with an
    # error (cells collapsing: a smaller step does not cure it, the run would only crawl)
    min_time_step_ratio: float = 0.2


@dataclass
class OutputSpec:
    directory: str = "results"     # the scene's default: results/<scene name>
    frames: int = 20
    fields: tuple = ("displacement", "shear_angle", "fibre_directions", "N")
    checkpoint_every: int = 0      # steps between checkpoints DIR/checkpoint.h5 (0: none)
    checkpoint_interval: float = 0.0   # seconds of wall time between checkpoints (0: none)


@dataclass
class HolderSpec:
    """Blank holder control: "gap" (held at ``gap`` mm above the stack top, i.e. fixed) or
    "force" (a rigid body pushed down by ``force`` N, z̈ = (R_z − F)/mass; mass 0: a steel
    ring of the holder's dimensions, :meth:`tools.HemisphereTooling.holder_mass`, about 20 kg
    for the default tooling)."""

    mode: str = "gap"
    force: float = 100.0           # N (mode = "force")
    gap: float = 0.0               # mm above the stack top (mode = "gap"; initial gap in "force")
    mass: float = 0.0              # t; 0: a steel ring of the holder's dimensions
    ramp_time: float = 0.0         # s, force ramped smoothly over this time (0: at once)


@dataclass
class ToolingSpec:
    """[tooling]: rigid tools (docs/method.md §7). kind = "hemisphere": ``dimensions`` are the
    keyword arguments of :class:`tools.HemisphereTooling` (only the ones given; n_plies and
    ply_thickness come from the plies)."""

    kind: str = "hemisphere"
    representation: str = "analytic"   # "analytic" (exact primitives) or "mesh" (gmsh surfaces)
    mesh_size: float = 4.0             # mm, representation = "mesh"
    dimensions: dict = field(default_factory=dict)
    punch_stroke: float = HemisphereTooling.stroke     # mm, downwards
    punch_time: float = 0.0            # s over which the stroke is applied (0: solver.end_time)
    punch_ramp: str = "smooth"
    holder: HolderSpec = field(default_factory=HolderSpec)
    tool_friction: float = 0.2
    place_plies: bool = True           # each ply at its stack position (order of [[ply]];
    #                                    model/placement.py), not at its z


@dataclass
class ToolSpec:
    """[[tool]]: a rigid tool given as a surface mesh file (gmsh .msh or any format meshio
    reads), with or without [tooling]: closest-point contact with every ply
    (:class:`tools.MeshedTool`; normals out of the tool material, ``flip`` reverses them).

    ``motion``: "fixed"; "prescribed", u(t) = s(t/time)·``displacement`` from the file's
    position (s the ``ramp``); or "force", a rigid body pushed along −z by ``force`` N,
    z̈ = (R_z − F(t))/mass, like a force-controlled blank holder (mass 0: the mesh's enclosed
    volume in steel, which needs a closed surface)."""

    name: str
    path: str
    flip: bool = False
    translation: tuple = (0.0, 0.0, 0.0)   # mm, added to the file's coordinates
    motion: str = "fixed"
    displacement: tuple = (0.0, 0.0, 0.0)  # mm, motion = "prescribed"
    ramp: str = "smooth"
    time: float = 0.0                      # s over which the displacement is applied (0: end_time)
    force: float = 0.0                     # N along −z, motion = "force"
    mass: float = 0.0                      # t, motion = "force" (0: enclosed volume in steel)
    ramp_time: float = 0.0                 # s, force ramped smoothly over this time
    friction: float | None = None          # Coulomb coefficient with the plies (None: [tooling]
    #                                        tool_friction, whose default holds without [tooling])


@dataclass
class ContactSpec:
    """[contact]: penalty factors k = α m/Δt² (defaults: physics/contact/penalty.py),
    ply–ply Coulomb friction, Verlet skin (mm), optional normal damping ratio; ``method``
    "penalty" (those springs) or "kinematic" (contact as a constraint on the step's
    end, physics/contact/kinematic.py: no springs, no bound on the step)."""

    ply_friction: float = PLY_FRICTION
    alpha_tool: float = ALPHA_TOOL
    alpha_ply: float = ALPHA_PLY
    skin: float = SKIN
    damping_ratio: float = 0.0
    ply_contact: bool = True           # false: no ply–ply contact even with several plies
    max_penetration: float = 0.0       # penetration / ply thickness that stops the run (0: off)
    method: str = PENALTY              # "penalty" or "kinematic"
    max_sweeps: int = MAX_SWEEPS       # kinematic: the most sweeps over tools and ply pairs a step
    support_fraction: float = SUPPORT_FRACTION   # kinematic: Σ w_j s_j below a supported slave


@dataclass
class Scene:
    name: str
    path: str
    materials: dict
    plies: list
    clamps: list
    probes: list
    gravity: tuple | None
    solver: SolverSpec
    output: OutputSpec
    raw: dict
    edge_moments: list = field(default_factory=list)
    tooling: ToolingSpec | None = None
    contact: ContactSpec | None = None
    tools: list = field(default_factory=list)      # [[tool]]: ToolSpec


OUTPUT_FIELDS = ("displacement", "position", "shear_angle", "fibre_directions", "N",
                 "fibre_strain", "curvature", "M", "contact_pressure", "in_plane_stability_margin")
#: [tooling] keys of kind = "hemisphere" passed on to :class:`HemisphereTooling` (mm), with the
#: defaults of that class (fenicsx_drape/tools/hemisphere.py).
HEMISPHERE_DIMENSIONS = ("punch_radius", "punch_shank", "clearance", "die_opening_radius",
                         "die_fillet_radius", "die_outer_radius", "die_thickness", "die_top",
                         "holder_inner_radius", "holder_outer_radius", "holder_thickness",
                         "holder_fillet_radius", "stack_offset", "punch_gap")
RAMPS = ("smooth", "linear", "none")
AFFINE_PATHS = ("linear", "pinned_frame")
YARN_TENSION_SCHEMES = ("explicit", "implicit")


# --- reading -----------------------------------------------------------------------------------

def load_scene(path, overrides=()) -> Scene:
    """Read, override (``key=value`` strings) and validate a scene file."""
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"scene file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: malformed TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: not a text file: {exc}") from None
    for item in overrides:
        apply_override(data, item, path)
    return validate(data, str(path))


def apply_override(data: dict, item: str, path="scene") -> None:
    """Apply one ``a.b.c=value`` override to the raw TOML data, in place."""
    if "=" not in item:
        raise SceneError(f"--set {item!r}: expected key=value")
    key, text = item.split("=", 1)
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise SceneError(f"--set {item!r}: empty key")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    node = data
    for depth, p in enumerate(parts[:-1]):
        if isinstance(node, list):
            node = _list_item(node, p, ".".join(parts[:depth + 1]), item)
        elif isinstance(node, dict):
            node = node.setdefault(p, {})
        else:
            raise SceneError(f"--set {item!r}: {'.'.join(parts[:depth])} is not a table")
    last = parts[-1]
    if isinstance(node, list):
        raise SceneError(f"--set {item!r}: {key} names a whole table of an array; give a key")
    if not isinstance(node, dict):
        raise SceneError(f"--set {item!r}: {'.'.join(parts[:-1])} is not a table")
    node[last] = value


def _list_item(items: list, p: str, where: str, item: str):
    if p.isdigit() and int(p) < len(items):
        return items[int(p)]
    for entry in items:
        if isinstance(entry, dict) and entry.get("name") == p:
            return entry
    raise SceneError(f"--set {item!r}: no entry {p!r} in {where.rsplit('.', 1)[0]}")


# --- validation helpers ------------------------------------------------------------------------

class _Table:
    """Reads keys of one TOML table with type checks; reports unknown keys."""

    def __init__(self, data, where: str, file: str):
        if not isinstance(data, dict):
            raise SceneError(f"{file}: [{where}] must be a table, got {type(data).__name__}")
        self.data, self.where, self.file, self.used = data, where, file, set()

    def err(self, key, msg):
        return SceneError(f"{self.file}: [{self.where}] {key}: {msg}")

    def get(self, key, kind, default=..., positive=False, nonneg=False):
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise self.err(key, "missing (required)")
            return default
        v = self.data[key]
        if kind is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise self.err(key, f"expected a number, got {v!r}")
            v = float(v)
            if not math.isfinite(v):
                raise self.err(key, f"must be finite, got {v}")
            if positive and v <= 0.0:
                raise self.err(key, f"must be > 0, got {v}")
            if nonneg and v < 0.0:
                raise self.err(key, f"must be >= 0, got {v}")
        elif kind is int:
            if isinstance(v, bool) or not isinstance(v, int):
                raise self.err(key, f"expected an integer, got {v!r}")
            if positive and v <= 0:
                raise self.err(key, f"must be > 0, got {v}")
            if nonneg and v < 0:
                raise self.err(key, f"must be >= 0, got {v}")
        elif kind is str:
            if not isinstance(v, str):
                raise self.err(key, f"expected a string, got {v!r}")
        elif kind is bool:
            if not isinstance(v, bool):
                raise self.err(key, f"expected true or false, got {v!r}")
        elif kind is dict:
            if not isinstance(v, dict):
                raise self.err(key, f"expected a table, got {v!r}")
        return v

    def field(self, cls, key, kind, attr=None, **checks):
        """:meth:`get` with the default of the field ``attr`` (default: ``key``) of ``cls``."""
        return self.get(key, kind, spec_default(cls, attr or key), **checks)

    def choice(self, cls, key, choices, attr=None):
        """:func:`_choice` with the default of the field ``attr`` (default: ``key``) of ``cls``."""
        return _choice(self, key, choices, spec_default(cls, attr or key))

    def vector(self, key, n, default=...):
        v = self.get(key, list, default) if key in self.data or default is ... else default
        self.used.add(key)
        if v is default and key not in self.data:
            return default
        if not isinstance(v, list) or len(v) != n or any(
                isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c)
                for c in v):
            raise self.err(key, f"expected {n} numbers, got {v!r}")
        return tuple(float(c) for c in v)

    def finish(self):
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise SceneError(f"{self.file}: [{self.where}] unknown key(s): {', '.join(unknown)}")


def spec_default(cls, attr: str):
    """The default of the field ``attr`` of the dataclass ``cls`` (the one place it is written)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == attr)
    return f.default_factory() if f.default is dataclasses.MISSING else f.default


def _box(t: _Table, where: str):
    """A ``box = {xmin, xmax, ymin, ymax}`` table of reference coordinates (a missing bound:
    unbounded on that side)."""
    b = _Table(t.get("box", dict), where, t.file)
    box = {k: b.get(k, float, default) for k, default in
           (("xmin", -math.inf), ("xmax", math.inf), ("ymin", -math.inf), ("ymax", math.inf))}
    b.finish()
    if box["xmin"] > box["xmax"] or box["ymin"] > box["ymax"]:
        raise t.err("box", f"empty box {box}")
    return box


def _choice(table: _Table, key, choices, default):
    v = table.get(key, str, default)
    if v not in choices:
        raise table.err(key, f"must be one of {', '.join(choices)}, got {v!r}")
    return v


# --- validation --------------------------------------------------------------------------------

def validate(data: dict, file: str = "scene") -> Scene:
    """Check every key of the raw TOML data and build the :class:`Scene`."""
    top = _Table(data, "top level", file)
    for key in ("scene", "material", "ply", "clamp", "gravity", "solver", "output", "probe",
                "edge_moment", "tooling", "contact", "tool"):
        top.used.add(key)
    top.finish()

    sc = _Table(data.get("scene", {}), "scene", file)
    name = sc.get("name", str, Path(file).stem)
    sc.get("description", str, "")
    sc.finish()

    materials = _materials(data.get("material"), file)
    plies = _plies(data.get("ply"), materials, file)
    ply_names = {p.name for p in plies}
    clamps = _clamps(data.get("clamp", []), ply_names, file)
    probes = _probes(data.get("probe", []), plies, file)
    edge_moments = _edge_moments(data.get("edge_moment", []), plies, materials, file)

    gravity = None
    if "gravity" in data:
        g = _Table(data["gravity"], "gravity", file)
        gravity = g.vector("acceleration", 3)
        gn = math.sqrt(sum(c * c for c in gravity))
        if 0.0 < gn <= 100.0:
            raise g.err("acceleration", f"|g| = {gn:g} mm/s² looks like m/s²: lengths are in mm, "
                                        f"so Earth's gravity is 9810 mm/s²")
        g.finish()

    solver = _solver(data.get("solver"), file)
    _check_yarn_tension(solver, plies, file)
    tooling = _tooling(data["tooling"], plies, materials, file) if "tooling" in data else None
    if tooling is None or not tooling.place_plies:
        # (a stack placed by [tooling] has its plies one thickness apart: model/placement.py)
        _check_overlaps(plies, materials, file)
    tools = _tools(data.get("tool", []), tooling, file)
    contact = (_contact(data.get("contact"), file)
               if ("contact" in data or tooling or tools) else None)
    _check_partial_clamps(clamps, contact, file)
    out = _Table(data.get("output", {}), "output", file)
    fields = out.get("fields", list, list(spec_default(OutputSpec, "fields")))
    bad = [f for f in fields if f not in OUTPUT_FIELDS]
    if bad:
        raise out.err("fields", f"unknown field(s) {bad}; known: {', '.join(OUTPUT_FIELDS)}")
    output = OutputSpec(directory=out.get("directory", str,
                                          f"{spec_default(OutputSpec, 'directory')}/{name}"),
                        frames=out.field(OutputSpec, "frames", int),
                        fields=tuple(fields),
                        checkpoint_every=out.field(OutputSpec, "checkpoint_every", int),
                        checkpoint_interval=out.field(OutputSpec, "checkpoint_interval", float,
                                                      nonneg=True))
    if output.frames < 0:
        raise out.err("frames", f"must be >= 0, got {output.frames}")
    if output.checkpoint_every < 0:
        raise out.err("checkpoint_every", f"must be >= 0 (0: no checkpoints), got "
                                          f"{output.checkpoint_every}")
    out.finish()
    return Scene(name=name, path=file, materials=materials, plies=plies, clamps=clamps,
                 probes=probes, gravity=gravity, solver=solver, output=output,
                 raw=copy.deepcopy(data), edge_moments=edge_moments, tooling=tooling,
                 contact=contact, tools=tools)


def _check_overlaps(plies, materials, file) -> None:
    """Two plies whose rectangles overlap in plan must be at least (h_a + h_b)/2 apart in z
    (mid-surfaces): otherwise they start interpenetrating and contact would blow them apart."""
    for i, a in enumerate(plies):
        for b in plies[i + 1:]:
            ox = min(a.origin[0] + a.size[0], b.origin[0] + b.size[0]) - max(a.origin[0], b.origin[0])
            oy = min(a.origin[1] + a.size[1], b.origin[1] + b.size[1]) - max(a.origin[1], b.origin[1])
            if ox <= 0.0 or oy <= 0.0:
                continue
            need = 0.5 * (materials[a.material].thickness + materials[b.material].thickness)
            gap = abs(a.z - b.z)
            if gap < need * (1.0 - 1e-9):
                raise SceneError(f"{file}: [[ply]] '{a.name}' and '{b.name}' overlap: their "
                                 f"mid-surfaces are {gap:g} mm apart in z where they overlap in "
                                 f"plan, less than the half thicknesses' sum {need:g} mm (set "
                                 f"ply.z, or let [tooling] place_plies stack them)")


def _tooling(raw, plies, materials, file) -> ToolingSpec:
    t = _Table(raw, "tooling", file)
    kind = t.choice(ToolingSpec, "kind", ("hemisphere",))
    rep = t.choice(ToolingSpec, "representation", ("analytic", "mesh"))
    mesh_size = t.field(ToolingSpec, "mesh_size", float, positive=True)
    dims = {}
    for key in HEMISPHERE_DIMENSIONS:
        if key in t.data:
            dims[key] = t.get(key, float)
        t.used.add(key)
    stroke = t.field(ToolingSpec, "punch_stroke", float, nonneg=True)
    punch_time = t.field(ToolingSpec, "punch_time", float, nonneg=True)
    ramp = t.choice(ToolingSpec, "punch_ramp", RAMPS)
    mu = t.field(ToolingSpec, "tool_friction", float, nonneg=True)
    place = t.field(ToolingSpec, "place_plies", bool)
    h = _Table(t.get("holder", dict, {}), "tooling.holder", file)
    holder = HolderSpec(mode=h.choice(HolderSpec, "mode", ("gap", "force")),
                        force=h.field(HolderSpec, "force", float, nonneg=True),
                        gap=h.field(HolderSpec, "gap", float, nonneg=True),
                        mass=h.field(HolderSpec, "mass", float, nonneg=True),
                        ramp_time=h.field(HolderSpec, "ramp_time", float, nonneg=True))
    h.finish()
    t.finish()
    thick = {materials[p.material].thickness for p in plies}
    if len(thick) != 1:
        raise t.err("kind", f"the hemisphere stack needs plies of one thickness, got {sorted(thick)}")
    try:
        ht = HemisphereTooling(stroke=stroke, n_plies=len(plies), ply_thickness=thick.pop(),
                               holder_gap=holder.gap, **dims)
    except ValueError as exc:
        raise t.err(", ".join(sorted(dims)) or "kind", str(exc)) from None
    if not place:
        # plies placed by hand (ply.z): none may start inside a tool (die below, holder and
        # punch tip above); the tolerance admits plies exactly touching a tool. (Placed plies
        # lie on the die: fenicsx_drape/model/placement.py.)
        tol = 1e-6 * max(1.0, ht.stack_thickness)
        for p in plies:
            hp = materials[p.material].thickness
            lo, hi = p.z - 0.5 * hp, p.z + 0.5 * hp
            if lo < ht.die_top - tol:
                raise t.err("place_plies", f"ply '{p.name}' starts inside the die: its underside "
                                           f"z - h/2 = {lo:g} mm is below the die top {ht.die_top:g} mm")
            if hi > ht.holder_bottom + tol:
                raise t.err("place_plies", f"ply '{p.name}' starts inside the blank holder: its top "
                                           f"z + h/2 = {hi:g} mm is above the holder's underside "
                                           f"{ht.holder_bottom:g} mm (holder gap above a "
                                           f"{ht.stack_thickness:g} mm stack)")
            if hi > ht.punch_tip + tol:
                raise t.err("place_plies", f"ply '{p.name}' starts inside the punch: its top "
                                           f"z + h/2 = {hi:g} mm is above the punch tip "
                                           f"{ht.punch_tip:g} mm")
    return ToolingSpec(kind=kind, representation=rep, mesh_size=mesh_size, dimensions=dims,
                       punch_stroke=stroke, punch_time=punch_time, punch_ramp=ramp,
                       holder=holder, tool_friction=mu, place_plies=place)


TOOL_MOTIONS = ("fixed", "prescribed", "force")


def _tools(raw, tooling, file) -> list:
    """[[tool]] tables → :class:`ToolSpec` (the file is read when the run is prepared)."""
    if not isinstance(raw, list):
        raise SceneError(f"{file}: tool must be an array of tables [[tool]]")
    taken = {"punch", "die", "holder"} if tooling is not None else set()
    out = []
    for i, traw in enumerate(raw):
        t = _Table(traw, f"tool {i}", file)
        name = t.get("name", str, f"tool{i}")
        t.where = f"tool '{name}'"
        if name in taken or any(o.name == name for o in out):
            raise t.err("name", f"duplicate tool name {name!r}"
                                + (" ([tooling] has punch, die and holder)" if name in taken else ""))
        path = t.get("file", str)
        resolved = Path(file).parent / path
        if not resolved.is_file():
            raise t.err("file", f"tool mesh file not found: {resolved}")
        motion = t.choice(ToolSpec, "motion", TOOL_MOTIONS)
        spec = ToolSpec(name=name, path=str(resolved), flip=t.field(ToolSpec, "flip", bool),
                        translation=t.vector("translation", 3,
                                             spec_default(ToolSpec, "translation")),
                        motion=motion, friction=t.field(ToolSpec, "friction", float, nonneg=True))
        if motion == "prescribed":
            spec.displacement = t.vector("displacement", 3)
            spec.ramp = t.choice(ToolSpec, "ramp", RAMPS)
            spec.time = t.field(ToolSpec, "time", float, nonneg=True)
        if motion == "force":
            spec.force = t.get("force", float, nonneg=True)
            spec.mass = t.field(ToolSpec, "mass", float, nonneg=True)
            spec.ramp_time = t.field(ToolSpec, "ramp_time", float, nonneg=True)
        for key, needs in (("displacement", "prescribed"), ("ramp", "prescribed"),
                           ("time", "prescribed"), ("force", "force"), ("mass", "force"),
                           ("ramp_time", "force")):
            if key in t.data and motion != needs:
                raise t.err(key, f"only for motion = \"{needs}\" (this tool's motion is "
                                 f"\"{motion}\")")
        t.finish()
        out.append(spec)
    return out


def _contact(raw, file) -> ContactSpec:
    t = _Table(raw if raw is not None else {}, "contact", file)
    c = ContactSpec(ply_friction=t.field(ContactSpec, "ply_friction", float, nonneg=True),
                    alpha_tool=t.field(ContactSpec, "alpha_tool", float, positive=True),
                    alpha_ply=t.field(ContactSpec, "alpha_ply", float, positive=True),
                    skin=t.field(ContactSpec, "skin", float, positive=True),
                    damping_ratio=t.field(ContactSpec, "damping_ratio", float, nonneg=True),
                    ply_contact=t.field(ContactSpec, "ply_contact", bool),
                    max_penetration=t.field(ContactSpec, "max_penetration", float, nonneg=True),
                    method=t.choice(ContactSpec, "method", CONTACT_METHODS),
                    max_sweeps=t.field(ContactSpec, "max_sweeps", int, positive=True),
                    support_fraction=t.field(ContactSpec, "support_fraction", float,
                                             positive=True))
    if c.support_fraction > 1.0:
        raise t.err("support_fraction", f"must be in (0, 1], got {c.support_fraction}")
    for key in ("alpha_tool", "alpha_ply"):
        if getattr(c, key) >= penalty_bound(0.0):
            raise t.err(key, f"must be < {penalty_bound(0.0):g} (k = α m/Δt² must not lower the "
                             f"time step; contact.py), got {getattr(c, key)}")
    t.finish()
    return c


def _materials(raw, file) -> dict:
    if not raw:
        raise SceneError(f"{file}: no [material.NAME] table: every ply needs a material")
    if not isinstance(raw, dict):
        raise SceneError(f"{file}: [material] must be tables [material.NAME]")
    out = {}
    for mname, mraw in raw.items():
        t = _Table(mraw, f"material.{mname}", file)
        rho = t.get("areal_density", float, positive=True)
        if rho > 1e-6:
            raise t.err("areal_density", f"{rho:g} t/mm² is {rho * 1e9:g} kg/m²: units are t/mm² "
                                         f"(G1151: 6.3e-10 t/mm² = 0.63 kg/m²; divide kg/m² by 1e9)")
        thick = t.get("thickness", float, positive=True)
        if thick > 50.0:
            raise t.err("thickness", f"{thick:g} mm is not a ply thickness: units are mm "
                                     f"(G1151: 1.3 mm)")
        C11 = t.get("C11", float, positive=True)
        C22 = t.get("C22", float, positive=True)
        t.used.add("C12")
        if "C12" not in t.data:
            raise t.err("C12", "missing (required): a polynomial list or {table = [[γ, C12], …]}")
        c12 = t.data["C12"]
        poly = table = None
        if isinstance(c12, (int, float)) and not isinstance(c12, bool):
            poly = [float(c12)]
        elif isinstance(c12, list):
            if not c12 or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in c12):
                raise t.err("C12", f"polynomial coefficients must be numbers, got {c12!r}")
            poly = [float(c) for c in c12]
        elif isinstance(c12, dict):
            ct = _Table(c12, f"material.{mname}.C12", file)
            rows = ct.get("table", list)
            ct.finish()
            try:
                table = [[float(g), float(v)] for g, v in rows]
            except (TypeError, ValueError):
                raise t.err("C12", f"table must be rows [γ (rad), C12 (N/mm)], got {rows!r}") from None
            if len(table) < 2 or any(b[0] <= a[0] for a, b in zip(table, table[1:])) or table[0][0] < 0:
                raise t.err("C12", "table needs >= 2 rows with γ >= 0 strictly increasing")
        else:
            raise t.err("C12", f"expected a list of polynomial coefficients or a table, got {c12!r}")
        gam = np.linspace(0.0, np.pi / 3, 601)
        vals = (np.polynomial.polynomial.polyval(gam, poly) if poly is not None
                else np.interp(gam, *np.array(table).T))
        if np.min(vals) <= 0.0:
            g_bad = np.degrees(gam[np.argmin(vals)])
            raise t.err("C12", f"shear stiffness must stay > 0 for |γ| in [0, 60°]; it is "
                                f"{np.min(vals):.4g} N/mm at γ = {g_bad:.1f}°")
        D11 = t.field(MaterialSpec, "D11", float, nonneg=True)
        D22 = t.field(MaterialSpec, "D22", float, nonneg=True)
        D12 = t.field(MaterialSpec, "D12", float, nonneg=True)
        cf = t.field(MaterialSpec, "compression_factor", float, positive=True)
        if cf > 1.0:
            raise t.err("compression_factor", f"must be in (0, 1], got {cf}")
        dg = _in_plane_bending(t)
        t.finish()
        out[mname] = MaterialSpec(mname, rho, thick, C11, C22, poly, table, D11, D22, D12, cf, dg)
    return out


def _in_plane_bending(t) -> tuple:
    """``in_plane_bending``: D_g of both yarns (a number) or [warp, weft], N·mm, ≥ 0."""
    t.used.add("in_plane_bending")
    raw = t.data.get("in_plane_bending", list(spec_default(MaterialSpec, "in_plane_bending")))
    vals = raw if isinstance(raw, list) else [raw, raw]
    if (len(vals) != 2 or any(isinstance(v, bool) or not isinstance(v, (int, float))
                              for v in vals)):
        raise t.err("in_plane_bending", f"expected a number or [warp, weft] in N·mm, got {raw!r}")
    if min(vals) < 0.0 or not all(np.isfinite(vals)):
        raise t.err("in_plane_bending", f"must be finite and >= 0 (N·mm), got {raw!r}")
    return (float(vals[0]), float(vals[1]))


def _plies(raw, materials, file) -> list:
    if not raw:
        raise SceneError(f"{file}: no [[ply]]: a scene needs at least one ply")
    if not isinstance(raw, list):
        raise SceneError(f"{file}: ply must be an array of tables [[ply]]")
    plies, names = [], set()
    for i, praw in enumerate(raw):
        t = _Table(praw, f"ply {i}", file)
        name = t.get("name", str, f"ply{i}")
        t.where = f"ply '{name}'"
        if name in names:
            raise t.err("name", f"duplicate ply name {name!r}")
        names.add(name)
        mat = t.get("material", str)
        if mat not in materials:
            raise t.err("material", f"unknown material {mat!r} (defined: {', '.join(materials)})")
        outline = _ply_outline(t, file) if "outline" in t.data else None
        if outline is not None:
            size, origin = tuple(map(float, np.ptp(outline, axis=0))), tuple(map(float, outline.min(0)))
        else:
            size = t.vector("size", 2)
            if min(size) <= 0:
                raise t.err("size", f"must be positive, got {list(size)}")
            origin = t.vector("origin", 2, spec_default(PlySpec, "origin"))
        z = t.field(PlySpec, "z", float)
        warp = t.field(PlySpec, "warp_angle", float)
        m = _Table(t.get("mesh", dict, {}), f"ply '{name}'.mesh", file)
        kind = m.choice(MeshSpec, "kind", ("aligned", "unstructured", "file"))
        msize = m.field(MeshSpec, "size", float, positive=True)
        mspec = materials[mat]
        bending = (mspec.D11 > 0.0 or mspec.D22 > 0.0 or mspec.D12 > 0.0
                   or max(mspec.in_plane_bending) > 0.0)
        # default: P2 where bending needs it (docs/method.md §4), P1 for membrane-only plies
        degree = m.get("degree", int, 2 if bending else spec_default(MeshSpec, "degree"))
        if degree not in (1, 2):
            raise m.err("degree", f"must be 1 or 2, got {degree}")
        diagonals = m.choice(MeshSpec, "diagonals", ("one_way", "centre"))
        if bending and degree == 1:
            # P1: rotation-free yarn bending, out of and within the ply's plane, from node
            # triplets of the aligned lattice's yarn lines (docs/method.md §4c): no twist
            if kind != "aligned":
                raise m.err("degree", f"material {mat!r} has bending stiffness: on degree 1 it "
                                      f"needs mesh.kind = \"aligned\" (its yarn bending follows "
                                      f"the yarn lines of the fibre-aligned lattice), got "
                                      f"{kind!r}; use degree = 2 (P2 C0 interior penalty) on "
                                      f"this mesh")
            if mspec.D12 > 0.0:
                raise m.err("degree", f"material {mat!r} has D12 > 0: twist needs degree 2 (P2 "
                                      f"C0 interior penalty); degree 1 has the warp and weft "
                                      f"bending (D11, D22, in_plane_bending) only")
        mpath = None
        if kind == "file":
            mpath = m.get("path", str)
            resolved = Path(file).parent / mpath
            if not resolved.is_file():
                raise m.err("path", f"mesh file not found: {resolved}")
            mpath = str(resolved)
        elif outline is None and msize > max(size):
            raise m.err("size", f"mesh size {msize} mm is larger than the ply {list(size)}")
        if outline is not None:
            if kind != "aligned":
                raise m.err("kind", f"a ply cut to an outline is meshed by the aligned lattice; "
                                    f"got mesh.kind = {kind!r}")
            try:
                check_outline(outline, msize, "outline")
            except OutlineError as exc:
                raise t.err("outline", str(exc)) from None
            outline = tuple(map(tuple, outline.tolist()))
        m.finish()
        t.finish()
        plies.append(PlySpec(name, mat, size, origin, z, warp, MeshSpec(kind, msize, degree, mpath,
                                                                      diagonals), outline))
    return plies


def _ply_outline(t: _Table, file):
    """[[ply]] outline: ``[[x, y], ...]`` (reference coordinates, mm) or ``{ dxf = "file.dxf",
    layer = "...", units = "mm" }`` (model/outline.py), as a counter-clockwise (n, 2) array."""
    if "size" in t.data or "origin" in t.data:
        raise t.err("outline", "give either outline or size/origin, not both (the outline "
                               "places the ply)")
    raw = t.data["outline"]
    t.used.add("outline")
    try:
        if isinstance(raw, dict):
            o = _Table(raw, f"{t.where}.outline", file)
            dxf = o.get("dxf", str)
            layer = o.get("layer", str, None)
            units = o.get("units", str, None)
            o.finish()
            return read_dxf_outline(Path(file).parent / dxf, layer, units)
        if isinstance(raw, list) and all(
                isinstance(v, list) and len(v) == 2
                and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)
                for v in raw):
            return check_outline(raw)
    except OutlineError as exc:
        raise t.err("outline", str(exc)) from None
    raise t.err("outline", f"expected [[x, y], ...] (mm) or {{ dxf = \"file.dxf\", layer = "
                           f"\"...\" }}, got {raw!r}")


def _clamps(raw, ply_names, file) -> list:
    if not isinstance(raw, list):
        raise SceneError(f"{file}: clamp must be an array of tables [[clamp]]")
    out = []
    for i, craw in enumerate(raw):
        t = _Table(craw, f"clamp {i}", file)
        name = t.get("name", str, f"clamp{i}")
        t.where = f"clamp '{name}'"
        if any(c.name == name for c in out):
            raise t.err("name", f"duplicate clamp name {name!r}")
        ply = t.get("ply", str, next(iter(ply_names)) if len(ply_names) == 1 else ...)
        if ply not in ply_names:
            raise t.err("ply", f"unknown ply {ply!r} (defined: {', '.join(sorted(ply_names))})")
        box = _box(t, f"clamp '{name}'.box") if "box" in t.data else spec_default(ClampSpec, "box")
        boundary = t.field(ClampSpec, "boundary", bool)
        if box is None and not boundary:
            raise t.err("box", "a clamp needs a node set: box = {xmin, xmax, ymin, ymax} or boundary = true")
        disp = t.vector("displacement", 3, spec_default(ClampSpec, "displacement"))
        A = spec_default(ClampSpec, "affine_matrix")
        center, path = spec_default(ClampSpec, "center"), spec_default(ClampSpec, "affine_path")
        if "affine" in t.data:
            a = _Table(t.get("affine", dict), f"clamp '{name}'.affine", file)
            mat = a.get("matrix", list)
            try:
                A = np.array(mat, dtype=float)
            except (TypeError, ValueError):
                A = None
            if A is None or A.shape != (2, 2) or not np.all(np.isfinite(A)):
                raise a.err("matrix", f"expected [[a11, a12], [a21, a22]], got {mat!r}")
            if np.linalg.det(A) <= 0:
                raise a.err("matrix", f"must have a positive determinant (det = {np.linalg.det(A):.4g})")
            center = a.vector("center", 2, spec_default(ClampSpec, "center"))
            path = a.choice(ClampSpec, "path", AFFINE_PATHS, attr="affine_path")
            a.finish()
        axis, angle = spec_default(ClampSpec, "rotation_axis"), spec_default(ClampSpec, "rotation_angle")
        if "rotation" in t.data:
            r = _Table(t.get("rotation", dict), f"clamp '{name}'.rotation", file)
            axis = r.vector("axis", 3)
            if np.linalg.norm(axis) == 0:
                raise r.err("axis", "must not be zero")
            angle = r.get("angle", float)
            if "center" in r.data:
                if A is not None and tuple(r.vector("center", 2)) != tuple(center):
                    raise r.err("center", "must equal affine.center when both are given")
                center = r.vector("center", 2)
            r.finish()
        ramp = t.choice(ClampSpec, "ramp", RAMPS)
        ramp_time = t.field(ClampSpec, "ramp_time", float, positive=True)
        slope = t.choice(ClampSpec, "slope", ("clamped", "free"))
        components = _clamp_components(t)
        if len(components) < len(CLAMP_COMPONENTS):
            slope = _partial_clamp(t, components, disp, slope)
        t.finish()
        out.append(ClampSpec(name, ply, box, boundary, disp, A, center, path, axis, angle, ramp,
                             ramp_time, slope, components))
    return out


def _check_partial_clamps(clamps, contact, file) -> None:
    """Kinematic contact leaves a node with any clamped component to its clamp
    (physics/contact/kinematic.py): the free components of a partial clamp's nodes would go
    through the tools and plies, so the two are refused together."""
    if contact is None or contact.method == PENALTY:
        return
    for c in clamps:
        if len(c.components) < len(CLAMP_COMPONENTS):
            raise SceneError(f"{file}: [clamp '{c.name}'] components: holds only "
                             f"{', '.join(c.components)}, which kinematic contact ([contact] "
                             f"method = \"{contact.method}\") does not support (it leaves a node "
                             f"with a held component to its clamp): hold all three components or "
                             f"use method = \"{PENALTY}\"")


def _clamp_components(t: _Table) -> tuple:
    """A clamp's ``components``: a non-empty list of distinct names among x, y, z (default
    all three), returned in the order x, y, z."""
    default = spec_default(ClampSpec, "components")
    v = t.get("components", list, list(default))
    names = ", ".join(f'"{c}"' for c in CLAMP_COMPONENTS)
    if not isinstance(v, list) or not v:
        raise t.err("components", f"expected a non-empty list of {names}, got {v!r}")
    bad = [c for c in v if c not in CLAMP_COMPONENTS]
    if bad:
        raise t.err("components", f"unknown component(s) {bad!r}; known: {names}")
    twice = sorted({c for c in v if v.count(c) > 1})
    if twice:
        raise t.err("components", f"component(s) given twice: {twice!r}")
    return tuple(c for c in CLAMP_COMPONENTS if c in v)


def _partial_clamp(t: _Table, components, disp, slope) -> str:
    """The checks of a clamp holding only some components; returns its slope ("free": an edge
    tangent is not prescribed by some of the position components). Refused: a rotation (it
    mixes the components, so half of it is no rigid motion), ``slope = "clamped"`` and a
    displacement along a free component (it would be ignored)."""
    held = ", ".join(components)
    if "rotation" in t.data:
        raise t.err("rotation", f"a clamp holding only some components ({held}) cannot rotate: "
                                f"hold all three, or leave out the rotation")
    if "slope" in t.data and slope == "clamped":
        raise t.err("slope", f'a clamp holding only some components ({held}) cannot prescribe '
                             f'the edge tangent: slope = "free" (the default for it)')
    free = [c for k, c in enumerate(CLAMP_COMPONENTS) if c not in components and disp[k] != 0.0]
    if free:
        raise t.err("displacement", f"nonzero along {', '.join(free)}, which the clamp does not "
                                    f"hold (components = {list(components)})")
    return "free"


def _edge_moments(raw, plies, materials, file) -> list:
    if not isinstance(raw, list):
        raise SceneError(f"{file}: edge_moment must be an array of tables [[edge_moment]]")
    by_name = {p.name: p for p in plies}
    out = []
    for i, eraw in enumerate(raw):
        t = _Table(eraw, f"edge_moment {i}", file)
        name = t.get("name", str, f"edge_moment{i}")
        t.where = f"edge_moment '{name}'"
        if any(e.name == name for e in out):
            raise t.err("name", f"duplicate edge_moment name {name!r}")
        ply = t.get("ply", str, plies[0].name if len(plies) == 1 else ...)
        if ply not in by_name:
            raise t.err("ply", f"unknown ply {ply!r}")
        m = materials[by_name[ply].material]
        if not (m.D11 > 0.0 or m.D22 > 0.0 or m.D12 > 0.0):
            raise t.err("ply", f"ply {ply!r} has no bending stiffness: an edge moment needs D11, "
                               f"D22 or D12 > 0")
        box = _box(t, f"edge_moment '{name}'.box")
        moment = t.get("moment", float)
        ramp = t.choice(EdgeMomentSpec, "ramp", RAMPS)
        ramp_time = t.field(EdgeMomentSpec, "ramp_time", float, positive=True)
        t.finish()
        out.append(EdgeMomentSpec(name, ply, box, moment, ramp, ramp_time))
    return out


def _probes(raw, plies, file) -> list:
    if not isinstance(raw, list):
        raise SceneError(f"{file}: probe must be an array of tables [[probe]]")
    by_name = {p.name: p for p in plies}
    out = []
    for i, praw in enumerate(raw):
        t = _Table(praw, f"probe {i}", file)
        name = t.get("name", str, f"probe{i}")
        t.where = f"probe '{name}'"
        if any(p.name == name for p in out):
            raise t.err("name", f"duplicate probe name {name!r}")
        ply = t.get("ply", str, plies[0].name if len(plies) == 1 else ...)
        if ply not in by_name:
            raise t.err("ply", f"unknown ply {ply!r}")
        point = t.vector("point", 2)
        p = by_name[ply]
        if not (p.origin[0] - 1e-9 <= point[0] <= p.origin[0] + p.size[0] + 1e-9
                and p.origin[1] - 1e-9 <= point[1] <= p.origin[1] + p.size[1] + 1e-9):
            raise t.err("point", f"{list(point)} lies outside ply {ply!r}")
        t.finish()
        out.append(ProbeSpec(name, ply, point))
    return out


def _check_yarn_tension(solver: SolverSpec, plies, file) -> None:
    """solver.yarn_tension = "implicit" resolves the tension along the yarn lines of the P1
    aligned lattice (docs/implicit-tension.md): refused on any other ply."""
    if solver.yarn_tension != "implicit":
        return
    for p in plies:
        if p.mesh.kind != "aligned" or p.mesh.degree != 1:
            raise SceneError(
                f"{file}: [solver] yarn_tension = \"implicit\" needs every ply on the aligned "
                f"lattice with degree = 1 (its yarn lines); ply {p.name!r} has mesh kind "
                f"{p.mesh.kind!r}, degree {p.mesh.degree}")


def _solver(raw, file) -> SolverSpec:
    if raw is None:
        raise SceneError(f"{file}: no [solver] table (end_time is required)")
    t = _Table(raw, "solver", file)
    s = SolverSpec(
        end_time=t.get("end_time", float, positive=True),
        time_step_safety=t.field(SolverSpec, "time_step_safety", float, positive=True),
        time_step=t.field(SolverSpec, "time_step", float, nonneg=True),
        mass_scaling=t.field(SolverSpec, "mass_scaling", float, positive=True),
        damping=t.field(SolverSpec, "damping", float, nonneg=True),
        assembly=t.choice(SolverSpec, "assembly", ("fast", "ufl")),
        history_points=t.field(SolverSpec, "history_points", int, positive=True),
        progress_interval=t.field(SolverSpec, "progress_interval", float, nonneg=True),
        bending_penalty=t.field(SolverSpec, "bending_penalty", float, positive=True),
        bending_assembly=t.choice(SolverSpec, "bending_assembly", ("numba", "ufl")),
        tension_stiffness_scaling=t.field(SolverSpec, "tension_stiffness_scaling", float,
                                          positive=True),
        yarn_tension=t.choice(SolverSpec, "yarn_tension", YARN_TENSION_SCHEMES),
        yarn_tension_tolerance=t.field(SolverSpec, "yarn_tension_tolerance", float,
                                       positive=True),
        yarn_tension_max_sweeps=t.field(SolverSpec, "yarn_tension_max_sweeps", int,
                                        positive=True),
        yarn_tension_contact_rounds=t.field(SolverSpec, "yarn_tension_contact_rounds", int,
                                            nonneg=True),
        max_fibre_strain=t.field(SolverSpec, "max_fibre_strain", float, positive=True),
        min_area_ratio=t.field(SolverSpec, "min_area_ratio", float, nonneg=True),
        max_energy_error=t.field(SolverSpec, "max_energy_error", float, positive=True),
        max_kinetic_ratio=t.field(SolverSpec, "max_kinetic_ratio", float, nonneg=True),
        adaptive_time_step=t.field(SolverSpec, "adaptive_time_step", bool),
        min_time_step_ratio=t.field(SolverSpec, "min_time_step_ratio", float, positive=True),
    )
    if s.min_time_step_ratio >= 1.0:
        raise t.err("min_time_step_ratio", f"must be in (0, 1), got {s.min_time_step_ratio}")
    if s.min_area_ratio >= 1.0:
        raise t.err("min_area_ratio", f"must be in [0, 1), got {s.min_area_ratio}")
    if s.time_step_safety > 1.0:
        raise t.err("time_step_safety", f"must be in (0, 1], got {s.time_step_safety}")
    t.finish()
    return s
