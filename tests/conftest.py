"""Shared fixtures: where the real recordings are, and seeded generators.

The session's model cache: unless ``SPARSECTL_CACHE_DIR`` is set, the whole session (every
xdist worker, and the CLI subprocesses the tests start) uses one fresh temporary cache folder
instead of the user's ``~/.cache/sparsectl``. So a test run starts cold like CI, never reads
models a developer's runs left behind, and the workers share what one of them fitted (the
cache writes atomically, so two workers storing one entry do not tear it). Set
``SPARSECTL_CACHE_DIR`` yourself to keep a cache across runs.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from sparsectl import build

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SPARSECTL_SHARED_DATA", REPO.parent / "shared" / "data"))

_SESSION_CACHE: Path | None = None


def pytest_configure(config: pytest.Config) -> None:
    # runs in the xdist controller before the workers start: they inherit the variable
    global _SESSION_CACHE
    if not os.environ.get("SPARSECTL_CACHE_DIR"):
        _SESSION_CACHE = Path(tempfile.mkdtemp(prefix="sparsectl-test-cache-"))
        os.environ["SPARSECTL_CACHE_DIR"] = str(_SESSION_CACHE)


def pytest_unconfigure(config: pytest.Config) -> None:
    global _SESSION_CACHE
    if _SESSION_CACHE is not None:
        shutil.rmtree(_SESSION_CACHE, ignore_errors=True)
        os.environ.pop("SPARSECTL_CACHE_DIR", None)
        _SESSION_CACHE = None


@pytest.fixture
def shared_data() -> Path:
    """The real recordings folder (../shared/data); skips the test when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real recordings not found at {SHARED_DATA} (set SPARSECTL_SHARED_DATA)")
    return SHARED_DATA


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def hand_space():
    """(data, embedder): the synthetic rss2007 hand data and a PCA control space (barycentric),
    shared by the cursor-input and subspace-planner tests."""
    import numpy as np

    ds = build("datasets", {"type": "synthetic-hand"}, rng=np.random.default_rng(7))
    with ds:
        data = ds.load()
    emb = build("embedders", {"type": "pca", "to_pose_method": "barycentric"})
    emb.fit_sequence(data)
    return data, emb


@pytest.fixture(scope="module")
def xvfb_server():
    """A private X server for the GUI tests (Xvfb, 1024 x 768): its display ``:N``.

    Xvfb takes the first free display itself and writes its number to a pipe once it listens,
    so no two test workers (or test runs) race for one. Skips when Xvfb is not installed.
    """
    import select
    import subprocess

    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb)")
    read, write = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        pass_fds=(write,),
    )
    os.close(write)
    try:
        ready, _, _ = select.select([read], [], [], 10.0)
        number = os.read(read, 64).decode().strip() if ready else ""
        assert number, "Xvfb did not start within 10 s"
        yield f":{number}"
    finally:
        os.close(read)
        proc.terminate()
        proc.wait(timeout=10)
