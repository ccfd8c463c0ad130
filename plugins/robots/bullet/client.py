"""Starting PyBullet quietly: its C code prints to file descriptor 1 ("pybullet build time",
"argv[0]=") on import and on connect, which would corrupt `--json` output and clutter runs."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any


@contextlib.contextmanager
def c_stdout_to_stderr() -> Iterator[None]:
    """Send what C code writes to fd 1 to fd 2 while the block runs (Python's stdout too)."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no fd 1 (a detached process): nothing to protect
        yield
        return
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def connect(gui: bool = False) -> Any:
    """A new ``pybullet_utils.bullet_client.BulletClient`` (DIRECT, or GUI), started quietly."""
    with c_stdout_to_stderr():
        import pybullet
        from pybullet_utils.bullet_client import BulletClient

        return BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
