r"""The hemisphere forming set-up: every dimension of its punch, die and blank holder, the
stack's place between them and the punch stroke (:class:`HemisphereTooling`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fenicsx_drape.tools.analytic import BlankHolder, Die, Punch
from fenicsx_drape.tools.checks import positive_length
from fenicsx_drape.tools.motion import STEEL_DENSITY, PrescribedMotion


@dataclass
class HemisphereTooling:
    """Every dimension of the hemisphere forming tools (the scene of demos/hemisphere.toml),
    mm. Derived values (None) follow the rules given; ``meshes/hemisphere_tooling.py`` meshes
    the same solids.

    Layout: die top at z = ``die_top``; the stack (``n_plies`` × ``ply_thickness``) lies on it
    from z = die_top + ``stack_offset``; the holder bottom starts ``holder_gap`` above the
    stack top, the punch tip ``punch_gap`` above it; the punch moves ``stroke`` down.
    """

    punch_radius: float = 75.0
    punch_shank: float = 100.0           # cylinder length above the hemisphere's equator
    stroke: float = 75.0
    n_plies: int = 4
    ply_thickness: float = 1.3
    clearance: float = 2.0               # radial clearance punch + stack → die opening
    die_opening_radius: float | None = None   # None: punch radius + stack thickness + clearance
    die_fillet_radius: float = 10.0
    die_outer_radius: float = 230.0      # covers the 300 × 300 blank's corners (r = 212 mm)
    die_thickness: float = 100.0         # deeper than the stroke: the wall is never passed
    die_top: float = 0.0
    holder_inner_radius: float | None = None  # None: die opening + fillet + 2 mm
    holder_outer_radius: float = 220.0
    holder_thickness: float = 20.0
    holder_fillet_radius: float = 5.0    # rounded inner bottom edge of the holder (0: sharp)
    stack_offset: float = 0.0            # gap between the die top and the lowest ply
    holder_gap: float = 0.0              # gap between the stack top and the holder
    punch_gap: float = 1.0               # gap between the stack top and the punch tip

    def __post_init__(self):
        for name in ("punch_radius", "punch_shank", "ply_thickness", "die_fillet_radius",
                     "die_outer_radius", "die_thickness", "holder_outer_radius",
                     "holder_thickness"):
            setattr(self, name, positive_length(name.replace("_", " "), getattr(self, name)))
        if int(self.n_plies) < 1:
            raise ValueError(f"n_plies must be >= 1, got {self.n_plies!r}")
        for name in ("clearance", "stack_offset", "holder_gap", "punch_gap", "stroke"):
            if not float(getattr(self, name)) >= 0.0:
                raise ValueError(f"{name} must be >= 0 mm, got {getattr(self, name)!r}")
        if self.opening_radius <= self.punch_radius + self.stack_thickness:
            raise ValueError(f"die opening radius {self.opening_radius} leaves no room for the "
                             f"punch ({self.punch_radius}) and the stack ({self.stack_thickness})")
        if self.holder_inner <= self.opening_radius:
            raise ValueError(f"holder inner radius {self.holder_inner} must exceed the die "
                             f"opening radius {self.opening_radius}")
        rf = float(self.holder_fillet_radius)
        if not 0.0 <= rf < min(self.holder_thickness, self.holder_outer_radius - self.holder_inner):
            raise ValueError(f"holder fillet radius {rf} must be >= 0 and below the holder's "
                             f"thickness {self.holder_thickness} and width "
                             f"{self.holder_outer_radius - self.holder_inner:g}")

    @property
    def stack_thickness(self) -> float:
        return int(self.n_plies) * float(self.ply_thickness)

    @property
    def opening_radius(self) -> float:
        if self.die_opening_radius is not None:
            return float(self.die_opening_radius)
        return self.punch_radius + self.stack_thickness + float(self.clearance)

    @property
    def holder_inner(self) -> float:
        if self.holder_inner_radius is not None:
            return float(self.holder_inner_radius)
        return self.opening_radius + self.die_fillet_radius + 2.0

    @property
    def stack_bottom(self) -> float:
        return float(self.die_top) + float(self.stack_offset)

    @property
    def stack_top(self) -> float:
        return self.stack_bottom + self.stack_thickness

    def ply_z(self, k: int) -> float:
        """Mid-surface height of ply k (0 = lowest, on the die)."""
        return self.stack_bottom + (k + 0.5) * float(self.ply_thickness)

    @property
    def punch_tip(self) -> float:
        """Initial height of the punch tip."""
        return self.stack_top + float(self.punch_gap)

    @property
    def holder_bottom(self) -> float:
        return self.stack_top + float(self.holder_gap)

    def punch(self) -> Punch:
        return Punch(self.punch_radius, self.punch_shank, self.punch_tip)

    def die(self) -> Die:
        return Die(self.opening_radius, self.die_fillet_radius, self.die_top, self.die_outer_radius,
                   self.die_thickness)

    def holder(self) -> BlankHolder:
        return BlankHolder(self.holder_inner, self.holder_outer_radius, self.holder_bottom,
                           self.holder_thickness, fillet_radius=self.holder_fillet_radius)

    def holder_mass(self, density: float = STEEL_DENSITY) -> float:
        """Mass (t) of a solid holder ring of these dimensions,

            m_h = ρ [π (R_o² − R_i²) t_h − (1 − π/4) r_f² · 2π (R_i + r_f (1 − 2/(3(4 − π))))],

        the annulus R_i..R_o of thickness t_h less the material the fillet r_f removes from its
        inner bottom edge (the corner area (1 − π/4) r_f² swept round its centroid, Pappus);
        ρ = 7.85e-9 t/mm³ (steel). The default mass of a force-controlled holder: a real press
        pushes a ring of this order (about 20 kg for the default tooling), and that inertia
        keeps it from rattling on the flange's contact springs."""
        ri, ro, th, rf = self.holder_inner, self.holder_outer_radius, self.holder_thickness, \
            float(self.holder_fillet_radius)
        corner = (1.0 - np.pi / 4.0) * rf * rf
        r_corner = ri + rf * (1.0 - 2.0 / (3.0 * (4.0 - np.pi)))
        return float(density) * (np.pi * (ro * ro - ri * ri) * th - corner * 2.0 * np.pi * r_corner)

    def tools(self):
        """(Punch, Die, BlankHolder) in their initial positions."""
        return self.punch(), self.die(), self.holder()

    def punch_motion(self, duration: float, ramp: str = "smooth") -> PrescribedMotion:
        return PrescribedMotion(float(self.stroke), duration, (0.0, 0.0, -1.0), ramp)

