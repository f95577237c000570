"""Render checks of the baked samples against the reference images (Workbench)."""

import os

import pytest

bpy = pytest.importorskip("bpy")
oiio = pytest.importorskip("OpenImageIO")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import render_check  # noqa: E402

with open(os.path.join(render_check.REFERENCES, "blender_version.txt")) as _fh:
    REFERENCE_VERSION = _fh.read().strip()

pytestmark = pytest.mark.skipif(
    bpy.app.version_string != REFERENCE_VERSION,
    reason=f"the references are Blender {REFERENCE_VERSION} renders, this is {bpy.app.version_string}",
)


def test_every_sample_matches_its_references(tmp_path):
    results = render_check.run(out_dir=str(tmp_path), log=lambda *_: None)
    assert len(results) == sum(len(i["check_frames"]) for i in render_check.load_manifest().values())
    failed = {k: v for k, v in results.items() if v[0]}
    assert not failed, f"render checks failed: {failed}"


def test_a_visible_change_of_motion_fails_the_check(tmp_path):
    before = sorted(os.listdir(render_check.REFERENCES))
    results = render_check.run(
        only=["car_crash"],
        sets=["stiffness_spine=0.01", "stiffness_neck_head=0.01"],
        out_dir=str(tmp_path),
        log=lambda *_: None,
    )
    failed = [k for k, v in results.items() if v[0]]
    assert failed, "a floppier driver in a crash must not pass the render check"
    assert any(os.path.exists(tmp_path / (k[:-4] + "_diff.png")) for k in failed), "a failure writes a diff image"
    assert sorted(os.listdir(render_check.REFERENCES)) == before, "no reference may be regenerated"
