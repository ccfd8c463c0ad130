"""The PyBullet GUI mode under a private Xvfb display (skipped where Xvfb is not installed)."""

from __future__ import annotations

import os

import pybullet
import pytest

pytestmark = pytest.mark.gui


@pytest.fixture
def xvfb_display(xvfb_server, monkeypatch):
    monkeypatch.setenv("DISPLAY", xvfb_server)
    return xvfb_server


def test_gui_mode_connects_steps_and_disconnects(xvfb_display) -> None:
    from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand

    assert os.environ["DISPLAY"] == xvfb_display
    hand = DlrHitHand({"gui": True})
    hand.open()
    cid = hand.client_id
    try:
        assert pybullet.getConnectionInfo(cid)["connectionMethod"] == pybullet.GUI
        hand.step(0.1)
        assert hand.time == pytest.approx(0.1, abs=1e-9)
    finally:
        hand.close()
    assert not pybullet.isConnected(cid)
