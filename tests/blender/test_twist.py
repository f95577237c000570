"""Every body bone of every sample's rider keeps its twist through the bake, as Blender plays
it (issue 43): the clavicles within 30 degrees of their authored twist, every other bone within
45, no bone's twist changing by more than 10 degrees from one frame to the next. Before, the
shoulders of 13 of these 14 shots were outside (up to 175 degrees, 141 in one frame: the
demo's driver), and the crash driver's chest yawed 13 degrees in a frame against the wheel."""

import pytest
import twist_table

SHOTS = [pytest.param(*shot, id=shot[0]) for shot in twist_table.sample_shots()]


@pytest.mark.parametrize("label, name, info, one, arm", SHOTS)
def test_every_body_bone_of_the_samples_keeps_its_twist(label, name, info, one, arm):
    import os

    import bpy
    import render_check

    bpy.ops.wm.open_mainfile(filepath=os.path.join(render_check.SAMPLES, info["file"]))
    figures = twist_table.shot_figures(arm, lambda: render_check.bake_sample(name, one))
    assert set(figures) >= {"clavicles", "spine", "limbs"}, f"{label}: bones missing from {figures}"
    bad = twist_table.outside(figures)
    assert not bad, f"{label}: " + "; ".join(bad)
