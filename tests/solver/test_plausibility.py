"""The head's motion against the powered-ragdoll envelopes of ../shared/reference/occupant
(issue 14): 8 m/s^2 braking from 15 m/s and a 50 km/h crash (half-sine pulse, 0.15 s), the
metarig driver at 24, 30 and 60 fps; the figures are measured from 60 fps samples."""

import plausibility as pl
import pytest

from addon.solver import preset


@pytest.mark.parametrize("name", ["car_driver", "car_driver_belted"])
@pytest.mark.parametrize("shot", ["braking", "crash"])
def test_the_car_driver_stays_inside_the_envelopes(shot, name):
    settings = preset(name)
    make = pl.braking if shot == "braking" else pl.crash
    f = pl.figures(*pl.head_excursion(settings, make, 60))
    missed = pl.check(shot, f, belted="belted" in name)
    assert not missed, f"{name} {shot}: {missed} ({f})"
    peaks = [pl.figures(*pl.head_excursion(settings, make, fps))["peak"] for fps in (24, 30)]
    spread = max(abs(p - f["peak"]) for p in peaks) / f["peak"]
    assert spread <= 0.05, f"{shot}: 24 and 30 fps peaks differ from 60 fps by {spread * 100:.1f} %"


def test_the_talks_equation_alone_whips_back_after_a_crash():
    """What the recovery damping and the stiffening's rise time are for: without them the same
    crash misses the envelopes (peak, overshoot and return speed), as the issue measured."""
    settings = preset("car_driver").replace(recovery_damping=0.0, calm_rise_time=0.0)
    f = pl.figures(*pl.head_excursion(settings, pl.crash, 60))
    missed = {m.split()[0] for m in pl.check("crash", f)}
    assert {"peak", "overshoot", "return_speed"} <= missed, f
    assert f["return_speed"] > 10.0, f"the undamped body snaps back at {f['return_speed']:.1f} m/s"


def test_the_shoulder_belt_holds_the_chest_and_folds_the_body_less():
    import numpy as np

    from addon.solver import simulate
    from addon.solver.limits import chest_particle
    from devkit import synthetic as syn

    t, d, onset, stop = pl.crash(60)
    body = syn.metarig_rider()
    vehicle = syn.translation_track(d[:, None] * syn.FORWARD)
    chest = chest_particle(body)
    out = {}
    for belt in (0.0, 0.05):
        r = simulate(body, preset("car_driver").replace(shoulder_belt=belt), syn.static_inputs(body, vehicle), 60)
        rel = syn.relative_to_vehicle(r.positions, vehicle) - syn.relative_to_vehicle(r.goals, vehicle)
        out[belt] = np.linalg.norm(rel[:, chest], axis=-1).max()
    assert out[0.05] < 0.5 * out[0.0], f"the belted chest moves {out[0.05]:.3f} m, unbelted {out[0.0]:.3f} m"


def test_the_stiffening_rising_at_once_snaps_the_body_back():
    """The rise time is what keeps the calm stiffening from snapping: rising at once, the crash's
    return is faster than a person recovers."""
    f = pl.figures(*pl.head_excursion(preset("car_driver").replace(calm_rise_time=0.0), pl.crash, 60))
    assert f["return_speed"] > 5.0, f


CAR_PRESETS = ["car_driver", "car_passenger", "car_driver_belted", "car_passenger_belted"]


@pytest.mark.parametrize("name", CAR_PRESETS)
@pytest.mark.parametrize("manoeuvre", ["lane_change", "cornering", "bump"])
def test_lateral_and_vertical_manoeuvres_stay_inside_the_envelopes(manoeuvre, name):
    """The reference's lane change, cornering and speed bump (issue 26), the car rolling and
    pitching as the reference's does: every envelope of REPORT.md holds (the head out of both
    turns, the torso rolling outward), and in the turns the head moves at least as far as in
    the same manoeuvre with the car kept level. Before, it leaned into the turns."""
    settings = preset(name)
    f = pl.manoeuvre_figures(settings, manoeuvre)
    missed = pl.check_lateral(manoeuvre, f)
    assert not missed, f"{name} {manoeuvre}: {missed} ({f})"
    if manoeuvre != "bump":
        level = pl.manoeuvre_figures(settings, manoeuvre, rotation=False)
        assert f["peak"] >= level["peak"], f"the roll took the head in: {f['peak']:.3f} against {level['peak']:.3f}"


@pytest.mark.parametrize("name", CAR_PRESETS)
def test_a_nose_dive_moves_the_head_forward_at_least_as_far_as_a_level_stop(name):
    """Braking at 8 m/s^2 in a car that dives about 3 degrees: the head goes forward, at least
    as far as in the same stop kept level. Before, the balance righted the rider against world
    gravity and the head went back while the car braked."""
    settings = preset(name)
    _t, dive, _r, _a = pl.head_motion(settings, "dive", 60)
    _t, level, _r, _a = pl.head_motion(settings, "dive", 60, rotation=False)
    ahead, ahead_level = float(-dive[:, 1].min()), float(-level[:, 1].min())  # the car's forward is -Y
    assert ahead >= ahead_level > 0.02, (ahead, ahead_level)
