"""The rig graph and the follower math (addon.rig.graph, addon.rig.followers) on names and
arrays, with no Blender: the statuses of a Rigify-like deform chain, and a follower that keeps
its authored pose relative to the simulated bone it follows."""

import numpy as np

from addon.rig import followers, graph
from addon.solver import pose as posemod


def _rigify_like():
    # DEF-spine.006 copies ORG-spine.006, which copies the head control; the face hangs off
    # ORG-face, a child of ORG-spine.006; DEF-face deforms under ORG-face.
    parent = {
        "root": None,
        "head": "root",
        "ORG-spine.006": "root",
        "DEF-spine.006": "root",
        "ORG-face": "ORG-spine.006",
        "DEF-face": "ORG-face",
        "prop": "root",
    }
    deform = {n: n.startswith("DEF-") for n in parent}
    copies = {"DEF-spine.006": "ORG-spine.006", "ORG-spine.006": "head", "prop": "nowhere"}
    return list(parent), parent, deform, copies


def test_a_source_of_a_simulated_bone_attaches_what_hangs_from_it_and_keys_its_deform_bones():
    names, parent, deform, copies = _rigify_like()
    g = graph.analyse(names, parent, deform, copies, ["DEF-spine.006"])
    assert g.status == {
        "root": graph.STILL,
        "head": graph.ATTACHED,
        "ORG-spine.006": graph.ATTACHED,
        "DEF-spine.006": graph.SIMULATED,
        "ORG-face": graph.ATTACHED,
        "DEF-face": graph.KEYED,
        "prop": graph.STILL,  # a copy of a bone that is not there counts as none
    }
    assert g.keyed == ["DEF-face"] and g.follows["DEF-face"] == "DEF-spine.006"
    assert g.needed(parent) == {"DEF-face", "DEF-spine.006", "ORG-face"}
    # Without the simulated bone nothing is a source: nothing is attached or keyed.
    none = graph.analyse(names, parent, deform, copies, [])
    assert graph.KEYED not in none.status.values() and graph.ATTACHED not in none.status.values()


def _rigid(angle, axis, t):
    q = np.array([np.cos(angle / 2), *(np.sin(angle / 2) * np.asarray(axis, float))])
    m = np.eye(4)
    m[:3, :3] = posemod.matrix_from_quat(q[None])[0]
    m[:3, 3] = t
    return m


def test_a_follower_keeps_its_authored_pose_relative_to_the_bone_it_follows():
    names, parent, deform, copies = _rigify_like()
    g = graph.analyse(names, parent, deform, copies, ["DEF-spine.006"])
    F = 5
    rng = np.random.default_rng(3)
    column = {n: i for i, n in enumerate(names)}
    authored = np.stack([[_rigid(rng.uniform(-1, 1), [0, 0, 1], rng.normal(size=3)) for _ in names] for _ in range(F)])
    moves = [_rigid(0.3 * f, [1, 0, 0], [0.0, 0.01 * f, 0.0]) for f in range(F)]
    sim_index = {"DEF-spine.006": 0}.__getitem__
    simulated = np.stack([[moves[f] @ authored[f, column["DEF-spine.006"]]] for f in range(F)])
    rest = {n: _rigid(0.1 * i, [0, 1, 0], [0.0, 0.0, 0.1 * i]) for i, n in enumerate(names)}
    steps = followers.base_steps(["DEF-face"], g, authored, column, simulated, sim_index, rest, parent)
    out = []
    while True:
        try:
            next(steps)
        except StopIteration as done:
            out = done.value
            break
    ((name, basis),) = out
    assert name == "DEF-face" and basis.shape == (F, 4, 4)
    # Composed again under its parent (ORG-face, attached: as authored), the follower sits where
    # the simulated bone's motion carries its authored pose.
    rel = np.linalg.solve(rest["ORG-face"], rest["DEF-face"])
    posed = authored[:, column["ORG-face"]] @ rel @ basis
    want = np.stack([moves[f] @ authored[f, column["DEF-face"]] for f in range(F)])
    np.testing.assert_allclose(posed, want, atol=1e-12)
    assert np.abs(posed - authored[:, column["DEF-face"]]).max() > 1e-2  # it did move
