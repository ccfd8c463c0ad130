"""The conformance kit on every sparse-control plugin."""

from __future__ import annotations

from sparsectl.plugins.grasp.subspace import SubspacePlanner
from sparsectl.plugins.inputs.mouse import MouseWindow
from sparsectl.plugins.inputs.replay import ReplayCursor
from sparsectl.plugins.inputs.scripted import ScriptedCursor
from sparsectl.plugins.inputs.simulated_user import SimulatedUser
from sparsectl.plugins.inputs.udp_cursor import UdpCursor
from sparsectl.testing import parametrize_with_checks


def _expected(cls: type) -> dict[str, str]:
    return {
        MouseWindow: {"check_input_same_seed_same_events": "a Tk window: needs a display"},
        ReplayCursor: {"check_input_same_seed_same_events": "needs a recording file"},
    }.get(cls, {})


@parametrize_with_checks(
    [SubspacePlanner, SimulatedUser, ScriptedCursor, ReplayCursor, UdpCursor, MouseWindow],
    expected_failed_checks=_expected,
)
def test_conformance(plugin, check):
    check(plugin)
