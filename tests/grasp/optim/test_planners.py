"""The planners in real runs (pipeline + the point-robot double) and with a robot's kinematics."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any, ClassVar, Literal

import numpy as np
import pytest
from pydantic import Field

from sparsectl import config
from sparsectl.pipeline import execute
from sparsectl.plugin import InputDevice, PluginConfig, Tick
from sparsectl.plugins.grasp.optim.hybrid import HybridMotionForcePlanner
from sparsectl.plugins.grasp.optim.kinematics import bionic_arm_fk, bionic_arm_jacobian
from sparsectl.plugins.grasp.optim.motion_planner import MotionQPPlanner
from sparsectl.testing import recorded_rows
from sparsectl.testing.doubles import doubles_registry
from sparsectl.types import DecisionEvent, Event, RobotState


class ScriptedDecisions(InputDevice[Any]):
    """Emits one DecisionEvent per (time, label) of its script (a stand-in for the sEMG input)."""

    produces: ClassVar[tuple[type[Event], ...]] = (DecisionEvent,)

    class Config(PluginConfig):
        type: Literal["scripted-decisions"] = "scripted-decisions"
        script: list[tuple[float, str]] = Field(
            default_factory=list, description="(time s, label) pairs."
        )

    def open(self) -> ScriptedDecisions:
        super().open()
        self._sent = 0
        return self

    def poll(self, t: float) -> Sequence[Event]:
        out = []
        while self._sent < len(self.config.script) and self.config.script[self._sent][0] <= t:
            out.append(DecisionEvent(t=t, label=self.config.script[self._sent][1]))
            self._sent += 1
        return out


REG = doubles_registry(MotionQPPlanner, HybridMotionForcePlanner, ScriptedDecisions)


def _run(tmp_path, cfg: dict) -> dict:
    run = config.validate(cfg, registry=REG)
    result = execute(run, tmp_path / "run", registry=REG)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert result.exit_code == 0, metrics.get("error")
    return metrics


def test_motion_qp_planner_reaches_a_target_from_a_singular_start(tmp_path):
    # the point robot starts at q = 0: the arm is stretched out, its Jacobian singular
    target = [0.40, 0.15, 0.30]
    m = _run(
        tmp_path,
        {
            "seed": 1,
            "loop": {"rate_hz": 50, "duration_s": 5.0},
            "input": {"type": "scripted-decisions"},
            "robot": {"type": "point-robot", "n_joints": 4, "limit": 1.6, "tau": 0.02},
            "grasp": {"type": "motion-qp", "target": target, "kinematics": "built-in"},
            "record": {"rrd": False},
        },
    )
    g = m["grasp"]
    assert g["final_ee_error_m"] < 0.005
    assert g["motion_qp_status"].get("degraded", 0) >= 1  # the singular first step
    assert g["motion_qp_status"]["optimal"] > 200
    q = np.array(m["robot"]["final_q"])
    np.testing.assert_allclose(bionic_arm_fk(q), target, atol=0.005)


def test_hybrid_planner_reaches_waits_for_the_decision_grasps_lifts_and_holds(tmp_path):
    m = _run(
        tmp_path,
        {
            "seed": 2,
            "loop": {"rate_hz": 50, "duration_s": 12.0},
            "input": {"type": "scripted-decisions", "script": [[0.5, "open"], [3.0, "power"]]},
            "robot": {"type": "point-robot", "n_joints": 7, "limit": 1.6, "tau": 0.02},
            "grasp": {
                "type": "hybrid-motion-force",
                "kinematics": "built-in",
                "target": [0.40, 0.15, 0.30],
                "hold_time": 2.0,
                "close_timeout": 1.0,
            },
            "record": {"rrd": True},
        },
    )
    g = m["grasp"]
    phases = [t.split(" ")[1] for t in g["transitions"]]
    assert phases == ["reach->ready", "ready->close", "close->lift", "lift->hold", "hold->done"]
    t_close = float(g["transitions"][1].split("s")[0])
    assert 3.0 <= t_close <= 3.05  # closed on the 'power' decision, not on 'open' before it
    assert m["ended_by"] == "grasp done"
    assert g["held_s"] >= 2.0
    assert g["force_status"] == "optimal"
    assert g["force_contacts_from"] == "seed grasp model"
    f = np.array(g["contact_forces_N"])
    assert f.shape == (3, 3) and np.all(f[:, 2] > 0)
    q = np.array(m["robot"]["final_q"])
    assert np.all(np.abs(q) <= 1.6 + 1e-9)
    rows = recorded_rows(tmp_path / "run" / "recording.rrd")
    # contact forces as arrows, friction cones, end effector against its target, QP times
    for path in (
        "/grasp/force/contacts",
        "/grasp/force/cones",
        "/grasp/force/contact0/normal",
        "/grasp/ee/actual",
        "/grasp/ee/target",
        "/grasp/ee/z_target",
        "/grasp/motion_qp/solve_time_us",
        "/grasp/log",
    ):
        assert rows.get(path, 0) >= 1, (path, sorted(rows))
    assert rows["/grasp/ee/actual"] > 100


class KinematicArm:
    """A robot with the PyBullet robots' kinematics API, base moved and turned in the world."""

    hand_link = "palm"

    def __init__(self) -> None:
        c, s = np.cos(0.7), np.sin(0.7)
        self.rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        self.pos = np.array([0.2, -0.1, 0.75])

    joint_names = ("a1", "a2", "a3", "a4", "f1", "f2")

    @property
    def joint_limits(self) -> np.ndarray:
        return np.tile([-1.6, 1.6], (6, 1))

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.pos, self.rot

    def forward_kinematics(self, link: str, q: np.ndarray) -> np.ndarray:
        assert link == "palm"
        T = np.eye(4)
        T[:3, 3] = bionic_arm_fk(q[:4])
        return T

    def jacobian(self, link: str, q: np.ndarray) -> np.ndarray:
        J = np.zeros((6, 6))
        J[:3, :4] = bionic_arm_jacobian(q[:4])
        return J


def test_planner_uses_the_robots_kinematics_in_the_world_frame():
    robot = KinematicArm()
    planner = MotionQPPlanner({"target": [0.55, 0.25, 1.05]}, robot=robot).open()
    q = np.array([0.3, 0.3, 0.3, 0.0, 0.2, 0.4])
    for k in range(200):
        cmd = planner.step(Tick(k, k * 0.02, 0.02, state=RobotState(t=k * 0.02, q=q, qd=0 * q)))
        assert cmd is not None and cmd.joint_targets is not None
        q = cmd.joint_targets  # a perfect position servo
    world = robot.rot @ bionic_arm_fk(q[:4]) + robot.pos
    np.testing.assert_allclose(world, [0.55, 0.25, 1.05], atol=1e-3)
    np.testing.assert_allclose(q[4:], [0.2, 0.4])  # the hand joints were left alone
    planner.close()


def test_a_robot_without_kinematics_is_refused_at_validation_unless_asked():
    from sparsectl.config import ConfigError

    base = {
        "input": {"type": "scripted-decisions"},
        "robot": {"type": "point-robot", "n_joints": 4},
        "grasp": {"type": "motion-qp", "target": [0.4, 0.1, 0.3]},
    }
    with pytest.raises(ConfigError) as info:
        config.validate(base, source="c.yaml", registry=REG)
    (problem,) = info.value.problems
    assert problem.path == "robot.type" and problem.file == "c.yaml"
    assert "grasp 'motion-qp' needs a robot with kinematics (base_pose, forward_kinematics, " in (
        problem.message
    )
    assert "robot 'point-robot' lacks base_pose, forward_kinematics, jacobian" in problem.message
    base["grasp"]["kinematics"] = "built-in"  # the fallback, asked for
    config.validate(base, source="c.yaml", registry=REG)


@pytest.mark.parametrize(
    "cfg, message",
    [
        ({"drift_gain": -1}, "greater than or equal to 0"),
        ({"link_lengths": [0.2, 0.0, 0.1]}, "link lengths must be > 0"),
        ({"solver": "gurobi"}, "clarabel"),
        ({"max_joint_speed": 0}, "greater than 0"),
    ],
)
def test_bad_planner_config_is_rejected(cfg, message):
    with pytest.raises(ValueError, match=message):
        MotionQPPlanner.Config.model_validate({"type": "motion-qp", **cfg})


def test_non_finite_state_never_gives_a_bad_command():
    planner = MotionQPPlanner({"target": [0.4, 0.1, 0.3]}, robot=KinematicArm()).open()
    q = np.array([0.3, np.nan, 0.3, 0.0, 0.2, 0.4])
    cmd = planner.step(Tick(0, 0.0, 0.02, state=RobotState(t=0.0, q=q, qd=0 * q)))
    assert cmd is None  # no command rather than one with NaN in it: the robot keeps its last
    assert planner.metrics()["motion_qp_status"] == {"hold": 1}
    # a kinematic double without the proximity capability: no clearance governor
    hybrid = HybridMotionForcePlanner(
        {"target": [0.4, 0.1, 0.3], "clearance": "off"}, robot=KinematicArm()
    ).open()
    assert hybrid.step(Tick(0, 0.0, 0.02, state=RobotState(t=0.0, q=q, qd=0 * q))) is None
    planner.close()
    hybrid.close()


def test_unknown_arm_joint_is_reported_at_open():
    with pytest.raises(ValueError, match="arm_joints \\['nope'\\] are not joints"):
        MotionQPPlanner({"arm_joints": ["a1", "nope", "a3", "a4"]}, robot=KinematicArm()).open()


def test_the_bionic_arm_config_validates():
    from pathlib import Path

    path = Path(__file__).resolve().parents[3] / "configs" / "bionic_arm_grasp.yaml"
    run = config.load(path)
    slots = run.slots()
    assert slots["grasp"].type == "hybrid-motion-force"
    assert slots["robot"].type == "bionic-arm" and slots["input"].type == "semg"
    assert run.loop.rate_hz == 20  # the seed's 50 ms period


class ContactRobot(KinematicArm):
    """KinematicArm plus measured contacts with an object 'cup' (the PyBullet robots' API)."""

    def __init__(self, rng: np.random.Generator) -> None:
        super().__init__()
        yaw = 0.5
        c, s = np.cos(yaw), np.sin(yaw)
        self.obj_rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        self.obj_pos = np.array([0.3, 0.1, 0.9])
        self.torque_limits = np.array([2.0, 2.0, 2.0, 2.0, 0.5, 0.5])
        # two fingers pinch the cup along its local y, a third pushes from below-ish
        local_pts = np.array([[0.0, -0.03, 0.01], [0.01, 0.03, 0.01], [0.0, 0.0, -0.05]])
        local_in = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
        self.links = ["f1_tip", "f2_tip", "palm"]
        self.world_pts = local_pts @ self.obj_rot.T + self.obj_pos
        self.world_in = local_in @ self.obj_rot.T
        self.Jb = {name: rng.normal(size=(6, 6)) * 0.05 for name in self.links}
        robot = self

        class Scene:
            def pose(self, label: str) -> tuple[np.ndarray, np.ndarray]:
                assert label == "cup"
                from sparsectl.geometry import matrix_to_quat

                return robot.obj_pos, matrix_to_quat(robot.obj_rot)

        self.scene = Scene()

    def contacts(self) -> list[dict]:
        return [
            {"link": ln, "other": "cup", "position": p, "normal": -n, "force": 1.0}
            for ln, p, n in zip(self.links, self.world_pts, self.world_in, strict=True)
        ] + [{"link": "palm", "other": "table", "position": np.zeros(3), "normal": np.eye(3)[2]}]

    def link_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(3), np.eye(3)

    def jacobian(self, link: str, q: np.ndarray, point: np.ndarray | None = None) -> np.ndarray:
        if link == "palm" and point is None:
            return super().jacobian(link, q)
        return self.Jb[link]


def test_forces_come_from_the_robots_measured_contacts(rng):
    robot = ContactRobot(rng)
    planner = HybridMotionForcePlanner(
        {"object_name": "cup", "mass": 0.1, "clearance": "off"}, robot=robot
    ).open()
    q = np.array([0.3, 0.3, 0.3, 0.0, 0.2, 0.4])
    prob, down = planner._measured_grasp(q)
    assert prob.l == 3  # the table contact is not the object's
    pts = (robot.world_pts - robot.obj_pos) @ robot.obj_rot
    nrm = robot.world_in @ robot.obj_rot
    np.testing.assert_allclose(prob.points, pts, atol=1e-12)
    np.testing.assert_allclose(down, robot.obj_rot.T @ [0, 0, -1.0], atol=1e-12)
    # frame-invariant comparisons (a tangent basis is a convention; what it spans is not):
    # the normals, each contact's wrench map G_i R_i^T in object coordinates, and the hand
    # Jacobian of the contact points R_i J_i = R_obj^T R_base Jb[:3, hand]
    R = prob.frames
    np.testing.assert_allclose(R[:, :, 2], nrm, atol=1e-12)
    for i, link in enumerate(robot.links):
        blk = slice(3 * i, 3 * i + 3)
        px = np.cross(pts[i], np.eye(3)).T  # [p_i]_x: px @ f == p_i x f
        np.testing.assert_allclose(prob.G[:, blk] @ R[i].T, np.vstack([np.eye(3), px]), atol=1e-12)
        expect = robot.obj_rot.T @ robot.rot @ robot.Jb[link][:3, 4:6]
        np.testing.assert_allclose(R[i] @ prob.J[blk], expect, atol=1e-12)
    np.testing.assert_allclose(prob.tau_hi, [0.5, 0.5])
    targets = planner._hold_targets(q)
    res = planner._forces
    assert res.status == "optimal" and planner._contact_source == "robot contacts"
    assert np.all(np.abs(res.torques) <= 0.5 + 1e-7)
    np.testing.assert_allclose(targets, q[4:] + res.torques / 2.0, atol=1e-12)
    planner.close()


def test_motion_qp_planner_follows_perception(tmp_path):
    # fixed-object reports at 10 Hz; the planner keeps the last estimate between reports
    m = _run(
        tmp_path,
        {
            "seed": 3,
            "loop": {"rate_hz": 50, "duration_s": 5.0},
            "input": {"type": "scripted-decisions"},
            "robot": {"type": "point-robot", "n_joints": 4, "limit": 1.6, "tau": 0.02},
            "perception": {"type": "fixed-object", "position": [0.35, -0.2, 0.30]},
            "grasp": {
                "type": "motion-qp",
                "kinematics": "built-in",
                "object_name": "object",
                "perceived_offset": [0.0, 0.0, 0.05],
            },
            "record": {"rrd": False},
        },
    )
    q = np.array(m["robot"]["final_q"])
    np.testing.assert_allclose(bionic_arm_fk(q), [0.35, -0.2, 0.35], atol=0.005)
