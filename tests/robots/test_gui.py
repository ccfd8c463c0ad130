"""The PyBullet GUI mode under a private Xvfb display (skipped where Xvfb is not installed)."""

from __future__ import annotations

import os
import select
import shutil
import subprocess

import pybullet
import pytest

pytestmark = pytest.mark.gui


@pytest.fixture
def xvfb_display(monkeypatch):
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed")
    # Xvfb takes the first free display itself and writes its number to the pipe once it
    # listens: no race with another test worker (or test run) starting its own server
    read, write = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "640x480x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        pass_fds=(write,),
    )
    os.close(write)
    try:
        ready, _, _ = select.select([read], [], [], 10.0)
        number = os.read(read, 64).decode().strip() if ready else ""
        assert number, "Xvfb did not start within 10 s"
        monkeypatch.setenv("DISPLAY", f":{number}")
        yield f":{number}"
    finally:
        os.close(read)
        proc.terminate()
        proc.wait(timeout=10)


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
