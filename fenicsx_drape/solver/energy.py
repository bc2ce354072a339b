r"""The energy balance of the run (docs/method.md §6), from the integrator's sums and the terms'
labelled works (:mod:`fenicsx_drape.physics.term`).

The integrator sums the work of the plies' force arrays over [t_{n−½}, t_{n+½}],
Δₙ = ½Δt(v_{n−½} + v_{n+½}), and the kinetic energy is taken at the half step,
K = ½ m v_{n+½}²:

    W_int = Σ f_int·Δₙ,   W_ext = Σ (f_ext + R)·Δₙ,   W_damping = Σ c m ½(v_{n−½} + v_{n+½})·Δₙ

(R the reactions of the position clamps, on each clamped entry once however many clamps hold
it: the ply's mask of clamped entries, docs/scene-format.md). A support acting through an
internal force (a slope clamp, through the clamped-edge terms of the bending force) does the
work W_s = −Σ f_s·Δₙ, which is moved from W_int to W_ext as a position clamp's reaction work
is; terms of several plies (contact) add the work they supply, dissipate and store
(``Term.balance``):

    W_ext + Σ W_supplied = W_int + K + W_damping + Σ D + Σ E,

and ``balance_error`` is the difference over the largest side. The shares of W_int the terms
report (``Term.works``: the bending force's work) are reported under their labels, the rest
under the label of the term that takes it (``Term.remainder_work``: the membrane's).
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from fenicsx_drape.physics.term import DISSIPATED, STORED, SUPPLIED


def work_labels(plies) -> list:
    """The labels of the terms' shares of the work (every ply's terms, each label once)."""
    labels = []
    for st in plies:
        for label, _ in st.works:
            if label not in labels:
                labels.append(label)
    return labels


def _shares(plies):
    """({own label: [its support labels]}, [support labels], remainder label or None) of the
    plies' terms, each label once, in the order of the plies and their terms."""
    own, supports, remainder = {}, [], None
    for st in plies:
        for term in st.terms:
            if remainder is None and term.remainder_work is not None:
                remainder = term.remainder_work
            works = list(term.works)
            if not works:
                continue
            label = works[0][0]
            parts = own.setdefault(label, [])
            for part, _ in works[1:]:
                if part in term.support_works:
                    if part not in parts:
                        parts.append(part)
                    if part not in supports:
                        supports.append(part)
    return own, supports, remainder


def kinetic_energy(plies) -> float:
    """K = ½ Σ m v² over this rank's owned entries."""
    return sum(0.5 * float(np.dot(st.ply.mass[:st.n3], st.v[:st.n3] ** 2)) for st in plies)


def energy_balance(comm, plies, terms, energy_acc, work) -> dict:
    """The work and energy sums and the balance error (collective): ``energy_acc`` the
    integrator's [W_int, W_ext, W_damping] of this rank, ``work`` its sums of the shares (label →
    Σ f·Δ), ``terms`` the terms of several plies. results.json "energies"."""
    k = kinetic_energy(plies)
    w_int, w_ext, w_damp = comm.allreduce(energy_acc, op=MPI.SUM)
    k = comm.allreduce(k, op=MPI.SUM)
    own, support_labels, remainder = _shares(plies)
    supports = {label: comm.allreduce(work[label], op=MPI.SUM) for label in support_labels}
    for w_s in supports.values():
        w_int -= w_s
        w_ext -= w_s
    entries = [e for term in terms for e in term.balance()]
    ext, dissipated = w_ext, w_damp
    for _, kind, value in entries:
        if kind == SUPPLIED:
            ext += value
    for _, kind, value in entries:
        if kind == DISSIPATED:
            dissipated += value
    residual = ext - w_int - k - dissipated
    size = abs(w_int) + k + abs(dissipated)
    for _, kind, value in entries:
        if kind == STORED:
            residual -= value
            size += abs(value)
    scale = max(abs(ext), size, 1e-300)
    # friction is always reported (0 without contact, docs/scene-format.md)
    out = {"external": ext, "internal": w_int, "kinetic": k, "damping": w_damp,
           "friction": 0.0, "balance_error": residual / scale}
    supplied = [(label, value) for label, kind, value in entries if kind == SUPPLIED]
    out.update(supplied)
    if supplied:
        out["loads"] = w_ext                  # the loads' and clamps' part of the external work
    out.update((label, value) for label, kind, value in entries if kind != SUPPLIED)
    # the internal work split by the force that did it (hypoelastic: work, not ½M:κ)
    rest = w_int
    for label, parts in own.items():
        w = comm.allreduce(work[label], op=MPI.SUM)
        for part in parts:
            w -= supports[part]
        out[label] = w
        rest -= w
    if own and remainder is not None:
        out[remainder] = rest
    for label, w_s in supports.items():
        out[label] = -w_s
    return out
