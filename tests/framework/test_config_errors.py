"""Every kind of bad config is one line naming file, line and field, with exit code 2."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Literal

import pytest
from pydantic import BaseModel, ConfigDict, Field, model_validator

from sparsectl import PluginConfig, config
from sparsectl.cli import main
from sparsectl.testing.doubles import CursorToJoints

GOOD = "name: t\nloop:\n  rate_hz: 50\n  duration_s: 0.2\n"


def validate(path: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, list[str]]:
    code = main(["validate", str(path), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


CASES = {
    "unknown type": (
        GOOD + "input:\n  type: moose\n",
        r":6 input\.type: 'moose' is not a known input "
        r"\(known: [^)]*\bsweep-cursor\b[^)]*\bwaver\b[^)]*\)",
    ),
    "misspelled key": (
        GOOD + "input:\n  type: sweep-cursor\n  radus: 0.3\n",
        r":7 input\.radus: .*(radius)",
    ),
    "wrong type": (
        GOOD + "input:\n  type: sweep-cursor\n  radius: big\n",
        r":7 input\.radius: .*number",
    ),
    "out of range": (
        GOOD + "robot:\n  type: point-robot\n  n_joints: 0\n",
        r":7 robot\.n_joints: .*greater than or equal to 1",
    ),
    "top-level typo": (
        GOOD + "seeds: 3\n",
        r":5 seeds: .*(seed)",
    ),
    "loop wrong type": (
        "name: t\nloop:\n  rate_hz: fast\n",
        r":3 loop\.rate_hz: .*number",
    ),
    "incompatible input and planner": (
        GOOD
        + "robot:\n  type: point-robot\ninput:\n  type: waver\ngrasp:\n  type: cursor-to-joints\n",
        r":8 input\.type: input 'waver' produces GestureEvent but grasp 'cursor-to-joints' "
        r"consumes CursorEvent",
    ),
    "planner without its robot": (
        GOOD + "input:\n  type: sweep-cursor\ngrasp:\n  type: cursor-to-joints\n",
        r":8 grasp\.type: .*robot",
    ),
    "embedder without data": (
        GOOD + "embedder:\n  type: pca-2d\n",
        r":6 embedder: needs a `dataset`",
    ),
    "YAML syntax error": (
        GOOD + "input: [type: sweep-cursor\n",
        r":\d+ .*(YAML|yaml|syntax|expected)",
    ),
    "duplicate key": (
        GOOD + "seed: 1\nseed: 2\n",
        r":6 seed: .*(duplicate|twice)",
    ),
}


@pytest.mark.parametrize("kind", list(CASES))
def test_bad_config_is_one_line_with_exit_2(doubles_dist, tmp_path, capsys, kind):
    text, pattern = CASES[kind]
    path = write(tmp_path, "x.yaml", text)
    code, err = validate(path, capsys)
    assert code == 2
    assert len(err) == 1, err
    assert err[0].startswith(str(path.resolve()) + ":") or err[0].startswith(str(path) + ":"), err
    assert re.search(pattern, err[0]), err[0]
    assert "Traceback" not in err[0]


def test_missing_file(doubles_dist, tmp_path, capsys):
    code, err = validate(tmp_path / "nope.yaml", capsys)
    assert code == 2 and len(err) == 1
    assert "nope.yaml" in err[0] and re.search("not found|no such|does not exist", err[0], re.I)


def test_extends_cycle(doubles_dist, tmp_path, capsys):
    write(tmp_path, "a.yaml", "extends: b.yaml\n" + GOOD)
    write(tmp_path, "b.yaml", "extends: a.yaml\nseed: 1\n")
    code, err = validate(tmp_path / "a.yaml", capsys)
    assert code == 2 and len(err) == 1
    assert "extends" in err[0] and "cycle" in err[0], err


def test_missing_base_of_extends(doubles_dist, tmp_path, capsys):
    path = write(tmp_path, "a.yaml", "extends: gone.yaml\n" + GOOD)
    code, err = validate(path, capsys)
    assert code == 2 and len(err) == 1 and "gone.yaml" in err[0] and ":1 extends" in err[0]


def test_several_problems_one_line_each(doubles_dist, tmp_path, capsys):
    text = GOOD + "input:\n  type: sweep-cursor\n  radus: 1\nrobot:\n  type: point-robt\n"
    code, err = validate(write(tmp_path, "x.yaml", text), capsys)
    assert code == 2 and len(err) == 2
    assert ":7 input.radus" in err[0] and ":9 robot.type" in err[1]


def test_bad_override_names_the_command_line(doubles_dist, tmp_path, capsys):
    path = write(tmp_path, "x.yaml", GOOD + "input:\n  type: sweep-cursor\n")
    code, err = validate(path, capsys, "--set", "input.radius=-1")
    assert code == 2 and len(err) == 1
    assert err[0].startswith("--set input.radius=-1 input.radius: "), err
    code, err = validate(path, capsys, "--set", "no-equals-sign")
    assert code == 2 and len(err) == 1 and "KEY.PATH=VALUE" in err[0], err


def test_override_and_extends_deep_merge(doubles_dist, tmp_path):
    write(tmp_path, "base.yaml", GOOD + "input:\n  type: sweep-cursor\n  radius: 0.2\n  hz: 2\n")
    child = write(tmp_path, "child.yaml", "extends: base.yaml\ninput:\n  radius: 0.4\n")
    run = config.load(child, ["input.hz=3.5", "seed=9"])
    assert run.input is not None
    assert run.input.radius == 0.4 and run.input.hz == 3.5  # type: ignore[attr-defined]
    assert run.seed == 9 and run.loop.rate_hz == 50 and run.name == "t"


def test_extends_replaces_a_section_whose_type_changes(doubles_dist, tmp_path):
    write(tmp_path, "base.yaml", GOOD + "input:\n  type: sweep-cursor\n  radius: 0.2\n")
    child = write(tmp_path, "child.yaml", "extends: base.yaml\ninput:\n  type: waver\n")
    run = config.load(child)
    assert run.input is not None and run.input.type == "waver"  # no stray radius from the base


def test_console_script_exit_code_and_no_traceback(doubles_dist, tmp_path):
    path = write(tmp_path, "x.yaml", GOOD + "input:\n  type: moose\n")
    out = subprocess.run(
        [sys.executable, "-m", "sparsectl", "validate", str(path)], capture_output=True, text=True
    )
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr


class _Stop(BaseModel):
    model_config = ConfigDict(extra="forbid")
    at: float = Field(0.0, description="When (s).")
    step: float = Field(0.1, description="Step (s).")


class _Stops(CursorToJoints):
    """A planner with a list of sub-models and a section-wide validator, as plugins have."""

    class Config(PluginConfig):
        type: Literal["stops"] = "stops"
        stops: list[_Stop] = Field(default_factory=list, description="Stops.")
        step: float = Field(0.1, description="Step (s).")
        lo: float = Field(0.0, description="Low.")
        hi: float = Field(1.0, description="High.")

        @model_validator(mode="after")
        def _ordered(self) -> _Stops.Config:
            if self.lo >= self.hi:
                raise ValueError("lo must be below hi")
            return self


def _stops_planner() -> type:
    return _Stops


def _stops_config(tmp_path, grasp: str) -> Path:
    text = GOOD + "input:\n  type: sweep-cursor\nrobot:\n  type: point-robot\n" + grasp
    return write(tmp_path, "x.yaml", text)


def test_a_misspelt_key_in_a_list_item_lists_the_items_keys(tmp_path):
    from sparsectl.testing.doubles import doubles_registry

    reg = doubles_registry(_stops_planner())
    path = _stops_config(tmp_path, "grasp:\n  type: stops\n  stops:\n    - {at: 1, time: 2}\n")
    with pytest.raises(config.ConfigError) as info:
        config.load(path, registry=reg)
    (problem,) = info.value.problems
    assert problem.path == "grasp.stops.0.time"
    assert problem.message == "unknown key 'time' (allowed: at, step)"


def test_did_you_mean_picks_the_closest_key_of_that_model(tmp_path):
    """'stpe' is one swap from 'step' and two edits from 'type'."""
    from sparsectl.testing.doubles import doubles_registry

    reg = doubles_registry(_stops_planner())
    path = _stops_config(tmp_path, "grasp:\n  type: stops\n  stpe: 0.2\n")
    with pytest.raises(config.ConfigError) as info:
        config.load(path, registry=reg)
    assert "unknown key 'stpe'; did you mean 'step'?" in str(info.value)
    assert config.closest("typ", ["step", "type"]) == "type"
    assert config.closest("velocity", ["step", "type"]) is None  # nothing close: no guess


def test_problems_are_sorted_by_file_and_line(doubles_dist, tmp_path, capsys):
    text = GOOD + "robot:\n  type: point-robt\ninput:\n  type: sweep-cursor\n  radus: 1\n"
    code, err = validate(write(tmp_path, "x.yaml", text), capsys, "--set", "seed=-1")
    assert code == 2 and len(err) == 3, err
    assert ":6 robot.type" in err[0] and ":9 input.radus" in err[1]
    assert err[2].startswith("--set seed=-1"), err


def test_a_section_validator_failing_because_of_a_set_names_the_set(tmp_path):
    from sparsectl.testing.doubles import doubles_registry

    reg = doubles_registry(_stops_planner())
    path = _stops_config(tmp_path, "grasp:\n  type: stops\n  lo: 0.2\n")
    config.load(path, registry=reg)  # fine as the file has it
    with pytest.raises(config.ConfigError) as info:
        config.load(path, ["grasp.hi=0.1"], registry=reg)
    assert str(info.value).startswith("--set grasp.hi=0.1 grasp: "), str(info.value)
    bad = _stops_config(tmp_path, "grasp:\n  type: stops\n  lo: 2\n")
    with pytest.raises(config.ConfigError) as info:  # wrong in the file already: the file's line
        config.load(bad, ["grasp.step=0.2"], registry=reg)
    assert str(info.value).startswith(f"{bad.resolve()}:"), str(info.value)


def test_a_commands_own_settings_file_names_the_line_of_a_nested_field(tmp_path: Path) -> None:
    class Inner(BaseModel):
        model_config = ConfigDict(extra="forbid")
        rate: float = Field(1.0, gt=0)

    class Settings(BaseModel):
        model_config = ConfigDict(extra="forbid")
        name: str = "x"
        inner: Inner = Inner()

    path = write(tmp_path, "s.yaml", "name: a\ninner:\n  rate: 2\n")
    assert config.load_settings(path, Settings).inner.rate == 2.0
    path = write(tmp_path, "s.yaml", "name: a\ninner:\n  rate: -1\n")
    with pytest.raises(config.ConfigError) as exc:
        config.load_settings(path, Settings)
    assert re.fullmatch(r".*s\.yaml:3 inner\.rate: .*greater than 0.*", str(exc.value)), exc.value
