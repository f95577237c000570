"""A seamless loop (solver/loop.py): a repeating ride's periodic solution has no step at its seam
bigger than the steps inside it; a shot that does not repeat is refused saying what differs."""

import math

import numpy as np
import pytest

from addon.solver import Settings, simulate
from addon.solver import loop as loop_mod
from devkit import synthetic as syn

from .helpers import body_and_bones

FPS = 24.0
N = 48  # a 2 s cycle


def _rough_road(frames, v=8.0, hz=1.5, heave=0.04, pitch=0.03, surge=0.6):
    """A car driving forward over a repeating rough road: heave, pitch and a surge of speed at
    `hz` (whole cycles in N frames)."""
    t = np.arange(frames) / FPS
    w = 2 * math.pi * hz
    x = v * t + surge / w * np.sin(w * t)
    m = np.stack([syn.rotation_y(pitch * math.sin(w * ti)) for ti in t])
    m[:, 0, 3] = x
    m[:, 2, 3] = heave * np.sin(w * t + 0.7)
    return m


def _in_vehicle(points, vehicle):
    return syn.relative_to_vehicle(points, vehicle)


def test_the_loop_has_no_step_at_its_seam_and_a_plain_solve_does():
    body, head, _chest = body_and_bones("metarig")
    vehicle = _rough_road(N + 3)
    inputs = syn.static_inputs(body, vehicle)
    got = loop_mod.solve(body, Settings(), inputs, 0, N, FPS)
    rel = _in_vehicle(got.result.positions, vehicle[:N])[:, head]
    inside = np.linalg.norm(np.diff(rel, axis=0), axis=-1).max()
    nxt = vehicle[N] @ np.linalg.inv(vehicle[0])  # the next cycle's first frame is this one's first
    seam = np.linalg.norm(rel[0] - rel[-1])
    assert seam <= 1.2 * inside, f"the seam steps {1000 * seam:.2f} mm, the steps inside at most {1000 * inside:.2f}"
    assert np.allclose(nxt[:3, :3], vehicle[0, :3, :3], atol=1e-9)
    assert 2 <= got.settled_after <= got.cycles <= loop_mod.MAX_CYCLES, (got.settled_after, got.cycles)
    assert got.seam <= loop_mod.SETTLED
    plain = simulate(body, Settings(), syn.static_inputs(body, vehicle[:N]), FPS)
    p = _in_vehicle(plain.positions, vehicle[:N])[:, head]
    pop = np.linalg.norm(p[0] - p[-1])
    assert pop > 2 * inside, f"a plain solve of one cycle should pop at the seam ({1000 * pop:.2f} mm)"
    again = loop_mod.solve(body, Settings(), inputs, 0, N, FPS)
    assert np.array_equal(again.result.positions, got.result.positions), "not deterministic"


def test_a_shot_that_does_not_repeat_is_refused_saying_what_differs():
    body, _h, _c = body_and_bones("metarig")
    braking = syn.braking_vehicle(FPS, duration=3.0)
    with pytest.raises(loop_mod.LoopError, match="velocity differs by"):
        loop_mod.solve(body, Settings(), syn.static_inputs(body, braking), 0, N, FPS, first_frame=1)
    vehicle = _rough_road(N + 3)
    inputs = syn.static_inputs(body, vehicle)
    moved = inputs.pose.copy()
    moved[N:, :, 2, 3] += 0.01  # the authored pose a centimetre higher from the next cycle on
    with pytest.raises(loop_mod.LoopError, match="authored pose differs by 10 mm between frame 1 and frame 49"):
        loop_mod.solve(body, Settings(), syn.FrameInputs(vehicle, inputs.armature, moved), 0, N, FPS, first_frame=1)
    half = _rough_road(N + 3, hz=1.25)  # 2.5 cycles of the road in the range
    with pytest.raises(loop_mod.LoopError, match="does not loop"):
        loop_mod.solve(body, Settings(), syn.static_inputs(body, half), 0, N, FPS)


def test_a_ride_that_does_not_settle_stops_at_the_cap_with_a_clear_error(monkeypatch):
    body, _h, _c = body_and_bones("metarig")
    vehicle = _rough_road(N + 3)
    monkeypatch.setattr(loop_mod, "SETTLED", -1.0)  # no cycle can repeat within it: the cap must end it
    monkeypatch.setattr(loop_mod, "MAX_CYCLES", 6)
    with pytest.raises(loop_mod.LoopError, match="did not settle into a loop in 6 cycles"):
        loop_mod.solve(body, Settings(), syn.static_inputs(body, vehicle), 0, N, FPS)
