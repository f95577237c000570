"""Standing riders within a person's balance (issue 37): balanced where people balance with their
feet in place, thrown with the pull where they cannot, held by the arms where they hold on. A
rider standing on a level bed braking from 14 m/s with 0.3 s ramps (scripts/standing.py); the
envelopes are the issue's, from sled tests with standing volunteers (Krasna et al. 2021) and
postural responses (Trivedi 2009, Bortolami 2003)."""

import numpy as np
import pytest
import standing as st

from addon.solver import preset, simulate
from devkit import synthetic as syn


@pytest.fixture(scope="module")
def free():
    return {d: st.run(preset("truck_bed_standing", step=True), d) for d in (1.0, 2.5, 8.0)}


def _inside(f, envelope):
    return {
        k: f[k] for k, (lo, hi) in envelope.items() if not ((lo is None or f[k] >= lo) and (hi is None or f[k] <= hi))
    }


@pytest.mark.parametrize("decel", [1.0, 2.5, 8.0])
def test_a_standing_rider_with_nothing_to_hold_keeps_to_the_envelopes(free, decel):
    f = free[decel]
    missed = _inside(f, st.ENVELOPES[("free", decel)])
    assert not missed, f"{decel} m/s^2: {missed} (all: {f})"


def test_balanced_at_1_thrown_at_8(free):
    """Under 1 m/s^2 the rider leans back against the braking, about atan(a / g) = 5.8 degrees,
    and the head stays within centimetres; at 8 it cannot, and goes forward at least 15 cm, never
    more than 5 cm behind its place while the bed decelerates (it leaned back 36 cm before)."""
    assert 1.0 <= free[1.0]["lean_hold"] <= 9.0 and free[1.0]["peak"] <= 0.06, free[1.0]
    assert free[8.0]["peak"] >= 0.15 and free[8.0]["behind_braking"] <= 0.05, free[8.0]
    assert free[8.0]["peak"] > 5 * max(free[1.0]["peak"], 0.01)


def test_without_the_unbalanced_pull_the_hard_stop_plays_backwards():
    """What throws it is the pull its balance does not answer: with unbalanced_response 0 the
    same rider leans back against 8 m/s^2 as far as the lean's cap lets it, its head well behind
    its place while the bed still brakes (as every standing rider did before)."""
    f = st.run(preset("truck_bed_standing", unbalanced_response=0.0), 8.0)
    assert f["behind_braking"] > 0.15, f


def test_a_lower_limit_balances_less_and_throws_farther():
    strong = st.run(preset("truck_bed_standing", balance_limit=3.0), 2.5)
    weak = st.run(preset("truck_bed_standing", balance_limit=0.5), 2.5)
    assert weak["lean_hold"] < strong["lean_hold"] - 3.0, (weak, strong)
    assert weak["peak"] > strong["peak"] + 0.02, (weak, strong)


@pytest.mark.parametrize("step", [True, False])
def test_the_thrown_body_comes_back_no_faster_than_a_person_and_is_upright_again(step):
    """Thrown by an 8 m/s^2 stop, the head comes back at 1 m/s at most and is where it stood 2 s
    after the stop, stepping or not; with the feet in place it folds (the trunk leans forward
    farther than the shins: a stepping foot's shin leans back instead)."""
    body = syn.standing_rider()
    t, bed, stop = st.bed_motion(8.0)
    s = preset("truck_bed_standing", step=step)  # stepping is not on in the preset yet
    res = simulate(body, s, syn.static_inputs(body, bed), st.FPS)
    t, bed = t[s.preroll_frames :], bed[s.preroll_frames :]
    pos = syn.relative_to_vehicle(res.positions, bed)
    hb = body.names.index("spine.006")
    head = 0.5 * (pos[:, body.head_particle[hb]] + pos[:, body.tail_particle[hb]])
    fwd = (head - head[0]) @ syn.FORWARD
    back_speed = -np.gradient(fwd, t).min()
    assert back_speed <= 1.0, f"the head came back at {back_speed:.2f} m/s"
    assert abs(fwd[np.argmin(np.abs(t - (stop + 2.0)))]) < 0.01
    if step:
        return
    # It folds: at its peak the trunk leans forward farther than the shins.
    peak = int(np.argmax(fwd))

    def forward_lean(a, b):
        d = pos[peak, body.head_particle[body.names.index(b)]] - pos[peak, body.head_particle[body.names.index(a)]]
        d0 = pos[0, body.head_particle[body.names.index(b)]] - pos[0, body.head_particle[body.names.index(a)]]
        return np.degrees(np.arctan2(-d[1], d[2]) - np.arctan2(-d0[1], d0[2]))

    shin, trunk = forward_lean("foot.L", "shin.L"), forward_lean("thigh.L", "spine.004")
    assert shin > 2.0 and trunk > shin + 2.0, (shin, trunk)


def test_holding_a_rail_the_arms_hold_the_body():
    f = st.run(preset("standing_holding_on"), 8.0, syn.standing_holding_rider())
    missed = _inside(f, st.ENVELOPES[("holding", 8.0)])
    assert not missed and f["contacts_held"], f


def test_seated_riders_are_not_limited():
    """The limit is a standing rider's feet: a motorbike rider, seated and leaning into what it
    feels, answers as before."""
    body = syn.metarig_rider()
    veh = syn.braking_vehicle(60, duration=3.0)
    s = preset("motorbike_rider")
    a = simulate(body, s, syn.static_inputs(body, veh), 60)
    b = simulate(body, s.replace(balance_limit=0.1, unbalanced_response=2.0), syn.static_inputs(body, veh), 60)
    assert np.array_equal(a.positions, b.positions)


@pytest.mark.parametrize("ramp, fps", [(0.3, 24), (0.3, 60), (0.6, 24), (0.6, 60)])
def test_on_a_climb_the_rider_leans_forward_through_the_hold(ramp, fps):
    """Issue 46: on a bed that pitches onto an 8 degree climb the rider leans 4 to 12 degrees
    forward through the hold (from a quarter second after the bed is on the slope). Gravity
    turning in the bed's frame was taken for a pull that throws the body, and the lean dipped to
    2.9 degrees (0.3 s ramp at 60 fps) and crept back over two seconds."""
    c = st.climb(preset("truck_bed_standing"), fps, ramp)
    lo, hi = st.CLIMB
    assert lo <= c["least"] and c["most"] <= hi, c
