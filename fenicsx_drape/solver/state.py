"""The state of one ply between two steps, and the sums of its force terms.

Everything a checkpoint needs: positions (the discretisation's ``x``), velocities at the two
half steps, the lumped masses, the force arrays f_int, f_ext (and f_c with contact, added by
the contact model), the law's state at the quadrature points (F_prev, S, γ, the fibre-frame
components; κ and M for bending plies) and the ply's force terms
(:mod:`fenicsx_drape.physics.term`), which the model builds (``model.build.ply_terms``).
"""

from __future__ import annotations

import time

import numpy as np

from fenicsx_drape import compat
from fenicsx_drape.halo import exchange_of, no_exchange
from fenicsx_drape.model.discretisation import PlyDiscretisation
from fenicsx_drape.physics.material import STATE_SIZE, STATE_SIZE_BENDING
from fenicsx_drape.physics.membrane import law_block
from fenicsx_drape.physics.term import EXTERNAL, INTERNAL, sum_forces


class PlyState:
    """Velocities, forces, the law's state and the force terms of one ply."""

    def __init__(self, ply: PlyDiscretisation):
        self.ply = ply
        n = ply.x.size
        self.n3 = 3 * ply.n_owned
        self.v = np.zeros(n)
        self.v_old = np.zeros(n)
        self.f_int = np.zeros(n)
        self.f_ext = np.zeros(n)
        self.inv_mass = 1.0 / ply.mass
        self.clamped = np.zeros(n, dtype=np.bool_)
        self.f_c = None            # the contact force, when a term adds to it (its work: contact_work)
        # the internal force of an implicit term over the last step (the yarn tension at xₙ₊₁,
        # solver.tension_step), which f_int leaves out: for the clamps' reactions
        self.f_implicit = None
        npts = ply.n_points
        self.F_prev = np.zeros((npts, 3, 2))
        self.F_prev[:, 0, 0] = 1.0
        self.F_prev[:, 1, 1] = 1.0
        self.S = np.zeros((npts, 3))
        self.gamma = np.zeros(npts)
        self.params = ply.law.params          # packed once: no allocation in the step
        self.c12_data = ply.law.c12_data
        self.law_block = law_block()          # the membrane pass's block of points
        # bending (docs/method.md §4b): only for plies with D11, D22 or D12 > 0; otherwise
        # nothing of it exists and the membrane-only pass runs unchanged
        self.bending = ply.has_bending and ply.degree == 2   # P1: yarn hinges, its own term
        if self.bending:
            self.state = np.zeros((npts, STATE_SIZE_BENDING))
            self.kappa = np.zeros((npts, 3))   # κ at the last update (flat reference: 0)
            self.M = np.zeros((npts, 3))
            self.dparams = ply.law.bending_params
        else:
            self.state = np.zeros((npts, STATE_SIZE))
        self.terms = []
        self.pass_seconds = []     # wall seconds in each term's cell and facet passes
        self._own_halos = None     # the terms' halo exchanges of internal_force()

    def set_terms(self, terms) -> None:
        """The ply's force terms, in the order of their passes; f_ext ← the constant external
        forces (the time-dependent ones are added at each time, :meth:`external_force`)."""
        self.terms = list(terms)
        self._own_halos = None
        self.pass_seconds = [0.0] * len(self.terms)
        self.internal = [t for t in self.terms if t.adds_to == INTERNAL]
        self.external = [t for t in self.terms if t.adds_to == EXTERNAL]
        self.loads_vary = any(t.time_dependent for t in self.external)
        sum_forces(self.f_ext, [t.force() for t in self.external if not t.time_dependent])
        self.works = [w for t in self.terms for w in t.works]

    def term(self, name: str):
        """The term called ``name``, or None."""
        return next((t for t in self.terms if t.name == name), None)

    # the forces ---------------------------------------------------------------------------------
    def ghost_updates(self) -> tuple:
        """(forward, reverse): the Functions whose ghosts the caller updates between the
        phases, forward after :meth:`cell_forces` and reverse-added after :meth:`facet_forces`
        (the solver makes those of all plies at once)."""
        return ([fn for t in self.terms for fn in t.ghosts_forward],
                [fn for t in self.terms for fn in t.ghosts_reverse])

    def halo_updates(self) -> tuple:
        """(forward, reverse): the terms' own halo entries (halo.ExchangeLists), which the
        caller sends with the positions' ghosts before :meth:`cell_forces` and reverse-adds
        with the forces' ghosts after :meth:`facet_forces`."""
        return ([h for t in self.terms for h in t.halos_forward],
                [h for t in self.terms for h in t.halos_reverse])

    def internal_force(self) -> None:
        """f_int(xₙ) of this ply alone, with its own ghost updates (x must have its ghosts;
        the terms' halos are sent here, by exchanges made at the first call: collective)."""
        forward, reverse = self.ghost_updates()
        if self._own_halos is None:
            comm = self.ply.msh.comm
            halos = self.halo_updates()
            self._own_halos = tuple(exchange_of(comm, sum(h, no_exchange())) for h in halos)
        self._own_halos[0].forward()
        self.cell_forces()
        for fn in forward:
            compat.scatter_forward(fn)
        self.facet_forces()
        for fn in reverse:
            compat.scatter_reverse_add(fn)
        self._own_halos[1].reverse_add()
        self.sum_forces()

    def set_time(self, t: float) -> None:
        for term in self.terms:
            term.set_time(t)

    def cell_forces(self) -> None:
        """Every term's cell pass, each timed (:meth:`pass_times`)."""
        clock, spent = time.perf_counter, self.pass_seconds
        for k, term in enumerate(self.terms):
            t = clock()
            term.cell_pass()
            spent[k] += clock() - t

    def facet_forces(self) -> None:
        """Every term's facet pass, each timed (:meth:`pass_times`)."""
        clock, spent = time.perf_counter, self.pass_seconds
        for k, term in enumerate(self.terms):
            t = clock()
            term.facet_pass()
            spent[k] += clock() - t

    def pass_times(self) -> dict:
        """Term name → wall seconds its cell and facet passes took so far (the run's
        performance breakdown, solver.results; two clock reads per pass, ≈ 0.1 µs)."""
        out = {}
        for term, s in zip(self.terms, self.pass_seconds):
            out[term.name] = out.get(term.name, 0.0) + s
        return out

    def sum_forces(self) -> None:
        """f_int = Σ the internal terms' forces (summed over processes)."""
        sum_forces(self.f_int, [t.force() for t in self.internal])

    def external_force(self) -> None:
        """f_ext at the time of the last :meth:`set_time`, when a load varies in time."""
        if self.loads_vary:
            sum_forces(self.f_ext, [t.force() for t in self.external])
