"""docs/plugins.md's worked examples are built as real packages, installed and tested: the
kernel-PCA embedder, and the keys input, posture planner and toy gripper."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[2] / "docs" / "plugins.md"
BLOCK = re.compile(r"<!-- file: (?P<path>[^ ]+) -->\n```[a-z]*\n(?P<body>.*?)```", re.S)


def extract(root: Path) -> list[Path]:
    written = []
    for match in BLOCK.finditer(DOC.read_text(encoding="utf-8")):
        path = root / match["path"]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(match["body"], encoding="utf-8")
        written.append(path)
    return written


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    root = tmp_path_factory.mktemp("docs-example")
    files = extract(root)
    names = {f.name for f in files}
    assert names >= {"pyproject.toml", "embedder.py", "test_kpca.py", "keys.py", "test_keys.py"}
    site = root / "site"
    pip = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(site),
            str(root / "sparsectl-kpca"),
            str(root / "sparsectl-keys"),
        ],
        capture_output=True,
        text=True,
    )
    assert pip.returncode == 0, pip.stderr
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])
    )
    return root, env


def test_the_example_package_installs_and_registers(example):
    _, env = example
    out = subprocess.run(
        [sys.executable, "-m", "sparsectl", "plugins", "--json"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert out.returncode == 0, out.stderr
    (kpca,) = [p for p in json.loads(out.stdout) if p["name"] == "kpca"]
    assert kpca == {
        "group": "sparsectl.embedders",
        "name": "kpca",
        "distribution": "sparsectl-kpca",
        "version": "0.1.0",
        "value": "sparsectl_kpca.embedder:KernelPCAEmbedder",
        "ok": True,
        "error": None,
    }


def passed_tests(example: tuple[Path, dict[str, str]], package: str) -> int:
    """Run an example package's own tests; how many passed (all of them must)."""
    root, env = example
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
        capture_output=True,
        text=True,
        env=env,
        cwd=root / package,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    return int(re.search(r"(\d+) passed", out.stdout)[1])  # type: ignore[index]


def test_the_example_tests_pass_with_the_kit(example):
    # every check for both cases, and the circle test
    assert passed_tests(example, "sparsectl-kpca") >= 2 * 10 + 1


def test_a_config_validates_with_the_example(example, tmp_path):
    _, env = example
    cfg = tmp_path / "kpca.yaml"
    cfg.write_text("dataset:\n  type: synthetic-hand\nembedder:\n  type: kpca\n  kernel: cosin\n")
    out = subprocess.run(
        [sys.executable, "-m", "sparsectl", "validate", str(cfg)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert out.returncode == 2
    assert re.search(r"kpca\.yaml:5 embedder\.kernel: .*'rbf', 'poly' or 'cosine'", out.stderr), (
        out.stderr
    )


def test_the_input_planner_and_robot_example_passes_the_kit_and_runs(example):
    """Each of the three passes every check, and the planner runs on the toy gripper and on the
    built-in dlr-hit-hand (its own power posture) through sparsectl.testing.run_config."""
    # every check for the three cases, and the two runs
    assert passed_tests(example, "sparsectl-keys") >= 3 * 10 + 2
