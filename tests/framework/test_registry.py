"""Discovery through real entry points of (fake) installed distributions."""

from __future__ import annotations

import json

import pytest

from sparsectl import build
from sparsectl.registry import PluginError, registry

KNOB = """
from typing import Literal
from pydantic import Field
from sparsectl import InputDevice, PluginConfig
from sparsectl.types import CursorEvent


class Knob(InputDevice):
    produces = (CursorEvent,)

    class Config(PluginConfig):
        type: Literal["acme-knob"] = "acme-knob"
        gain: float = Field(1.0, description="Gain.")

    def poll(self, t):
        return []
"""

NOT_A_PLUGIN = "class Thing:\n    pass\n"


def by_name(group: str, name: str):
    matches = [i for i in registry.discover(group) if i.name == name]
    assert matches, f"{name} not discovered in {group}"
    return matches


def test_a_third_party_plugin_is_discovered_with_its_distribution(fake_distribution):
    fake_distribution(
        "acme-devices",
        "1.2.3",
        entry_points={"sparsectl.inputs": {"acme-knob": "acme_knob:Knob"}},
        modules={"acme_knob": KNOB},
    )
    (info,) = by_name("inputs", "acme-knob")
    assert info.ok and info.distribution == "acme-devices" and info.version == "1.2.3"
    knob = build("input", {"type": "acme-knob", "gain": 2})
    assert type(knob).__name__ == "Knob" and knob.config.gain == 2.0


def test_a_broken_plugin_is_listed_and_the_others_still_work(fake_distribution):
    fake_distribution(
        "acme-broken",
        "0.1",
        entry_points={"sparsectl.inputs": {"acme-broken": "acme_broken:Device"}},
        modules={"acme_broken": "import no_such_module_xyz\n"},
    )
    fake_distribution(
        "acme-devices",
        entry_points={"sparsectl.inputs": {"acme-knob": "acme_knob:Knob"}},
        modules={"acme_knob": KNOB},
    )
    (bad,) = by_name("inputs", "acme-broken")
    assert not bad.ok and bad.distribution == "acme-broken" and bad.version == "0.1"
    assert "No module named 'no_such_module_xyz'" in (bad.error or "")
    assert by_name("inputs", "acme-knob")[0].ok
    with pytest.raises(PluginError, match=r"'acme-broken'.*acme-broken 0\.1.*no_such_module_xyz"):
        build("inputs", {"type": "acme-broken"})


def test_two_plugins_with_one_name_are_refused_naming_both(fake_distribution):
    for dist in ("acme-a", "acme-b"):
        fake_distribution(
            dist,
            entry_points={"sparsectl.inputs": {"acme-knob": f"{dist.replace('-', '_')}_knob:Knob"}},
            modules={f"{dist.replace('-', '_')}_knob": KNOB},
        )
    infos = by_name("inputs", "acme-knob")
    assert len(infos) == 2 and not any(i.ok for i in infos)
    assert "acme-a" in (infos[0].error or "") and "acme-b" in (infos[0].error or "")
    with pytest.raises(PluginError, match="registered twice"):
        registry.get("inputs", "acme-knob")


def test_the_entry_point_name_must_be_the_config_type(fake_distribution):
    fake_distribution(
        "acme-devices",
        entry_points={"sparsectl.inputs": {"knob": "acme_knob:Knob"}},
        modules={"acme_knob": KNOB},
    )
    (info,) = by_name("inputs", "knob")
    assert not info.ok and 'register it as `acme-knob = "acme_knob:Knob"`' in (info.error or "")


def test_an_entry_point_of_the_wrong_kind_is_refused(fake_distribution):
    fake_distribution(
        "acme-devices",
        entry_points={"sparsectl.robots": {"thing": "acme_thing:Thing"}},
        modules={"acme_thing": NOT_A_PLUGIN},
    )
    (info,) = by_name("robots", "thing")
    assert not info.ok and "not a subclass of sparsectl.Robot" in (info.error or "")


HALF_ROBOT = """
from typing import Literal
from sparsectl import PluginConfig, Robot

class Arm(Robot):
    class Config(PluginConfig):
        type: Literal["half-arm"] = "half-arm"

    def reset(self, seed=None):
        pass
"""


def test_a_plugin_missing_its_familys_methods_is_refused_naming_them(fake_distribution):
    fake_distribution(
        "acme-arms",
        entry_points={"sparsectl.robots": {"half-arm": "acme_arm:Arm"}},
        modules={"acme_arm": HALF_ROBOT},
    )
    (info,) = by_name("robots", "half-arm")
    assert not info.ok
    assert info.error == (
        "acme_arm:Arm does not implement sparsectl.Robot's apply, joint_limits, joint_names, "
        "state, step"
    )
    with pytest.raises(PluginError, match="does not implement sparsectl.Robot's apply"):
        build("robots", {"type": "half-arm"})


def test_plugins_json_lists_failures_side_by_side(fake_distribution, capsys):
    from sparsectl.cli import main

    fake_distribution(
        "acme-broken",
        entry_points={"sparsectl.inputs": {"acme-broken": "acme_broken:Device"}},
        modules={"acme_broken": "raise RuntimeError('driver missing')\n"},
    )
    assert main(["plugins", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    keys = {"group", "name", "distribution", "version", "ok", "error"}
    assert all(keys <= set(entry) for entry in listed)
    (bad,) = [e for e in listed if e["name"] == "acme-broken"]
    assert bad["ok"] is False and "driver missing" in bad["error"]
    assert bad["group"] == "sparsectl.inputs" and bad["distribution"] == "acme-broken"


def test_listing_and_validating_import_no_heavy_module():
    """With the built-in plugins installed: `plugins` and `validate quickstart` stay light."""
    from pathlib import Path

    from sparsectl.testing import heavy_imports

    quickstart = Path(__file__).resolve().parents[2] / "configs" / "quickstart.yaml"
    commands = [["plugins"]] + ([["validate", str(quickstart)]] if quickstart.exists() else [])
    code = (
        "from sparsectl.cli import main\n"
        f"for argv in {commands!r}:\n"
        "    assert main(argv) == 0, argv\n"
    )
    assert heavy_imports(code) == []


def test_plugins_check_exits_2_when_a_plugin_failed_to_load(fake_distribution, capsys):
    from sparsectl.cli import main

    assert main(["plugins", "--check"]) == 0  # the installed ones all load
    fake_distribution(
        "acme-broken",
        entry_points={"sparsectl.inputs": {"acme-broken": "acme_broken:Device"}},
        modules={"acme_broken": "raise RuntimeError('driver missing')\n"},
    )
    assert main(["plugins"]) == 0  # listing alone still succeeds
    assert main(["plugins", "--check"]) == 2
    assert main(["plugins", "--check", "--json"]) == 2
    assert "1 plugin(s) failed to load" in capsys.readouterr().err
