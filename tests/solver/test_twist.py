"""A bone turns about its own axis only where the simulated motion says how (issue 43).

A cluster whose points lie near one line through its head (the metarig's and Rigify's shoulders:
the upper arm starts 3.3 cm off the shoulder's tail, nearly on its line) keeps its authored twist,
carried by the shortest arc of that line, in the strain limiting and in the pose out alike, so
the keys put every joint where the solver did. Before, the fit spun such shoulders up to 175
degrees and the pose out missed their particles by 20 to 40 mm.
"""

import json
import os

import numpy as np
import pytest

from addon.solver import Body, FrameInputs, Settings, pose, preset, simulate
from addon.solver.body import base_role
from devkit import synthetic as syn
from devkit import twist

from .helpers import crash_vehicle

CASES = os.path.join(os.path.dirname(os.path.dirname(__file__)), "data", "solver_cases")


def _twists(body, authored, baked):
    roles = [base_role(r) for r in body.roles]
    sim = [b for b in range(body.n_bones) if roles[b]]
    return twist.figures(authored[:, sim], baked[:, sim], [roles[b] for b in sim]), sim


@pytest.mark.parametrize("name", ["car_driver", "car_passenger", "car_driver_belted", "car_passenger_belted"])
def test_the_crash_drivers_bones_keep_their_twist(name):
    """The envelopes of the issue, on the metarig rider through a crash: the clavicles within 30
    degrees of their authored twist, every other bone within 45, no bone's twist changing by
    more than 10 degrees from one frame to the next (before: the shoulders 117 to 165 degrees,
    up to 109 in one frame)."""
    body = syn.metarig_rider()
    inputs = syn.static_inputs(body, crash_vehicle(24))
    res = simulate(body, preset(name), inputs, 24)
    got, sim = _twists(body, inputs.pose, res.pose)
    assert got["clavicles"][0] <= 30.0, f"{body.names[sim[got['clavicles'][1]]]} twists {got['clavicles'][0]:.0f} deg"
    for group, (big, b, jump, j) in got.items():
        assert big <= 45.0, f"{group}: {body.names[sim[b]]} twists {big:.0f} deg"
        assert jump <= 10.0, f"{group}: {body.names[sim[j]]}'s twist changes {jump:.0f} deg in one frame"


def _replay(path):
    meta = json.load(open(path))
    arr = np.load(path.replace(".json", ".npz"))
    body = Body.build(
        names=meta["names"],
        parents=meta["parents"],
        heads=arr["heads"],
        tails=arr["tails"],
        roles=meta["roles"],
        connected=meta["connected"],
        rest_matrices=arr.get("rest_matrices", None),
    )
    settings = Settings().replace(**meta["settings"])
    inputs = FrameInputs(vehicle=arr["vehicle"], armature=arr["armature"], pose=arr["pose"])
    return body, settings, simulate(body, settings, inputs, meta["fps"])


@pytest.mark.parametrize("case", sorted(f for f in os.listdir(CASES) if f.endswith(".json")))
def test_the_keys_put_every_joint_where_the_solver_did_in_the_outside_cases(case):
    """Six cases from an outside check (bodies, settings and inputs as data): the pose out put a
    spine's or a clavicle's tail, or a forearm's head, 20 to 40 mm from its particle. Every
    simulated bone's head and tail now within 1 mm (the head's tail aside where head_level
    turns it in the pose out)."""
    body, settings, res = _replay(os.path.join(CASES, case))
    sim = body.sim_bones
    world = res.world[:, sim]
    heads = world[..., :3, 3]
    tails = heads + np.einsum("fbij,bj->fbi", world[..., :3, :3], body.tail_offset[sim])
    eh = np.linalg.norm(heads - res.positions[:, body.head_particle[sim]], axis=-1).max(axis=0)
    et = np.linalg.norm(tails - res.positions[:, body.tail_particle[sim]], axis=-1).max(axis=0)
    if settings.head_level > 0:
        et = np.where([body.roles[b] == "head" for b in sim], 0.0, et)
    worst = int(np.argmax(np.maximum(eh, et)))
    assert max(eh[worst], et[worst]) <= 1e-3, (
        f"{case}: {body.names[sim[worst]]} {max(eh[worst], et[worst]) * 1000:.2f} mm from its particles"
    )


def test_which_clusters_are_near_a_line():
    """The metarig's shoulders are (their twist is the goal's); its chest and pelvis are not
    (their children spread across them and fix their turn)."""
    body = syn.metarig_rider()
    lines = {body.names[body.units[u].bone]: share for u, (share, _w) in body.line_clusters.items()}
    assert lines == {"shoulder.L": 0.0, "shoulder.R": 0.0}, lines


def _line_body(across):
    """A chest with one shoulder whose upper arm starts 3 cm past its tail and `across` (m) off
    its line."""
    bones = [
        ("chest", None, (0.0, 0.0, 1.0), (0.0, 0.0, 1.3), "pelvis"),
        ("shoulder", "chest", (0.02, 0.0, 1.25), (0.2, 0.0, 1.26), "clavicle.L"),
        ("arm", "shoulder", (0.23, 0.0, 1.262 + across), (0.25, 0.0, 1.0), "upper_arm.L"),
    ]
    names = [b[0] for b in bones]
    parents = [names.index(b[1]) if b[1] else -1 for b in bones]
    return Body.build(
        names, parents, np.array([b[2] for b in bones]), np.array([b[3] for b in bones]), [b[4] for b in bones]
    )


@pytest.mark.parametrize("across", [0.0, 0.004, 0.012])
def test_the_pose_out_gives_back_any_rigid_turn_of_a_cluster_near_a_line(across):
    """Whatever rotation the strain limiting leaves a line cluster in (a collider may turn it
    about its line), the pose out puts its points back where they are: the shortest arc of the
    line, then the turn about it that the points across it show."""
    body = _line_body(across)
    u = body.unit_of_bone[body.bone_index("shoulder")]
    assert u in body.line_clusters
    unit = body.units[u]
    rng = np.random.default_rng(5)
    goal = body.rest_points[list(unit.points)] - body.rest_points[unit.head]
    turns = np.stack([pose.matrix_from_quat(q) for q in rng.normal(size=(8, 4))])
    sim = np.einsum("fij,cj->fci", turns, goal)
    got = pose._line_turn(np.broadcast_to(goal, sim.shape), sim, np.asarray(body.line_clusters[u][1]))
    err = np.linalg.norm(np.einsum("fij,cj->fci", got, goal) - sim, axis=-1).max()
    assert err < 1e-9, f"the points are {err * 1000:.4f} mm off"
