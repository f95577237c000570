"""Riders of every size (issue 37, item 5): by default a rider scaled by s moves like a scaled
copy of itself, its head's peak s times as far (within 15 %), seated and standing; with
sized_tone off every size gets the adult's tone, the same centimetres."""

import numpy as np
import plausibility as pl
import pytest
import standing as st

from addon.solver import preset, simulate
from devkit import synthetic as syn

SCALES = (0.6, 1.0, 1.3)


def _crash_head(settings, s):
    """(peak displacement of the head in the car's frame, m; seconds from the onset) of the
    metarig driver, its armature object scaled by s, in a 50 km/h crash (no colliders)."""
    t, d, onset, _stop = pl.crash(60)
    body = syn.metarig_rider()
    car = syn.translation_track(d[:, None] * syn.FORWARD)
    res = simulate(body, settings, syn.static_inputs(body, car, np.diag([s, s, s, 1.0])), 60)
    head = syn.relative_to_vehicle(res.positions, car[settings.preroll_frames :])[
        :, body.tail_particle[body.names.index("spine.006")]
    ]
    disp = np.linalg.norm(head - head[0], axis=-1)
    i = int(np.argmax(disp))
    return float(disp[i]), float(t[settings.preroll_frames :][i] - onset)


@pytest.mark.parametrize("posture", ["seated", "standing"])
def test_a_scaled_rider_moves_like_a_scaled_copy(posture):
    if posture == "seated":
        peaks = {s: _crash_head(preset("car_driver"), s) for s in SCALES}
    else:
        peaks = {
            s: (lambda f: (f["peak"], f["t_peak"]))(st.run(preset("truck_bed_standing"), 8.0, scale=s)) for s in SCALES
        }
    adult = peaks[1.0][0]
    for s in SCALES:
        ratio = peaks[s][0] / (s * adult)
        assert 0.85 <= ratio <= 1.15, f"{posture} x{s}: head {peaks[s][0] * 100:.1f} cm, {ratio:.2f} of a scaled copy's"
    if posture == "seated":  # a pendulum's time: at most sqrt(s) longer
        assert peaks[1.3][1] <= np.sqrt(1.3) * peaks[1.0][1] + 1 / 60 and peaks[0.6][1] <= peaks[1.0][1] + 1 / 60


def test_without_sized_tone_every_size_moves_the_same_centimetres():
    """The setting is what scales it: off, the child-sized driver's head moves as many
    centimetres as the adult's (so it turns 1.7 times as far), as every rider did before."""
    s = preset("car_driver", sized_tone=False)
    child, adult = _crash_head(s, 0.6)[0], _crash_head(s, 1.0)[0]
    assert abs(child / adult - 1.0) < 0.1, (child, adult)


def test_sizing_keeps_rigid_rigid_and_changes_nothing_at_the_adult_size():
    rigid = preset("rigid")
    assert all(
        getattr(rigid.sized(s), f"stiffness_{r}") == 1.0 for s in (0.6, 1.3) for r in ("pelvis", "spine", "legs")
    )
    d = preset("car_driver")
    assert d.sized(1.0) is d
    small = d.sized(0.6)
    assert small.stiffness_spine > d.stiffness_spine and np.isclose(small.tether_radius, 0.6 * d.tether_radius)
    assert np.isclose(small.stiffness_spine, d.stiffness_spine / 0.6, rtol=0.05)
