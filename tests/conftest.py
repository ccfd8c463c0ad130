"""Shared fixtures: where the real recordings are, and seeded generators."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from sparsectl import build

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SPARSECTL_SHARED_DATA", REPO.parent / "shared" / "data"))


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
