"""Every built-in plugin loads (tests/test_builtin_conformance.py runs the kit on each)."""

from __future__ import annotations

from pathlib import Path

import pytest

from sparsectl.registry import GROUPS, registry

TESTS = Path(__file__).resolve().parents[1]


def builtin_infos():
    return [
        i for g in GROUPS.values() for i in registry.discover(g) if i.distribution == "sparsectl"
    ]


def test_there_are_builtin_plugins():
    assert builtin_infos(), "no built-in plugin is registered: is sparsectl installed?"


@pytest.mark.parametrize("info", builtin_infos(), ids=lambda i: f"{i.group.split('.')[1]}:{i.name}")
def test_builtin_plugin_loads(info):
    assert info.ok, f"{info.name} ({info.value}) failed to load: {info.error}"
