"""Issue 18 on the shipped bionic-arm scenes: nothing overlaps the arm at reset, and the
sEMG-driven run (configs/semg_bionic_arm.yaml) reaches, closes and is refused without any
contact above its link's limit and without knocking the bottle.

The config used to start with the bottle 57.5 mm inside the forearm: the first physics step
threw it off the table and the wrist then lay on the table at up to 129 N, which no limit
caught then: only the phalanges had limits. The arm's links and the palm are now held to
``arm_force_limit`` (10 N)."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from sparsectl.plugins.robots.bionic_arm import BionicArm, ResetOverlapWarning

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SEMG = CONFIGS / "semg_bionic_arm.yaml"
# the links without a finger's own limit (held to arm_force_limit): they must not touch
# anything at all in these scenes (the palm may rest on a held object, not here)
ARM_LINKS = ("base", "shoulder_link", "upper_arm", "forearm", "wrist_link", "palm")


def _robot_section(path: Path) -> dict[str, Any]:
    doc = yaml.safe_load(path.read_text())
    robot = dict(doc["robot"])
    scene = dict(robot.get("scene", {}))
    if "catalogue" in scene:  # relative to the repository, as `sparsectl run` is started
        scene["catalogue"] = str(CONFIGS.parent / scene["catalogue"])
    robot["scene"] = scene
    return robot


@pytest.mark.parametrize("name", ["semg_bionic_arm", "bionic_arm_grasp", "semg_stereo_bionic_arm"])
def test_the_shipped_bionic_scenes_start_with_nothing_overlapping_and_stay_still(name) -> None:
    """At reset no link is inside a scene body; held at its initial pose for 1 s the arm
    touches nothing and the object does not move (a scene that starts interpenetrating is
    pushed apart by the first step with whatever force that takes)."""
    robot = _robot_section(CONFIGS / f"{name}.yaml")
    label = robot["monitor"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResetOverlapWarning)
        arm = BionicArm(robot).open()
    try:
        assert arm.metrics()["reset_overlaps"] == []
        start = arm.scene.pose(label)[0].copy()
        arm.step(1.0)
        m = arm.metrics()
        assert m["link_contact_peaks_n"] == {}, m["link_contact_peaks_n"]
        assert m["max_contact_force_n"] == 0.0
        assert np.linalg.norm(arm.scene.pose(label)[0] - start) < 1e-3
    finally:
        arm.close()


def test_an_object_inside_the_arm_at_reset_is_reported() -> None:
    """The pose and bottle configs/semg_bionic_arm.yaml had before issue 18: the check names
    the forearm, the bottle and the depth (the check can fail: it is not always empty)."""
    robot = {
        "monitor": "water_bottle",
        "initial_joints": {"shoulder_flex": 0.3, "elbow": 1.2, "wrist_flex": 0.3},
        "scene": {"objects": [{"name": "water_bottle", "position": [-0.20, 0.0]}]},
    }
    with pytest.warns(ResetOverlapWarning, match=r"forearm \d+\.\d mm inside 'water_bottle'"):
        arm = BionicArm(robot).open()
    try:
        overlaps = arm.metrics()["reset_overlaps"]
        assert [(o["link"], o["other"]) for o in overlaps] == [("forearm", "water_bottle")]
        assert overlaps[0]["distance_m"] < -0.01
        assert arm.overlaps() == overlaps  # nothing has moved yet
    finally:
        arm.close()


def test_the_arm_pressing_the_table_counts_above_its_limit() -> None:
    """The old semg scene: the bottle knocked away, the wrist comes to rest on the table with
    far more than 10 N; the arm's links are held to arm_force_limit, so those substeps count
    (they read 0 ms above when only the phalanges had limits)."""
    robot = {
        "monitor": "water_bottle",
        "initial_joints": {"shoulder_flex": 0.3, "elbow": 1.2, "wrist_flex": 0.3},
        "scene": {"objects": [{"name": "water_bottle", "position": [-0.20, 0.0]}]},
    }
    with pytest.warns(ResetOverlapWarning):
        arm = BionicArm(robot).open()
    try:
        arm.step(2.0)
        m = arm.metrics()
    finally:
        arm.close()
    assert m["contact_limit_n"] == 10.0
    arm_peaks = {k: v for k, v in m["link_contact_peaks_n"].items() if k in ARM_LINKS}
    assert max(arm_peaks.values()) > 10.0, m["link_contact_peaks_n"]
    assert m["time_above_limit_ms"] > 0.0


class WatchedArm(BionicArm):
    """The bionic arm that also reports how far its monitored object moved and tilted (the
    grasp monitor only knows how high it rose)."""

    _start: np.ndarray | None = None
    _travel = 0.0
    _tilt = 0.0

    def _after_reset(self) -> None:
        super()._after_reset()
        self._start = self.scene.pose(self.config.monitor)[0].copy()
        self._travel = self._tilt = 0.0

    def step(self, dt: float | None = None) -> None:
        super().step(dt)
        pos, quat = self.scene.pose(self.config.monitor)
        self._travel = max(self._travel, float(np.linalg.norm(pos - self._start)))
        axis = np.asarray(self.sim.getMatrixFromQuaternion(quat)).reshape(3, 3)[:, 2]
        self._tilt = max(self._tilt, math.acos(min(1.0, abs(float(axis[2])))))

    def metrics(self) -> dict[str, Any]:
        return {**super().metrics(), "object_travel_m": self._travel, "object_tilt_rad": self._tilt}


def test_the_semg_run_reaches_closes_and_is_refused_within_every_limit(tmp_path) -> None:
    """configs/semg_bionic_arm.yaml as shipped (the synthetic session, seed 003's decoder) with
    the recording off: the reach ends before the decoder's "power", the close touches the
    bottle with the fingers, the planner refuses the 0.5 kg bottle with what would hold it, and
    in every physics substep each phalanx is within its Table-1 force while no arm link, nor
    the palm, touches anything; the bottle stays standing where it was."""
    from sparsectl import config
    from sparsectl.pipeline import execute
    from sparsectl.plugins.grasp.optim.hybrid import HybridMotionForcePlanner
    from sparsectl.plugins.inputs.semg.plugin import SemgInput
    from sparsectl.testing.doubles import doubles_registry

    reg = doubles_registry(SemgInput, HybridMotionForcePlanner, WatchedArm)
    doc = yaml.safe_load(SEMG.read_text())
    doc["record"] = {"rrd": False}
    doc["loop"]["duration_s"] = 10.0  # the planner is done at 6.6 s (measured)
    run = config.validate(doc, registry=reg)
    result = execute(run, tmp_path / "run", registry=reg)
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert result.exit_code == 0, m.get("error")
    g, robot = m["grasp"], m["robot"]

    phases = [t.split(" ")[1] for t in g["transitions"]]
    assert phases == ["reach->ready", "ready->close", "close->refused", "refused->done"]
    close_at = float(g["transitions"][1].split("s ")[0])
    assert close_at > 5.0  # the decoder's "power" after the protocol's 5 s rest, not earlier
    assert m["input"]["online_window_accuracy"] > 0.9
    assert g["fingers_touching_at_close"] >= 2  # the close reached the bottle
    refused = g["refused"]
    assert refused["status"] != "too_few_contacts"
    assert refused["reason"].startswith("grasp refused")
    assert "would hold it" in refused["reason"]
    assert not robot["grasp"]["success"] and robot["grasp"]["max_lift_m"] < 0.01

    assert robot["reset_overlaps"] == []
    limits, peaks = robot["link_contact_limits_n"], robot["link_contact_peaks_n"]
    assert peaks, "the fingers touched the bottle"
    assert not set(peaks) & set(ARM_LINKS), peaks
    assert all(f <= limits[k] for k, f in peaks.items()), (peaks, limits)
    assert robot["substeps_above_limit"] == 0 and robot["time_above_limit_ms"] == 0.0

    assert robot["object_travel_m"] < 0.01, robot["object_travel_m"]
    assert robot["object_tilt_rad"] < 0.1, robot["object_tilt_rad"]
