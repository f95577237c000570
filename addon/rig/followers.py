"""The follower bones' poses: a KEYED deform bone (rig.graph) holds its authored pose relative
to the simulated bone it follows, at every frame, against its parent's pose as the bake leaves
it. Arrays and names only."""

from __future__ import annotations

import numpy as np

from ..solver import pose as posemod
from .graph import KEYED, NATURAL, SIMULATED


def base_steps(followers, graph, authored, column, simulated, sim_index, rest, parent):
    """(name, (F, 4, 4) local bases) of the followers, a generator that yields after each.

    authored: (F, S, 4, 4) armature-space authored poses of the sampled bones, `column` their
    name -> index; simulated: (F, B, 4, 4) the solver's poses, `sim_index` name -> index; rest:
    name -> (4, 4) rest matrix in armature space; parent: name -> parent's name or None."""
    if not followers:
        return []
    auth = authored.astype(np.float64)
    new = {}

    def authored_of(name):
        return auth[:, column[name]]

    def moved(name):
        if name in new:
            return new[name]
        st = graph.status.get(name)
        if st == SIMULATED:
            out = simulated[:, sim_index(name)]
        elif st == KEYED:
            x = graph.follows[name]
            out = moved(x) @ posemod.affine_inverse(authored_of(x)) @ authored_of(name)
        elif st == NATURAL and graph.driver.get(name):
            d = graph.driver[name]
            out = moved(d) @ posemod.affine_inverse(authored_of(d)) @ authored_of(name)
        else:
            out = authored_of(name)
        new[name] = out
        return out

    out = []
    for y in followers:
        here = rest[y]
        up = parent[y]
        if up is not None:
            rel = np.linalg.solve(rest[up], here)
            basis = np.linalg.inv(rel) @ posemod.affine_inverse(moved(up)) @ moved(y)
        else:
            basis = np.linalg.inv(here) @ moved(y)
        out.append((y, basis))
        yield
    return out
