"""How the motion-QP planners are laid out and wired: the modules, the capabilities a config
declares, and the run state that open() sets up."""

from __future__ import annotations

import importlib.metadata as md
from typing import Any, Literal

import numpy as np
import pytest

from sparsectl import config
from sparsectl.config import ConfigError
from sparsectl.plugin import PluginConfig, Robot, Tick
from sparsectl.plugins.grasp.optim import hybrid, motion_planner, planners
from sparsectl.plugins.grasp.optim.hybrid import HybridMotionForcePlanner
from sparsectl.plugins.grasp.optim.motion_planner import MotionQPPlanner
from sparsectl.testing.doubles import doubles_registry
from sparsectl.types import RobotCommand, RobotState

from .test_planners import KinematicArm, ScriptedDecisions


class KinematicOnlyArm(Robot[Any]):
    """A registered robot with kinematics of its own but no contact sensing or scene."""

    class Config(PluginConfig):
        type: Literal["kinematic-only-arm"] = "kinematic-only-arm"

    hand_link = "palm"

    @property
    def joint_names(self) -> tuple[str, ...]:
        return ("a1", "a2", "a3", "a4", "f1", "f2")

    @property
    def joint_limits(self) -> np.ndarray:
        return np.tile([-1.6, 1.6], (6, 1))

    def reset(self, seed: int | None = None) -> None:
        self.q = np.zeros(6)

    def apply(self, command: RobotCommand) -> None:
        pass

    def step(self, dt: float) -> None:
        pass

    def state(self) -> RobotState:
        return RobotState(t=0.0, q=self.q.copy(), qd=np.zeros(6))

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(3), np.eye(3)

    # the same 4-joint arm model as test_planners' KinematicArm
    forward_kinematics = KinematicArm.forward_kinematics
    jacobian = KinematicArm.jacobian


REG = doubles_registry(HybridMotionForcePlanner, ScriptedDecisions, KinematicOnlyArm)


def test_the_old_planners_module_serves_its_names_with_a_warning_and_entry_points_load_the_new():
    for name, home in [
        ("MotionQPPlanner", motion_planner),
        ("HybridMotionForcePlanner", hybrid),
        ("friction_cone_strips", hybrid),
    ]:
        with pytest.warns(DeprecationWarning, match=f"planners.{name} is now {home.__name__}"):
            assert getattr(planners, name) is getattr(home, name)
    loaded = {ep.name: ep.load() for ep in md.entry_points(group="sparsectl.grasp")}
    assert loaded["motion-qp"] is MotionQPPlanner
    assert loaded["hybrid-motion-force"] is HybridMotionForcePlanner


@pytest.mark.parametrize(
    "fields, needs",
    [
        # the reach governed by the robot's clearance (the default)
        ({}, ("kinematics", "proximity")),
        ({"object_name": "cup"}, ("kinematics", "contacts", "scene", "proximity")),
        ({"clearance": "off"}, ("kinematics",)),
        ({"kinematics": "built-in"}, ()),
        # the built-in models throughout: the seed's grasp model, not the robot's contacts
        ({"kinematics": "built-in", "object_name": "cup"}, ()),
    ],
)
def test_the_config_declares_what_it_needs_of_the_robot(fields, needs):
    cfg = HybridMotionForcePlanner.Config.model_validate({"type": "hybrid-motion-force", **fields})
    assert HybridMotionForcePlanner.robot_capabilities(cfg) == needs
    assert MotionQPPlanner.robot_capabilities(cfg) == needs[:1]


def test_a_governed_reach_needs_a_robot_that_knows_its_clearance():
    with pytest.raises(ValueError, match="clearance: robot needs a robot with the 'proximity'"):
        HybridMotionForcePlanner({"target": [0.55, 0.25, 1.05]}, robot=KinematicArm()).open()


def test_a_named_object_needs_a_robot_that_senses_its_contacts():
    doc = {
        "input": {"type": "scripted-decisions"},
        "robot": {"type": "kinematic-only-arm"},
        "grasp": {"type": "hybrid-motion-force", "object_name": "cup"},
    }
    with pytest.raises(ConfigError) as info:
        config.validate(doc, source="c.yaml", registry=REG)
    messages = sorted(p.message for p in info.value.problems)
    assert len(messages) == 3
    assert "needs a robot with contacts (contact_forces, contacts)" in messages[0]
    assert "needs a robot with proximity" in messages[1]  # the governed reach's
    assert "needs a robot with scene (scene)" in messages[2]
    del doc["grasp"]["object_name"]  # no object to sense: the seed's grasp model
    doc["grasp"]["clearance"] = "off"  # and no clearance to govern the reach by
    config.validate(doc, source="c.yaml", registry=REG)


def _drive(planner: Any, ticks: int) -> list[np.ndarray]:
    """Step with a perfect position servo; the commanded joint targets."""
    q = np.array([0.3, 0.3, 0.3, 0.0, 0.2, 0.4])
    out = []
    for k in range(ticks):
        state = RobotState(t=k * 0.05, q=q, qd=0 * q)
        cmd = planner.step(Tick(k, k * 0.05, 0.05, state=state))
        if cmd is None:
            break
        q = cmd.joint_targets
        out.append(q.copy())
    return out


def test_open_again_starts_a_fresh_run():
    cfg = {
        "target": [0.55, 0.25, 1.05],
        "auto_grasp": True,
        "close_timeout": 0.2,
        "clearance": "off",
    }
    fresh = _drive(HybridMotionForcePlanner(cfg, robot=KinematicArm()).open(), 60)
    planner = HybridMotionForcePlanner(cfg, robot=KinematicArm()).open()
    _drive(planner, 60)
    assert planner.phase in ("lift", "hold") and planner.metrics()["transitions"]
    planner.open()
    assert planner.phase == "reach" and planner.metrics()["transitions"] == []
    assert planner.metrics()["motion_qp_status"] == {}
    again = _drive(planner, 60)
    np.testing.assert_array_equal(np.array(again), np.array(fresh))


def test_before_open_there_is_nothing_to_report_and_step_sets_the_run_up():
    planner = HybridMotionForcePlanner(
        {"target": [0.55, 0.25, 1.05], "clearance": "off"}, robot=KinematicArm()
    )
    assert planner.metrics() == {} and planner.summary() is None and not planner.done()
    assert len(_drive(planner, 3)) == 3
    assert sum(planner.metrics()["motion_qp_status"].values()) == 3
    mqp = MotionQPPlanner({"target": [0.55, 0.25, 1.05]}, robot=KinematicArm())
    assert mqp.metrics() == {} and mqp.summary() is None
    assert len(_drive(mqp, 3)) == 3
