"""Scene objects resting on another face (``stand``): extents, resting height, bad input."""

from __future__ import annotations

import pytest

from sparsectl.plugins.robots.bullet.scene import SceneObject, load_catalogue
from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand


@pytest.mark.parametrize(
    ("stand", "size"),
    [("flat", (0.04, 0.02, 0.01)), ("side", (0.04, 0.01, 0.02)), ("end", (0.01, 0.02, 0.04))],
)
def test_a_box_rests_on_the_face_its_stand_names(stand, size):
    spec = SceneObject(name="eraser", stand=stand).resting(load_catalogue()["eraser"])
    assert spec.size == pytest.approx(size)
    with DlrHitHand(
        {"scene": {"objects": [{"name": "eraser", "position": (0.3, 0.1), "stand": stand}]}}
    ) as hand:
        hand.step(0.5)  # let it settle: it was created resting, so it must not move
        pos, _ = hand.scene.pose("eraser")
        assert pos[2] == pytest.approx(hand.scene.surface_z + size[2] / 2, abs=5e-4)
        assert hand.scene.specs["eraser"].size == pytest.approx(size)


def test_stand_is_for_boxes_only():
    bottle = load_catalogue()["water_bottle"]
    with pytest.raises(ValueError, match="stand 'side' is for boxes, not a cylinder"):
        SceneObject(name="water_bottle", stand="side").resting(bottle)
    with pytest.raises(ValueError):
        SceneObject(name="eraser", stand="upright")
