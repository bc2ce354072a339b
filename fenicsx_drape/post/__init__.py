r"""Post-processing of a finished run: shear maps, draw-in, punch force, meridians, wrinkles.

Reads a result directory as written by the run (results.json + one XDMF/HDF5 series per ply)
with h5py only (no dolfinx, no MPI), and writes PNGs and one summary JSON:

    fenicsx-drape post results/hemisphere          # → results/hemisphere/post/
    python demos/hemisphere.py --post-only results/hemisphere

Modules: :mod:`~fenicsx_drape.post.reading` (the result directory → arrays),
:mod:`~fenicsx_drape.post.metrics` (draw-in, meridians, symmetry, wrinkles, flange waves),
:mod:`~fenicsx_drape.post.plots` (the matplotlib figures) and
:mod:`~fenicsx_drape.post.report` (``postprocess(result_dir)``, the ``post`` verb).

Definitions (all lengths mm, angles degrees)
--------------------------------------------
* Current position x = X + u, X = (X, Y, z₀). "Projected" = (x, y).
* **Draw-in** at a point P of the reference outline (corners and edge mid-points of the ply
  rectangle): with e_r = (P − c)/|P − c| the in-plane radial unit vector from the tool axis c,
  draw-in d = −u(P)·e_r (positive: the edge moved inwards). u(P) is interpolated linearly along
  the boundary polyline. A uniform in-plane shrink x = c + s(X − c) gives d = (1 − s)|P − c|.
* **Meridian** at angle φ: the ray c + r(cos φ, sin φ), r ≥ 0, in the current configuration
  projected on the xy plane; at each sample the (projected, deformed) triangle containing it
  gives the cell value (shear angle, DG0) and the barycentric interpolation of z; the arc length
  is s = Σ|x_{i+1} − x_i| along the sampled 3-D curve.
* **Shear symmetry** (:func:`metrics.mirror_symmetry`): e_sym = |γ(p) + γ(M p)| for the mirror
  M about a yarn axis through c (0 for a forming symmetric about that axis).
* **Wrinkle indicator** (:func:`metrics.wrinkle_indicator`): the signed normal deviation of each
  node from a locally fitted smooth surface (a local quadratic regression), or from the tool
  where the ply lies on it. See that function for the formula and the length scale.
* **Flange waves** (:func:`metrics.flange_waves`): the classical wrinkle measure of a hemisphere
  test, the ply's rise w = u_z above its flat position on rings r = const (current configuration)
  under the blank holder, binned by the polar angle: amplitude ½(max − min) of the ring
  profile, mean lift and number of crests.
"""
