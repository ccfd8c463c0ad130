"""The conformance kit passes good plugins and names what is wrong with bad ones."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Literal

import pytest
from pydantic import Field

from sparsectl import InputDevice, PluginConfig
from sparsectl.testing import check_plugin, parametrize_with_checks, yield_checks
from sparsectl.testing.doubles import DOUBLES
from sparsectl.types import CursorEvent


@parametrize_with_checks(list(DOUBLES))
def test_the_doubles_conform(plugin, check):
    check(plugin)


def test_ids_are_readable(request):
    names = [c.__name__ for c in yield_checks(DOUBLES[0])]
    assert names[0] == "check_name_declared_once" and "check_input_declares_events" in names


def failures(cls, **kw) -> str:
    with pytest.raises(AssertionError) as info:
        check_plugin(cls, **kw)
    return str(info.value)


class Good(InputDevice):
    produces = (CursorEvent,)

    class Config(PluginConfig):
        type: Literal["kit-good"] = "kit-good"
        gain: float = Field(1.0, gt=0, description="Gain.")

    def poll(self, t):
        return []


class Undocumented(Good):
    class Config(PluginConfig):
        type: Literal["kit-undocumented"] = "kit-undocumented"
        gain: float = 1.0


class OpensInInit(Good):
    class Config(PluginConfig):
        type: Literal["kit-opens"] = "kit-opens"
        path: str = Field("/dev/null", description="Where to read.")

    def __init__(self, config=None, **context):
        super().__init__(config, **context)
        self.fh = open(self.config.path, "rb")  # noqa: SIM115 - the defect under test

    def close(self):
        self.fh.close()


class CloseNeedsOpen(Good):
    class Config(PluginConfig):
        type: Literal["kit-close"] = "kit-close"

    def open(self):
        super().open()
        self.resource = []
        return self

    def close(self):
        self.resource.clear()  # AttributeError without open()


class NameTwice(Good):
    class Config(PluginConfig):
        type: Literal["kit-twice"] = "kit-twice"

    def describe(self):
        return "kit-twice" + " device"


class NoEvents(InputDevice):
    class Config(PluginConfig):
        type: Literal["kit-silent"] = "kit-silent"

    def poll(self, t):
        return []


class Unseeded(Good):
    """Draws from numpy's global generator instead of self.rng."""

    class Config(PluginConfig):
        type: Literal["kit-unseeded"] = "kit-unseeded"

    def poll(self, t):
        import numpy as np

        return [CursorEvent(t=t, z=np.random.random(2))]  # noqa: NPY002 - the defect under test


class WallClock(Good):
    """Puts the wall clock into its output."""

    class Config(PluginConfig):
        type: Literal["kit-wall-clock"] = "kit-wall-clock"

    def poll(self, t):
        import time

        return [CursorEvent(t=t, z=[time.perf_counter(), 0.0])]


def test_a_good_plugin_passes():
    check_plugin(Good)


@pytest.mark.parametrize(
    "cls, check, alone",
    [
        (Undocumented, "check_fields_described", True),
        (OpensInInit, "check_init_does_no_io", True),
        (CloseNeedsOpen, "check_close_twice", False),  # every check that builds also closes
        (NameTwice, "check_name_declared_once", True),
        (NoEvents, "check_input_declares_events", True),
        (Unseeded, "check_input_same_seed_same_events", True),
        (WallClock, "check_input_same_seed_same_events", True),
    ],
)
def test_each_defect_is_named(cls, check, alone):
    report = failures(cls)
    assert f"{check}:" in report
    if alone:
        assert report.count("check_") == 1, report  # only that one check fails


def test_the_determinism_message_says_what_to_fix():
    report = failures(Unseeded)
    assert "kit-unseeded: polled events differ between two runs with one seed" in report
    assert "Draw every random number from self.rng" in report


def test_an_embedder_with_unseeded_randomness_in_its_fit_is_caught():
    import numpy as np

    from sparsectl.testing.doubles import PCA2D

    class Jittery(PCA2D):
        """Breaks ties with numpy's global generator (as ARPACK without v0 does)."""

        class Config(PCA2D.Config):
            type: Literal["kit-jittery"] = "kit-jittery"

        def fit(self, X, times=None, graph=None):
            super().fit(X, times, graph)
            jitter = 1e-12 * np.random.standard_normal(self.embedding_.shape)  # noqa: NPY002
            self.embedding_ = self.embedding_ + jitter
            return self

    report = failures(Jittery)
    assert "check_embedder_same_seed_same_fit: kit-jittery: fitted embeddings differ" in report


def test_a_planner_that_reads_the_wall_clock_is_caught():
    import time

    from sparsectl.testing.doubles import CursorToJoints
    from sparsectl.types import RobotCommand

    class Hurried(CursorToJoints):
        """Scales its targets by how long the step took (the wall clock in the output)."""

        class Config(CursorToJoints.Config):
            type: Literal["kit-hurried"] = "kit-hurried"

        def step(self, tick):
            cmd = super().step(tick)
            if cmd is None:
                return None
            return RobotCommand(joint_targets=cmd.joint_targets * (1 + 1e-9 * time.perf_counter()))

    report = failures(Hurried)
    assert "check_planner_same_seed_same_commands: kit-hurried: planned commands differ" in report


def test_heavy_import_at_module_level_is_caught(tmp_path: Path, monkeypatch):
    module = tmp_path / "kit_heavy_plugin.py"
    module.write_text(
        "import rerun\n"
        "from typing import Literal\n"
        "from sparsectl import InputDevice, PluginConfig\n"
        "from sparsectl.types import CursorEvent\n"
        "class Heavy(InputDevice):\n"
        "    produces = (CursorEvent,)\n"
        "    class Config(PluginConfig):\n"
        "        type: Literal['kit-heavy'] = 'kit-heavy'\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import kit_heavy_plugin  # type: ignore[import-not-found]

    report = failures(kit_heavy_plugin.Heavy)
    assert "check_light_import: importing kit_heavy_plugin imports rerun" in report


def test_a_config_that_accepts_unknown_keys_is_caught():
    from pydantic import ConfigDict

    class Loose(Good):
        class Config(PluginConfig):
            model_config = ConfigDict(extra="allow")
            type: Literal["kit-loose"] = "kit-loose"

    assert "check_config_rejects_unknown_keys" in failures(Loose)


def test_expected_failures_are_declared_with_a_reason():
    check_plugin(Undocumented, expected_failed_checks={"check_fields_described": "legacy"})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_plugin(Good, expected_failed_checks={"check_fields_described": "legacy"})
    assert any("passed but is declared as expected to fail" in str(w.message) for w in caught)


def test_cases_with_a_config():
    class NeedsPath(Good):
        class Config(PluginConfig):
            type: Literal["kit-needs-path"] = "kit-needs-path"
            path: str = Field(description="A file.")

    assert "check_default_builds" in failures(NeedsPath)
    check_plugin((NeedsPath, {"path": "x.txt"}))


class WrongEvents(Good):
    """Declares CursorEvent, emits DecisionEvent (the planner would never see a cursor)."""

    class Config(PluginConfig):
        type: Literal["kit-wrong-events"] = "kit-wrong-events"

    def poll(self, t):
        from sparsectl.types import DecisionEvent

        return [DecisionEvent(t=t, label="open")]


class Crashes(Good):
    class Config(PluginConfig):
        type: Literal["kit-crashes"] = "kit-crashes"

    def poll(self, t):
        return {}["missing key"]


def test_an_input_that_emits_an_undeclared_event_type_is_caught():
    report = failures(WrongEvents)
    assert (
        "check_input_same_seed_same_events: kit-wrong-events: poll(0) emitted a DecisionEvent, "
        "which it does not declare (produces = CursorEvent)"
    ) in report


def test_an_exception_inside_the_plugin_names_the_plugin_and_the_call():
    report = failures(Crashes)
    assert "kit-crashes: poll(0) raised KeyError: 'missing key'" in report


def _planner(step):
    from sparsectl.testing.doubles import CursorToJoints

    class Planted(CursorToJoints):
        class Config(CursorToJoints.Config):
            type: Literal["kit-planted"] = "kit-planted"  # type: ignore[assignment]

    Planted.step = step  # type: ignore[method-assign]
    return Planted


def test_a_planner_returning_an_array_is_caught_naming_the_planner():
    import numpy as np

    report = failures(_planner(lambda self, tick: np.zeros(2)))
    assert (
        "kit-planted: step() at tick 0 returned a ndarray; return a sparsectl.types.RobotCommand"
    ) in report


def test_a_planner_commanding_beyond_the_robots_limits_is_caught():
    import numpy as np

    from sparsectl.types import RobotCommand

    report = failures(_planner(lambda self, tick: RobotCommand(joint_targets=np.full(3, 9.0))))
    assert "kit-planted: step() at tick 0 sent j0 = 9, outside the robot's limits" in report


def test_a_robot_whose_state_has_the_wrong_shape_is_caught():
    from sparsectl.testing.doubles import PointRobot
    from sparsectl.types import RobotState

    class Short(PointRobot):
        class Config(PointRobot.Config):
            type: Literal["kit-short"] = "kit-short"  # type: ignore[assignment]

        def state(self):
            st = super().state()
            return RobotState(t=st.t, q=st.q[:-1], qd=st.qd)

    report = failures(Short)
    assert "check_robot_same_seed_same_motion: kit-short: state().q has shape (2,)" in report


def test_run_config_runs_a_plugin_under_test_beside_the_installed_ones(tmp_path: Path):
    import numpy as np

    from sparsectl.testing import run_config
    from sparsectl.testing.doubles import CursorToJoints
    from sparsectl.types import RobotCommand

    class HalfClose(CursorToJoints):
        """Commands every joint of the robot half way to its upper limit."""

        class Config(CursorToJoints.Config):
            type: Literal["kit-half-close"] = "kit-half-close"  # type: ignore[assignment]

        def step(self, tick):
            lim = self.context["robot"].joint_limits
            return RobotCommand(joint_targets=lim[:, 0] + 0.5 * (lim[:, 1] - lim[:, 0]))

    doc = {
        "loop": {"rate_hz": 30, "duration_s": 0.5},
        "input": {"type": "sweep-cursor"},
        "robot": {"type": "dlr-hit-hand"},  # an installed plugin
        "grasp": {"type": "kit-half-close"},
        "record": {"rrd": False},
    }
    result = run_config(doc, HalfClose, run_dir=tmp_path / "run")
    assert result.status == "ok", result.metrics.get("error")
    assert result.metrics["robot"]["dof"] == 13 and result.metrics["ticks"] == 15
    assert (tmp_path / "run" / "metrics.json").exists()
    assert np.isfinite(result.metrics["robot"]["sim_time_s"])
