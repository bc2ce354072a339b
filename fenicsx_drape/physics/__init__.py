"""The physics of a ply: the fibre-frame law and the force terms (membrane, bending, contact, loads)."""
