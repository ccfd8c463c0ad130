"""Module paths of sparsectl 0.1 keep importing for one release, with a DeprecationWarning."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from sparsectl.plugins import MOVED_MODULES


@pytest.mark.parametrize("old", sorted(MOVED_MODULES))
def test_an_old_module_path_is_the_new_module(old):
    new = importlib.import_module(f"sparsectl.plugins.{MOVED_MODULES[old]}")
    sys.modules.pop(f"sparsectl.plugins.{old}", None)
    with pytest.warns(DeprecationWarning, match=f"sparsectl.plugins.{old} moved to"):
        module = importlib.import_module(f"sparsectl.plugins.{old}")
    assert module is new
    assert module.__spec__.name == new.__name__  # the new module keeps its own spec


@pytest.mark.parametrize(
    "package, name",
    [
        ("sparsectl.plugins.inputs.leap", "LeapInput"),
        ("sparsectl.plugins.inputs.semg", "SemgInput"),
        ("sparsectl.plugins.grasp.subspace", "SubspacePlanner"),
        ("sparsectl.plugins.robots.bullet", "connect"),
    ],
)
def test_a_package_that_replaced_a_module_forwards_its_names(package, name):
    module = importlib.import_module(package)
    with pytest.warns(DeprecationWarning, match=f"{package}.{name} is now {package}."):
        assert getattr(module, name) is not None
    with pytest.raises(AttributeError):
        module.no_such_name  # noqa: B018


def test_from_import_of_an_old_path_works_in_a_fresh_interpreter():
    code = (
        "import warnings; warnings.simplefilter('error', DeprecationWarning)\n"
        "try:\n"
        "    from sparsectl.plugins.inputs.emg_decoder import EmgDecoder\n"
        "except DeprecationWarning as e:\n"
        "    print('warned', e)\n"
        "warnings.simplefilter('ignore')\n"
        "from sparsectl.plugins.inputs.emg_decoder import EmgDecoder\n"
        "from sparsectl.plugins.inputs.semg.decoder import EmgDecoder as New\n"
        "print(EmgDecoder is New)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "warned sparsectl.plugins.inputs.emg_decoder moved to" in out.stdout
    assert out.stdout.strip().endswith("True")


@pytest.mark.parametrize(
    "name, home",
    [
        ("OnlineDecoder", "sparsectl.plugins.inputs.semg.online"),
        ("PostProcessor", "sparsectl.plugins.inputs.semg.online"),
        ("decision_delays", "sparsectl.plugins.inputs.semg.evaluation"),
    ],
)
def test_a_name_that_moved_to_another_module_is_served_from_its_old_one(name, home):
    old = importlib.import_module("sparsectl.plugins.inputs.semg.decoder")
    with pytest.warns(DeprecationWarning, match=f"decoder.{name} is now {home}.{name}"):
        assert getattr(old, name) is getattr(importlib.import_module(home), name)
