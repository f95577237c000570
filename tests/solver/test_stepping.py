"""Standing riders step (issue 47): on a level bed braking with 0.3 s ramps, nothing held, the
standing preset with `step` on (not yet on in the preset): no step at 1 m/s^2, a step forward at
2.5 and 8 m/s^2 (a second at 8, where a stride does not catch the body), planted feet that do
not slide, and the stance again after the braking; no step for a rider holding on, a seated
one, or with `step` off."""

import numpy as np
import pytest

from addon.solver import preset, simulate
from devkit import synthetic as syn
from scripts import standing as st


def _ride(decel, settings=None, body=None):
    body = body or syn.standing_rider()
    t, bed, stop = st.bed_motion(decel)
    s = settings or preset("truck_bed_standing", step=True)
    res = simulate(body, s, syn.static_inputs(body, bed), st.FPS)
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


def test_the_steps_meet_the_envelopes_of_a_person():
    for decel in (2.5, 8.0):
        f = st.run(preset("truck_bed_standing", step=True), decel, syn.standing_rider())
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
