r"""What contributes to a ply's forces: the interface every force term implements.

A ply's state (:class:`fenicsx_drape.solver.state.PlyState`) is its positions x, velocities v,
lumped masses and three force arrays, each the sum of the terms that add to it:

    f_int  internal: membrane, out-of-plane bending, in-plane yarn bending, ...   (INTERNAL)
    f_ext  external: gravity, edge moments                                         (EXTERNAL)
    f_c    contact: tools and neighbouring plies                                   (CONTACT)

and the explicit step (docs/method.md §6) advances
m (v_{n+½} − v_{n−½})/Δt = f_ext + f_c − f_int − c m v̄. A new physics is a new module with one
class that has the attributes and methods of :class:`ForceTerm`, and one line where the model
builds the ply's terms (``fenicsx_drape.model.build``); the time loop does not know which
physics it runs.

The forces at xₙ are made in phases, each phase for every ply before the next, so that every
ghost update is one message for all plies (``fenicsx_drape.halo.ghost_exchange``):

1. the positions' ghosts are scattered forward, and with them the entries of every term's
   ``halos_forward`` (:class:`~fenicsx_drape.halo.ExchangeLists`: the positions of the nodes
   other ranks own that a term reads outside dolfinx's ghosts, the P1 yarn hinges');
2. ``cell_pass()`` of every term: the owned cells' contributions into the term's own force
   array, ghost entries included (this rank's sums), and whatever the facet pass needs;
3. the Functions of every term's ``ghosts_forward`` are scattered forward (e.g. the moments of
   the ghost cells, which the facets between two ranks need);
4. ``facet_pass()`` of every term: the facet contributions, into the same array;
5. the Functions of every term's ``ghosts_reverse`` are reverse-added (the ghost entries'
   sums into their owners), and with them the entries of every term's ``halos_reverse`` (the
   forces on those halo nodes into their owners' entries);
6. ``force()`` of every term: its force, summed over processes (a dolfinx assembly that makes
   its own ghost updates does it in a pass and lists nothing); the ply sums these arrays into
   the one named by ``adds_to`` (:func:`sum_forces`, the order of the terms' list).

Fusion. Passes may be fused inside a term or between terms that say so: a term whose cell term
is computed in another term's pass (the P2 bending cell term in the material pass of the
membrane, the in-plane yarn bending in the bending facet loop) does not repeat it, and a term
whose whole force lands in another term's array returns None from ``force()``.

Stable step. ``stable_time_step(comm, deformed)`` is the term's own critical central-difference
step on its ply, (seconds, "what limits it"), at the flat reference (``deformed`` False) or in
the configuration of the last force evaluation; None: no bound of its own (loads). A term whose
operator acts on the same dofs as another's adds its largest eigenvalue to that term's instead
(``eigenvalue(comm, deformed)`` and ``adds_eigenvalue_to`` = that term's name):
Δt = 2/√(λ₁ + λ₂), λ_max(K₁ + K₂) ≤ λ₁ + λ₂ (:func:`combined_time_step`).

Time. ``set_time(t)`` gives a term its time-dependent data at t before the forces at t are
made (a clamp's prescribed normal, a load's value); an external term whose force changes with
t alone says so (``time_dependent``), the others' external force is made once.

Work and energy. The integrator adds W += f·Δₙ, Δₙ = ½Δt(v_{n−½} + v_{n+½}), for each force
array; a term's ``works``, (label, force) pairs, are shares of that work the energy balance
reports under their labels (the bending share of the internal work, for instance): the first
is the term's own work, the others parts of it. A part named in ``support_works`` is the work
of a support acting through the term's force (a clamp holding the slope of an edge through
the clamped-edge terms): the balance moves it from the internal to the external work and
reports it with the support's sign, W_s = −Σ f_s·Δ. The term named by its
``remainder_work`` (the membrane, the first pass of f_int) is reported the rest of its array's
work, W_int − Σ shares, when other terms report shares of it. ``energy()`` is the energy a term
stores (a conservative term's potential, summed over ranks) or None (the fibre-frame law is
hypoelastic: its energy is its work).

Terms of several plies. A term whose force couples plies (contact: tools and neighbouring plies)
belongs to no one ply: the solver holds it beside the plies' terms and runs it after them, at
every step in the order ``advance_time(t, Δt)`` (its own motion over the step: the rigid tools
to t), then, once the plies' forces at t are made, ``set_time``, ``cell_pass``, ``facet_pass``
and ``force`` (which fill the arrays named by ``adds_to`` of every ply it acts on and return
None). Such a term's work on the plies is not the integrator's W_int or W_ext: its place in the
balance is ``balance()``, (label, kind, value) entries (collective) of the kinds

    SUPPLIED    work done on the plies from outside the system (a tool's work),
    DISSIPATED  energy dissipated (friction, damping of its springs),
    STORED      energy it stores (its springs),
    REPORTED    reported, not a term of the balance (its work on the plies),

for which W_ext + Σ SUPPLIED = W_int + K + W_damping + Σ DISSIPATED + Σ STORED. Its bound on
the step is a fraction of the plies' critical step (``step_limit()``: the largest Δt/Δt_crit it
lets the run reach); a change of the step is told to every term (``set_time_step(Δt)``).
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
from dolfinx import fem

from fenicsx_drape import compat

#: the force arrays of a ply a term can add to (PlyState.f_int, f_ext, f_c)
INTERNAL = "internal"
EXTERNAL = "external"
CONTACT = "contact"

#: the kinds of a term's entries in the energy balance (``Term.balance``, module docstring)
SUPPLIED = "supplied"
DISSIPATED = "dissipated"
STORED = "stored"
REPORTED = "reported"


@runtime_checkable
class ForceTerm(Protocol):
    """One contribution to a ply's forces (module docstring)."""

    name: str                 # e.g. "membrane", "bending": logs, stable-step reports, balance
    adds_to: str              # INTERNAL, EXTERNAL or CONTACT
    ghosts_forward: tuple     # dolfinx Functions scattered forward between the passes
    ghosts_reverse: tuple     # dolfinx Functions reverse-added after the facet pass
    halos_forward: tuple      # halo.ExchangeLists sent forward with the positions' ghosts
    halos_reverse: tuple      # halo.ExchangeLists reverse-added with the forces' ghosts
    works: list               # (label, force array): its shares of the work in the balance

    def set_time(self, t: float) -> None:
        """Time-dependent data at t (before the forces at t)."""

    def cell_pass(self) -> None:
        """This rank's cell contributions (owned cells; ghost entries of the array included)."""

    def facet_pass(self) -> None:
        """This rank's facet contributions (after ``ghosts_forward`` were scattered)."""

    def force(self) -> np.ndarray | None:
        """The term's force, summed over processes (after ``ghosts_reverse`` were added);
        None when it is in another term's array (fused)."""

    def stable_time_step(self, comm, deformed: bool = False) -> tuple[float, str] | None:
        """(critical step, what limits it) of this term on its ply, or None."""

    def energy(self) -> float | None:
        """Stored energy (summed over ranks), or None."""


class Term:
    """Defaults of :class:`ForceTerm` for a term that has only some of it: no passes, no
    ghosts, no force of its own, no stable-step bound, no stored energy, its work counted in
    its array's total only. A term overrides what it has."""

    name = "term"
    adds_to = INTERNAL
    ghosts_forward: tuple = ()
    ghosts_reverse: tuple = ()
    halos_forward: tuple = ()
    halos_reverse: tuple = ()
    works = ()
    adds_eigenvalue_to: str | None = None
    time_dependent = False            # an external term whose force changes with t alone
    support_works: tuple = ()         # labels of its works that are a support's (module docstring)
    remainder_work: str | None = None  # the label of the rest of its array's work

    def set_time(self, t: float) -> None:
        """Time-dependent data of the term at t (prescribed normals, load values)."""
        return None

    def cell_pass(self) -> None:
        return None

    def facet_pass(self) -> None:
        return None

    def force(self) -> np.ndarray | None:
        return None

    def stable_time_step(self, comm, deformed: bool = False) -> tuple[float, str] | None:
        return None

    def eigenvalue(self, comm, deformed: bool = False) -> float:
        """λ added to the term named ``adds_eigenvalue_to`` (0: nothing)."""
        return 0.0

    def energy(self) -> float | None:
        return None

    # terms of several plies (module docstring) ---------------------------------------------
    def advance_time(self, t: float, dt: float) -> None:
        """Its own motion from t − Δt to t (rigid tools), before the forces at t."""
        return None

    def set_time_step(self, dt: float) -> None:
        """The run continues with step Δt."""
        return None

    def step_limit(self) -> float | None:
        """The largest Δt/Δt_crit of the plies it lets the run reach, or None."""
        return None

    def dead_load(self) -> float:
        """Σ |F| of the constant forces it applies from outside (N): with the weights, the
        scale below which an energy balance error means nothing."""
        return 0.0

    def balance(self) -> list:
        """(label, kind, value) of its entries in the energy balance (collective)."""
        return []

    def history_start(self, history: dict) -> None:
        """Its keys in the run's history (a run from the start; a restart has them)."""
        return None

    def history_sample(self, history: dict) -> None:
        """Its values at a history sample (collective)."""
        return None

    def results(self, history: dict) -> dict | None:
        """Its entry in results.json (under its name), from the history; None: none."""
        return None

    def timings(self) -> dict:
        """Wall-clock seconds it spent, by part (the run's performance breakdown)."""
        return {}


def sum_forces(out: np.ndarray, forces) -> None:
    """out ← Σ forces, in the order given, without a pass for the first: out = f₀, or
    out = f₀ + f₁ in one pass (np.add), then out += f₂, … ; zeros for none."""
    forces = [f for f in forces if f is not None]
    if not forces:
        out[:] = 0.0
    elif len(forces) == 1:
        out[:] = forces[0]
    else:
        np.add(forces[0], forces[1], out=out)
        for f in forces[2:]:
            out += f


def combined_time_step(critical: float, eigenvalue: float) -> float:
    """Δt = 2/√(λ + λ_add), λ = (2/Δt_crit)²: a term's critical step with the largest
    eigenvalue λ_add of another operator on the same dofs added (λ_max(K + K') ≤ λ + λ')."""
    lam = (2.0 / critical) ** 2 if np.isfinite(critical) else 0.0
    return 2.0 / math.sqrt(lam + eigenvalue)


def assemble_into(fn, form) -> np.ndarray:
    """fn ← the assembled vector of a term's UFL ``form`` (owned entries summed over
    processes); its array."""
    f = fn.x.array
    f[:] = 0.0
    fem.assemble_vector(f, form)
    compat.scatter_reverse_add(fn)
    return f
