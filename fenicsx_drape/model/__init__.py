"""Scene → model: meshes of the plies, clamps, probes, tools and the terms of each ply."""
