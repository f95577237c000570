"""The UI in a real, windowed Blender: the panel as drawn, Bake Ride as a user starts it, Esc,
undo and redo. Each test starts Blender with the extension installed from its zip."""

import os

import pytest

from .conftest import MODULE, data_blocks, sample, samples


def test_the_zip_installs_and_enables_through_the_extension_operator(installed):
    _home, res, zip_path = installed
    assert res["install"] == ["FINISHED"], res
    assert res["enabled"] == [MODULE], f"enabled add-ons: {res['enabled']}"
    assert os.path.basename(zip_path).startswith("ridealong-")


def test_every_panel_draws_without_error_for_every_samples_rider(scenario):
    files = [sample(n) for n in samples()]
    run = scenario("panels", *files, timeout=400)
    riders = run["riders"]
    assert len(riders) >= len(files), f"riders drawn: {sorted(riders)}"
    for rider, drawn in riders.items():
        for panel in run["panels"]:
            entry = drawn.get(f"{panel}.draw")
            assert entry and entry["calls"] > 0, f"{rider}: {panel} was not drawn ({sorted(drawn)})"
            assert not entry["errors"], f"{rider}: {panel} raised {entry['errors']}"
    assert not run.errors(), "Blender printed Python errors:\n" + "\n".join(run.errors())


def test_bake_ride_from_the_menu_search_runs_modally_with_progress(scenario):
    run = scenario("bake", blend=sample("city_braking"))
    progress = run["progress"]
    fractions = [f for _t, f, _s in progress]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0, f"progress not rising to 1: {fractions[-5:]}"
    assert {s for _t, _f, s in progress} >= {"sampling"}, f"stages: {sorted({s for *_x, s in progress})}"
    # Modal: the window kept turning between the bake's steps, at several progress points.
    seen = run["progress_seen_while_running"]
    assert run["turns_while_running"] >= 3 and len(seen) >= 3, f"turns {run['turns_while_running']}, {progress}"
    assert seen[0] > 0 and seen[-1] < 1, f"progress seen while it ran: {seen}"
    before, after = run["before"], run["after"]
    assert after["action"] != before["action"] and after["keys"] > before["keys"], (before, after)
    assert before["action"] in after["actions"], "the authored action is gone"
    assert any(line.startswith("Baked ") for line in run["reports"]), run["reports"]


def test_esc_during_a_bake_leaves_the_file_bit_identical(scenario, tmp_path):
    run = scenario("esc", tmp_path / "before.blend", tmp_path / "after.blend", blend=sample("car_crash"))
    assert 0 < run["progress_at_esc"] < 1, run["progress_at_esc"]
    assert run["steps_after_esc"] == 0, "the bake went on after Esc"
    assert run["after"] == run["before"], (run["before"], run["after"])
    before, after = data_blocks(tmp_path / "before.blend"), data_blocks(tmp_path / "after.blend")
    assert before.keys() == after.keys(), (
        f"blocks added {after.keys() - before.keys()}, gone {before.keys() - after.keys()}"
    )
    changed = [k for k in before if before[k] != after[k]]
    assert not changed, f"the file's data differs after Esc in {changed}"
    assert len(before) > 20, f"only {len(before)} blocks read"
    assert any("cancelled" in line for line in run["reports"]), run["reports"]


def test_ctrl_z_undoes_a_bake_in_one_step_and_ctrl_shift_z_redoes_it(scenario):
    run = scenario("undo", blend=sample("car_crash"))
    assert run["baked"] != run["before"], "the bake changed nothing"
    assert run["undone"] == run["before"], ("one Ctrl+Z", run["before"], run["undone"])
    assert run["redone"] == run["baked"], ("Ctrl+Shift+Z", run["baked"], run["redone"])


def test_the_preview_refills_in_phases_shows_a_bake_when_scrubbed_and_is_not_saved(scenario, tmp_path):
    saved = tmp_path / "saved.blend"
    run = scenario("preview", saved, blend=sample("car_crash"))
    phases = [p for _t, p, _s in run["phases"]]
    assert phases[-1] == "showing" and "sampling" in phases, f"phases: {run['phases']}"
    assert phases.index("sampling") < len(phases) - 1, "it showed before it had sampled"
    assert any("sampling the animation" in (s or "") for *_x, s in run["phases"]), run["phases"]
    assert run["frames_stepped"] == list(range(2, 8)), run["frames_stepped"]
    assert "Ridealong preview" in run["preview_track"], run["preview_track"]
    assert run["bake"] == ["FINISHED"]
    assert run["largest_difference"] < 1e-5, f"the preview showed {run['largest_difference']} off the bake"
    assert run["after_save"]["on"] and run["after_save"]["phase"] == "showing", run["after_save"]
    print("phases after a save:", run["phases_after_save"])
    reopened = run["reopened"]
    assert reopened["action"] == run["authored"] and reopened["influence"] == 1.0, reopened
    assert "Ridealong preview" not in reopened["tracks"] and not reopened["preview_actions"], reopened
    assert not reopened["preview"]["on"], reopened


def test_a_setting_keyed_in_the_panel_refills_the_preview(scenario):
    """Issue 45: with the live preview on, a setting keyed with I over its field at frames 1 and
    20 (the arms' stiffness 0.08, then 0.6) goes in (Blender refused keys while the preview showed:
    "Due to the NLA stack setup"); scrubbing over the key, the preview has swept again and shows
    it: the frames before the key as before, the frames after it changed, each as the bake of the
    keyed setting gives it."""
    run = scenario("key_setting", blend=sample("car_crash"))
    assert run["keyed"] == [[1.0, pytest.approx(0.08)], [20.0, pytest.approx(0.6)]], (run["keyed"], run["typed"])
    assert not [m for m in run["reports"] if "NLA" in m], run["reports"]
    assert "sampling" in run["phases_after_key"], run["phases_after_key"]
    assert run["preview"]["on"] and run["preview"]["phase"] == "showing", run["preview"]
    assert run["before_key"] < 1e-4, f"frames before the key changed by {run['before_key']}"
    assert run["after_key"] > 1e-3, "the preview does not show the keyed setting"
    assert run["bake"] == ["FINISHED"]
    assert run["largest_difference"] < 1e-5, f"the preview showed {run['largest_difference']} off the bake"


def test_a_rigify_rider_baked_onto_its_controls_stays_live(scenario):
    """Issue 44: a Rigify rider baked with the Bake Ride button goes onto its controls (nothing
    muted that the file did not have muted); its chest control turned 20 degrees with R in Pose
    Mode after the bake: the deform chest turns and the head moves with it, and the arms stay on
    the shoulders (each upper arm's head within 2 mm of its place on its shoulder)."""
    import numpy as np

    run = scenario("controls_edit", blend=sample("rigify_driver"))
    assert run["onto"] == "AUTO" and run["muted"] == run["muted_before"], run["muted"][:5]
    assert any(line.startswith("Baked ") for line in run["reports"]), run["reports"]
    before = {k: np.array(v) for k, v in run["before"].items()}
    after = {k: np.array(v) for k, v in run["after"].items()}
    turn = before["DEF-spine.003"][:3, :3].T @ after["DEF-spine.003"][:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1)))
    assert 10 <= angle <= 30, f"the deform chest turned {angle:.1f} degrees"
    moved = np.linalg.norm(after["DEF-spine.006"][:3, 3] - before["DEF-spine.006"][:3, 3])
    assert moved > 0.02, f"the head moved {moved * 100:.1f} cm with the chest"
    assert np.linalg.norm(after["DEF-spine"][:3, 3] - before["DEF-spine"][:3, 3]) < 1e-4, "the pelvis moved"
    for side in "LR":
        shoulder, arm = f"DEF-shoulder.{side}", f"DEF-upper_arm.{side}"
        on = [np.linalg.inv(m[shoulder]) @ m[arm][:, 3] for m in (before, after)]
        assert np.linalg.norm(on[1] - on[0]) <= 2e-3, f"{arm} leaves its shoulder by {np.linalg.norm(on[1] - on[0])}"


def test_playback_with_the_preview_on_costs_at_most_a_tenth(scenario):
    run = scenario("playback_fps", 3, 3, blend=sample("car_crash"), size=(1280, 800))
    on, off = run["fps"]["on"], run["fps"]["off"]
    print(f"playback fps, preview off: {off}, on: {on}")
    assert min(on + off) > 0, run["fps"]
    assert all(s["on"] for s in run["states"][1::2]), "the preview was not on while it played"
    # Rounds alternate off and on, back to back: another process can only slow a round, so the
    # best pair says what the preview costs.
    best = max(b / a for a, b in zip(off, on))
    assert best >= 0.9, f"the preview costs more than a tenth: on {on}, off {off} (best pair {best:.2f})"


def test_disabling_the_extension_turns_the_preview_off_and_enabling_brings_it_back(scenario):
    run = scenario("extension_toggle", blend=sample("car_crash"))
    assert "Ridealong preview" in run["tracks_on"]
    gone = run["disabled"]
    assert gone["classes"] == [] and "Ridealong preview" not in gone["tracks"], gone
    assert gone["influence"] == 1.0, gone
    assert "RIDEALONG_PT_main" in run["enabled_classes"], run["enabled_classes"]
    assert run["baked_after"]["keys"] > 0 and run["baked_after"]["action"] != gone["action"], run["baked_after"]


def test_auto_keying_while_the_preview_plays_keeps_the_key_in_the_authored_action(scenario):
    run = scenario("autokey_while_playing", blend=sample("car_crash"))
    new = sorted(set(run["after"]) - set(run["before"]))
    assert new, f"no key was added to the authored action (keyed at frame {run['keyed_at']}): {run['after']}"
    assert run["active_is_authored"], "the authored action is not the active action after playback"
    assert run["preview"]["on"], run["preview"]
    assert run["note"] and "moved into its authored action" in run["note"], run["note"]
