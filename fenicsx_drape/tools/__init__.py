r"""Rigid tools: exact primitives (punch, die, blank holder), meshed surfaces, their motion and
the hemisphere set-up.

Modules: :mod:`~fenicsx_drape.tools.analytic` (the punch, die and blank holder as solids of
revolution, exact signed distance), :mod:`~fenicsx_drape.tools.meshed` (any tool as a
triangulated surface: mesh I/O, bounding-volume hierarchy, closest point),
:mod:`~fenicsx_drape.tools.motion` (prescribed stroke, the step loop's rigid ``Tool``),
:mod:`~fenicsx_drape.tools.hemisphere` (the dimensions of the hemisphere forming tools) and
:mod:`~fenicsx_drape.tools.checks` (argument checks they share).

Conventions (docs/method.md §1, §7; mm, N, s, t)
------------------------------------------------
* **z is up.** The stack lies flat on the die's top surface (z = ``Die.z_top``, 0 by default),
  ply k occupying z_top + offset + [k t, (k + 1) t]. The blank holder rests on the stack from
  above; the punch starts above the stack (+z), its hemispherical head pointing **down**, and
  is pushed down (−z) through the holder and die openings, drawing the stack into the die.
* Each tool is a closed **solid**. ``gap(points)`` returns for query points (n, 3)

  - ``g`` (n,): signed distance to the tool surface, **positive outside** the tool material,
    negative inside (penetration), zero on the surface;
  - ``n`` (n, 3): the unit **outward** normal at the closest point (it points out of the tool
    material, toward the fabric). Away from the surface it is (x − closest)/g, the exact
    gradient of g (continuous across the sphere/cylinder join, the fillet/plane join and
    around convex edges); on the surface it is the surface normal;
  - ``closest`` (n, 3): the closest point of the tool surface.

  g is the distance of the point itself: a ply of thickness h whose mid-surface is the query
  is in contact when g < h/2 (the contact code subtracts the offset).
* ``gap_at_nodes(x, nodes, g, n)`` is the solver's per-step form of the same query: the nodes
  ``nodes`` of a flat position vector x (3N,), read in place, g and n written into buffers the
  solver keeps with its Verlet lists (no copy, no allocation per step).
* ``bbox()`` is the axis-aligned box of the tool in its current position; ``candidates(points,
  radius)`` returns the indices of the points that may lie within ``radius`` of the tool
  surface (a superset of {i : |g_i| < radius}), so that only those are passed to ``gap``.
* Motion: every tool is rigid. ``translate(d)`` (d a scalar = dz, or a 3-vector) moves it,
  ``position`` / ``set_position(p)`` read and set its reference point (punch: the tip; die:
  the centre of its top surface; holder: the centre of its bottom surface; meshed tool: its
  translation). ``PrescribedMotion`` gives the smooth punch stroke; the tool velocity for
  friction is the change of ``position`` over the step.

No numba threads: the solver's parallelism is MPI (one rank per core); each rank queries its
own nodes.
"""
