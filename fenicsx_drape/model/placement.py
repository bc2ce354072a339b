"""Where the plies start: the reference height z of every ply's flat mid-surface.

With [tooling] (kind = "hemisphere") and ``place_plies`` (the default) the plies lie on the die
as one stack, in the order of [[ply]]: ply k (0 = lowest) at

    z_k = die_top + stack_offset + (k + ½) h,

h the common ply thickness (:meth:`HemisphereTooling.ply_z`). Otherwise each ply starts at its
``ply.z``. No dolfinx here: the post-processing places the plies of a result the same way.
"""

from __future__ import annotations

import dataclasses

from fenicsx_drape.scene import Scene
from fenicsx_drape.tools.hemisphere import HemisphereTooling


def hemisphere_tooling(scene: Scene) -> HemisphereTooling:
    """The :class:`HemisphereTooling` of a scene's [tooling] (kind = "hemisphere"): its
    dimensions, the punch stroke, the holder gap and the stack of the scene's plies."""
    t = scene.tooling
    h = scene.materials[scene.plies[0].material].thickness
    return HemisphereTooling(stroke=t.punch_stroke, n_plies=len(scene.plies), ply_thickness=h,
                             holder_gap=t.holder.gap, **t.dimensions)


def ply_heights(scene: Scene) -> list[float]:
    """z of every ply of the scene (mm, in the order of [[ply]]): the stack on the die when
    [tooling] places the plies, else each ply's ``z``."""
    if scene.tooling is not None and scene.tooling.place_plies:
        ht = hemisphere_tooling(scene)
        return [ht.ply_z(k) for k in range(len(scene.plies))]
    return [p.z for p in scene.plies]


def place_plies(scene: Scene) -> Scene:
    """The scene with every ply at its starting height (:func:`ply_heights`); a copy, the
    scene given is not changed."""
    plies = [dataclasses.replace(p, z=z) for p, z in zip(scene.plies, ply_heights(scene))]
    return dataclasses.replace(scene, plies=plies)
