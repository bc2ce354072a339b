"""The kinematic projection of a ply stack between rigid tools (``[contact] method =
"kinematic"``: physics/contact/kinematic.py, the sweeps of physics/contact/model.py), one step's
projection from a predictor's positions given by hand, against the positions a rigid wall
leaves: every node on the wall's offset surface, the plies one thickness apart.

A force-controlled tool (a blank holder) rests on the nodes that lie on something and pushes,
as any tool, those that lie on nothing (a wrinkle's crest over a fold of the ply below). It must
hold them down in every sweep of the projection: if it pushes only in the first, the pair below
pushes the upper ply back up by half the penetration it closes, into the tool, where the
projection leaves it (on the 4-ply hemisphere it grew, step after step, to a third of a ply
on a wrinkle of the flange).

A sweep can move a node by more than the skin of the tools' candidate lists (a pair's push, a
stack pushed by a tool): a node farther than offset + skin from a tool when its list was built
is not in the list and passes into the tool uncorrected and unreported, unless the lists are
checked again within the projection.
"""

import numpy as np
import pytest

from fenicsx_drape.run import prepare
from fenicsx_drape.scene import load_scene
from test_mesh_tools import MATERIAL, box, plate, write_scene

H = 1.3                                # mm, ply thickness
QUIET = {"log": lambda *a, **k: None}
#: the worst gap error allowed: the sweeps converge to 1e-9 of the offset
TOL = 1e-6 * H


def stack(tmp_path, lift, extra=""):
    """Two 40 mm plies on the same 5 mm lattice, in contact (mid-planes one thickness apart),
    the lower one ``lift`` above the plate (z = 0)."""
    plate(tmp_path / "plate.msh")
    plies = ""
    for k, name in enumerate(("lower", "upper")):
        plies += f"""
[[ply]]
name = "{name}"
material = "G1151"
size = [40.0, 40.0]
origin = [-20.0, -20.0]
z = {lift + (k + 0.5) * H}
mesh = {{ kind = "aligned", size = 5.0 }}
"""
    text = f"""
[scene]
name = "stack"
{MATERIAL}
{plies}
[[tool]]
name = "plate"
file = "plate.msh"
friction = 0.2
{extra}
[contact]
method = "kinematic"
ply_friction = 0.2

[solver]
end_time = 0.01
tension_stiffness_scaling = 0.01
progress_interval = 0.0

[output]
frames = 0
"""
    return write_scene(tmp_path / "stack.toml", text)


def project(path, shifts):
    """The scene set up (its forces at t = 0: the resting tools placed), the plies' positions
    moved by ``shifts`` (mm along z, per ply: a predictor's), and one step's projection.
    Returns (the plies' z (N,) each, the contact model)."""
    solver = prepare(load_scene(path), **QUIET)
    solver.forces(solver.time)
    contact = next(t for t in solver.terms if t.name == "contact")
    for st, dz in zip(solver.plies, shifts):
        st.ply.x[2::3] += dz
    contact.project(solver.dt, solver.dt, 0.0)
    return [st.ply.x[2::3].copy() for st in solver.plies], contact


def test_pair_pushes_the_lower_ply_onto_a_tool_it_was_far_from(tmp_path):
    """The lower ply 0.4 mm above the plate (beyond offset + skin, 0.25 mm: not in the plate's
    list), the upper one moved 1.2 mm into it: the pair pushes the lower ply down by 0.6 mm in
    its first sweep, through the plate's offset surface; the plate must stop it there, the
    upper ply taking the rest. Ends: lower at h/2, upper at 3h/2, no penetration reported."""
    lift = 0.4
    z, contact = project(stack(tmp_path, lift), [0.0, -1.2])
    assert z[0] == pytest.approx(0.5 * H, abs=TOL)
    assert z[1] == pytest.approx(1.5 * H, abs=TOL)
    c = contact.summary()
    assert c["max_penetration_tool"] <= TOL and c["max_penetration_ply"] <= TOL


def test_resting_tool_holds_down_what_lies_on_nothing(tmp_path):
    """A force-controlled box on the upper ply of a stack 0.5 mm above the plate (it lies on
    nothing: the box pushes it), both plies moved 0.4 mm up into the box: the box pushes the
    upper ply down, the pair the lower one, until the stack is under the box: upper at the
    box's offset surface, lower one thickness below, no penetration."""
    lift, up = 0.5, 0.4
    top = lift + 2.0 * H
    box(tmp_path / "box.msh", (-30.0, -30.0, top), (30.0, 30.0, top + 10.0))
    weight = ('[[tool]]\nname = "box"\nfile = "box.msh"\nmotion = "force"\nforce = 1e-6\n'
              'mass = 1e-3\nfriction = 0.2\n')
    z, contact = project(stack(tmp_path, lift, weight), [up, up])
    bottom = top + contact.tools[1].displacement()[2]       # where the box was placed
    assert abs(bottom - top) < 1e-6 * H
    assert z[1] == pytest.approx(bottom - 0.5 * H, abs=TOL)
    assert z[0] == pytest.approx(bottom - 1.5 * H, abs=TOL)
    assert np.all(z[0] > 0.5 * H)                            # above the plate still
    c = contact.summary()
    assert c["max_penetration_tool"] <= TOL and c["max_penetration_ply"] <= TOL
