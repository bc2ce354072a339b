r"""Penalty contact with regularised Coulomb friction (docs/method.md §7): tool–ply and
ply–ply.

Solver-agnostic numba kernels over the solver's flat arrays: positions ``x`` and velocities
``v`` node-major, 3 entries per node (entries ``3i, 3i+1, 3i+2`` of node ``i``), lumped mass
per entry ``mass`` (the mass the integrator divides by, i.e. *after* mass scaling). Every
kernel *adds* the contact force acting on the ply nodes into ``f``: it enters the velocity
update like f_ext, v += Δt m⁻¹ (f_ext − f_int + f). (docs/method.md §6 writes
"− f_contact": with this sign the solver adds ``f``.) Nothing is allocated in the kernels.

Two interactions
----------------
* Tool–ply, node to rigid surface (:func:`tool_contact`, state in :class:`ToolContact`): the
  tool's proximity culling gives the candidate nodes and ``gap(points) -> (g, n, closest)``
  their signed distance g (> 0 outside) and outward unit normal n; the kernel uses the gap
  g − offset, offset = half the ply thickness.
* Ply–ply, node to surface (:func:`ply_contact`, state in :class:`ContactPair`): the nodes of
  ply A against the current (flat) triangles of ply B, gap = |x_a − c| − (h_a + h_b)/2 with
  c the closest point of the chosen triangle (the closest triangle among the Verlet
  candidates; B's free edges rounded, see :func:`ply_contact`), weights w = barycentric
  coordinates of c. The force F on the A node and −w_j F
  on the triangle's nodes: action = reaction, total momentum is conserved to round-off.
  P2 plies are handled through their 4-triangle subdivision (:func:`surface_triangles`).
  :func:`neighbour_pairs` makes one pair per neighbouring couple of plies in the stack and
  **returns an empty list for a single ply: the solver then has no ply–ply work at all**.

Modules: :mod:`~fenicsx_drape.physics.contact.law` (the penalty and friction law, its
statistics), :mod:`~fenicsx_drape.physics.contact.penalty` (the penalty factors and the bound
that keeps the stable step), :mod:`~fenicsx_drape.physics.contact.tool_contact` (tool–ply),
:mod:`~fenicsx_drape.physics.contact.ply_contact` (ply–ply, its Verlet-list search) and
:mod:`~fenicsx_drape.physics.contact.model` (the orchestration the time loop calls).
"""
