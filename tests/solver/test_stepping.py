"""Standing riders step (issue 47): on a level bed braking with 0.3 s ramps, nothing held, the
standing preset (`step` on): no step at 1 m/s^2, a step forward at 2.5 and 8 m/s^2 (a second at
8, where a stride does not catch the body), planted feet that do not slide, the body carried over
its feet without a jolt, and the stance again after the braking; no step for a rider holding on,
a seated one, or with `step` off; a keyed limit plans the steps."""

from dataclasses import replace

import numpy as np
import pytest

from addon.solver import preset, simulate
from devkit import synthetic as syn
from scripts import standing as st


def _ride(decel, settings=None, body=None, curves=None):
    body = body or syn.standing_rider()
    t, bed, stop = st.bed_motion(decel)
    s = settings or preset("truck_bed_standing")
    res = simulate(body, s, replace(syn.static_inputs(body, bed), curves=curves), st.FPS)
    return body, res, t[s.preroll_frames :], bed[s.preroll_frames :], stop


def test_no_step_at_one_metre_per_second_squared():
    body, res, _t, bed, _stop = _ride(1.0)
    assert res.steps == ()
    pos = syn.relative_to_vehicle(res.positions, bed)
    feet = [p for g in ("foot.L", "foot.R") for p in body.contacts[g]]
    assert np.linalg.norm(pos[:, feet] - pos[:1, feet], axis=-1).max() <= 1e-3


@pytest.mark.parametrize("decel, forward_steps", [(2.5, 1), (8.0, 2)])
def test_a_pull_the_feet_cannot_hold_makes_the_rider_step_and_step_back(decel, forward_steps):
    """Each step's swing is reported (foot, frames, length); the first starts within 1 s of the
    onset; the steps forward are 10 cm or more (the capture point's shift past the limit, within
    a stride); the same feet step back to the stance after the braking."""
    _body, res, t, _bed, stop = _ride(decel)
    ahead = [s for s in res.steps if t[s[1]] < stop]
    back = [s for s in res.steps if t[s[1]] >= stop]
    assert len(ahead) == forward_steps and all(s[3] >= 0.10 for s in ahead), res.steps
    assert t[ahead[0][1]] - st.T_BRAKE <= 1.0
    assert sorted(s[0] for s in back) == sorted(s[0] for s in ahead), res.steps
    assert all(t[s[2]] <= stop + 2.5 for s in back)


def test_the_standing_presets_step_and_the_seated_ones_do_not():
    """`step` is on in both standing presets (a rider holding on does not step while its hands
    hold: test_no_step_with_the_feet_held_or_seated) and off in every seated one."""
    from addon.solver.settings import PRESETS

    for name in PRESETS:
        s = preset(name)
        assert s.step == (s.balance_mode == "STANDING"), name


def test_the_steps_meet_the_envelopes_of_a_person():
    for decel in (2.5, 8.0):
        f = st.run(preset("truck_bed_standing"), decel, syn.standing_rider())
        missed = {
            k: f[k]
            for k, (lo, hi) in st.STEPPING.items()
            if (lo is not None and f[k] < lo) or (hi is not None and f[k] > hi)
        }
        assert not missed, (decel, missed, f["steps"])


@pytest.mark.parametrize(
    "settings, body",
    [
        (preset("truck_bed_standing", step=False), None),
        (preset("standing_holding_on", step=True), "holding"),
        (preset("car_driver", step=True), "seated"),
    ],
)
def test_no_step_with_the_feet_held_or_seated(settings, body):
    body = {None: syn.standing_rider, "holding": syn.standing_holding_rider, "seated": syn.metarig_rider}[body]()
    _b, res, _t, bed, _stop = _ride(8.0, settings, body)
    assert res.steps == ()
    pos = syn.relative_to_vehicle(res.positions, bed)
    feet = [p for g in ("foot.L", "foot.R") for p in body.contacts[g]]
    assert np.linalg.norm(pos[:, feet] - pos[:1, feet], axis=-1).max() <= 1e-3


@pytest.mark.parametrize("decel", [2.5, 8.0])
def test_the_body_goes_over_its_feet_without_a_jolt(decel):
    """While the feet step, the pelvis and the head (the bed's frame, 60 fps) accelerate at most
    4 m/s^2: half the hardest pull, about what a planted shoe's friction gives a body it carries.
    Before, the body above the legs was eased over each step as the foot is (12 m/s^2 for a 40
    cm step in 0.45 s), and its speed jumped where the balance's throw handed over to the step:
    the pelvis 9.8 and 11.4 m/s^2, the head 10.1 and 9.9."""
    body, res, _t, bed, _stop = _ride(decel)
    pos = syn.relative_to_vehicle(res.positions, bed)
    during = np.zeros(len(pos) - 2, dtype=bool)
    for _g, first, last, _length in res.steps:
        during[max(first - 1, 0) : last + 1] = True
    assert during.any()
    head = body.tail_particle[body.names.index("spine.006")]
    for name, p in (("pelvis", body.head_particle[body.sim_bones[0]]), ("head", head)):
        acc = np.linalg.norm(np.diff(pos[:, p], 2, axis=0), axis=-1) * st.FPS**2
        assert acc[during].max() <= 4.0, f"{decel} m/s^2: the {name} at {acc[during].max():.1f} m/s^2 in a step"


def test_a_keyed_balance_limit_plans_the_steps():
    """The steps come from the pull beyond the balance's limit as keyed: a limit keyed up to 20
    m/s^2 over the whole shot holds the feet in place at 8, as the constant 20 does."""
    body = syn.standing_rider()
    t, _bed, _stop = st.bed_motion(8.0)
    F = len(t)
    _b, constant, *_ = _ride(8.0, preset("truck_bed_standing", balance_limit=20.0))
    _b, keyed, *_ = _ride(8.0, body=body, curves={"balance_limit": np.full(F, 20.0)})
    _b, plain, *_ = _ride(8.0, body=body)
    assert plain.steps and constant.steps == () and keyed.steps == (), (plain.steps, keyed.steps)


def test_no_step_starts_while_a_foot_is_let_go():
    """A foot whose hold is keyed below 1 is the animator's: with the left foot let go over the
    whole braking (keyed, or the constant), the rider takes no step at 8 m/s^2."""
    t, _bed, _stop = st.bed_motion(8.0)
    _b, keyed, *_ = _ride(8.0, curves={"hold_foot_l": np.zeros(len(t))})
    _b, constant, *_ = _ride(8.0, preset("truck_bed_standing", hold_foot_l=0.0))
    assert keyed.steps == () and constant.steps == (), (keyed.steps, constant.steps)
