"""The model cache: keys follow the code, stale entries are refitted, `sparsectl cache`."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from sparsectl.cache import Cache, clear, code_fingerprint, entries
from sparsectl.cli import main

MY_PCA = """
from typing import Literal

from sparsectl.testing.doubles import PCA2D

from my_embedders import helper


class MyPCA(PCA2D):
    class Config(PCA2D.Config):
        type: Literal["my-pca"] = "my-pca"

    def fit(self, X, times=None, graph=None):
        from my_embedders.helper import SCALE  # a lazy import is followed too

        return super().fit(X * SCALE, times, graph)
"""

NOISY = """
from typing import Literal

from sparsectl.testing.doubles import PCA2D


class NoisyPCA(PCA2D):
    class Config(PCA2D.Config):
        type: Literal["noisy-pca"] = "noisy-pca"

    def fit(self, X, times=None, graph=None):
        return super().fit(X + 1e-6 * self.rng.normal(size=X.shape), times, graph)
"""

CONFIG = """\
name: cached
seed: 3
loop: {rate_hz: 50, duration_s: 0.2}
dataset: {type: curve-dataset, frames: 80}
embedder: {type: my-pca}
input: {type: sweep-cursor}
robot: {type: point-robot, n_joints: 4}
grasp: {type: cursor-to-joints}
record: {rrd: false}
"""


@pytest.fixture
def my_pca(doubles_dist: Path, fake_distribution) -> Path:
    """An out-of-tree embedder package whose code the test edits; returns its folder."""
    fake_distribution(
        "my-embedders",
        entry_points={
            "sparsectl.embedders": {
                "my-pca": "my_embedders.pca:MyPCA",
                "noisy-pca": "my_embedders.noisy:NoisyPCA",
            }
        },
        modules={
            "my_embedders.pca": MY_PCA,
            "my_embedders.helper": "SCALE = 1.0\n",
            "my_embedders.noisy": NOISY,
        },
    )
    return doubles_dist / "my_embedders"


def _fit(config: Path, out: Path) -> dict:
    assert main(["run", str(config), "--out", str(out)]) == 0
    return json.loads((out / "metrics.json").read_text())["fit"]


def _touch_edit(path: Path, text: str) -> None:
    st = path.stat()
    path.write_text(text)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a new mtime on any clock


def test_a_cached_fit_is_refitted_after_its_plugins_code_changes(my_pca, tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text(CONFIG)
    first = _fit(config, tmp_path / "1")
    assert first["cached"] is False
    assert _fit(config, tmp_path / "2")["cached"] is True
    # an edit of a module the plugin imports only inside a method
    _touch_edit(my_pca / "helper.py", "SCALE = 2.0\n")
    third = _fit(config, tmp_path / "3")
    assert third["cached"] is False and third["key"] != first["key"]
    # an edit of the plugin's own module
    _touch_edit(my_pca / "pca.py", MY_PCA + "\n# a comment is a change of code too\n")
    assert _fit(config, tmp_path / "4")["cached"] is False
    assert _fit(config, tmp_path / "5")["cached"] is True


def test_the_fingerprint_follows_sparsectl_imports_inside_functions():
    # BP-Isomap's plugin module reaches bp.py and the compiled kernel only through lazy imports
    from sparsectl import cache

    code_fingerprint("sparsectl.plugins.embedders.isomap")
    hashed = {Path(p).name for p in cache._file_hashes}
    assert {"isomap.py", "_graph.py", "bp.py", "bp_inference.py"} <= hashed
    assert any(n.startswith("_bp_kernel") and not n.endswith(".pyx") for n in hashed)


def test_unreadable_entries_are_refitted_and_overwritten(doubles_dist, full_config, tmp_path):
    first = _fit(full_config, tmp_path / "1")
    path = Path(first["path"])
    path.write_bytes(b"torn")
    again = _fit(full_config, tmp_path / "2")
    assert again["cached"] is False and "unreadable cache entry" in again["cache_error"]
    assert _fit(full_config, tmp_path / "3")["cached"] is True


def test_a_fit_that_draws_undeclared_randomness_is_not_cached(my_pca, tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text(CONFIG.replace("my-pca", "noisy-pca"))
    fit = _fit(config, tmp_path / "1")
    assert "drew from its rng" in fit["cache_error"]
    assert _fit(config, tmp_path / "2")["cached"] is False
    assert not entries(kind="embedders")


def test_cache_list_and_clear(doubles_dist, full_config, tmp_path, capsys):
    _fit(full_config, tmp_path / "1")
    capsys.readouterr()
    assert main(["cache", "list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [e["kind"] for e in listed] == ["embedders"] and listed[0]["plugin"] == "pca-2d"
    assert main(["cache", "list"]) == 0
    assert "1 model(s)" in capsys.readouterr().out
    assert main(["cache", "clear"]) == 0
    assert "removed 1 cached model(s)" in capsys.readouterr().out
    assert entries() == [] and clear() == (0, 0)
    assert main(["cache", "list"]) == 0
    assert "no cached models" in capsys.readouterr().out


def test_a_read_only_cache_reports_and_does_not_fail(tmp_path):
    cache = Cache("x", root=tmp_path / "file")
    (tmp_path / "file").write_text("not a folder")
    err = cache.store(cache.path("m", "k"), lambda p: p.write_bytes(b"1"))
    assert err and "Error" in err
    model, miss = cache.load(cache.path("m", "k"), Path.read_bytes)
    assert model is None and miss is not None and miss.reason == "missing"
    assert str(miss) == "not cached"
    with pytest.raises(ValueError, match="plain folder name"):
        Cache("../up")
