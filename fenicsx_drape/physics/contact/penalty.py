r"""The penalty factors α of k = α m/Δt² and the bound that keeps them from lowering the
stable time step; the defaults of the contact parameters (the scene's [contact] table reads
them from here).

Central differences are stable for ω_max Δt ≤ 2. The solver runs at Δt = s·2/ω_m (safety s,
ω_m the highest membrane/bending frequency). A contact spring k on a node of lumped mass m
adds k e eᵀ to the stiffness; for a lumped (diagonal) mass λ_max(M⁻¹(K + k e eᵀ)) ≤ ω_m² + k/m,
so with k = α m/Δt²

    (ω_max Δt)² ≤ (ω_m Δt)² + α = 4 s² + α ≤ 4   ⇔   α ≤ α_max = 4 (1 − s²)

(:func:`penalty_bound`; s = 0.9: α_max = 0.76). The effective safety becomes
√(s² + α/4) (:func:`effective_safety`): α = 0.25 → 0.934, α = 0.1 → 0.914 at s = 0.9, i.e. the
step is not lowered and a margin of 3× (α = 0.25) to 7.6× (α = 0.1) in k remains. The same
bound holds for k_t (normal and tangential springs act on orthogonal directions, so the
node's 3×3 block has eigenvalues k and k_t, not their sum). Defaults: tools α = 0.25; ply–ply
k = α/(Δt² (1/m_a + 1/m_B)) with m_B the smallest nodal mass of ply B and α = 0.1
(``ContactPair.local_penalty``: m_B the smallest among each slave's Verlet candidates, stiffer
away from B's free-edge corners; off by default — on the 4-ply hemisphere with the old
gap-controlled holder it took the penetration only from 0.72 to 0.52 mm; a k that follows the
contact point, e.g. through its barycentric weights, is non-conservative): the rank-one pair term
k(1/m_a + Σw_j²/m_j) ≤ α/Δt²; Gershgorin over several pairs sharing a node gives
at most 2α per pair role, and a node of a middle ply can be slave in one pair, master in the
next and touch a tool: 0.25 + 2·0.1 + 2·0.1 = 0.65 < 0.76 for meshes of similar size; a
master ply much coarser than its slave carries more barycentric weight per node, scale α down
by (h_slave/h_master)²). tests/test_contact.py checks the bound: stable at 0.99 α_max, unstable
at 1.05 α_max.

Penetration scale: p = pressure·Δt²/(α ρ_A): G1151 (ρ_A = 6.3e-10 t/mm²) at Δt = 0.8 µs and
α = 0.25 gives 1e-5 mm per kPa — far below 5 % of the 1.3 mm ply. Over a tool fillet of radius
R a ply under tension T (N/mm) is pressed with p = T/R; at larger steps (stiffness scaling) the
penetration grows with Δt²: with Δt = s Δt_c and α ≤ 4(1 − s²) it scales as s²/(1 − s²), so a
lower safety s buys stiffness cheaply (s = 0.7 instead of 0.9: 4.4× stiffer for 29 % more
steps), which is what demos/hemisphere_penalty.toml does.
"""

from __future__ import annotations

import math

ALPHA_TOOL = 0.25        # tool–ply penalty factor α (normal and stick springs)
ALPHA_PLY = 0.1          # ply–ply penalty factor α
PLY_FRICTION = 0.2       # ply–ply Coulomb coefficient μ
SKIN = 0.25              # mm: the largest motion of any node between two Verlet-list builds


def penalty_bound(safety: float) -> float:
    """α_max = 4(1 − s²): the largest α in k = α m/Δt² that keeps a node whose other stiffness
    is already at Δt = s·Δt_crit stable under central differences."""
    return 4.0 * (1.0 - safety * safety)


def effective_safety(safety: float, alpha: float) -> float:
    """ω_max Δt / 2 with the contact spring added: √(s² + α/4) (< 1 means stable)."""
    return math.sqrt(safety * safety + 0.25 * alpha)

