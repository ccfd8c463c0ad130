"""`sparsectl embed CONFIG --plot out.png --rrd out.rrd --json`."""

from __future__ import annotations

import argparse
import json

import pytest
from embedders_data import embed_config

from sparsectl.errors import UserError
from sparsectl.plugins.embedders.command import run


def test_embed_writes_plot_recording_and_metrics(tmp_path, capsys):
    png, rrd = tmp_path / "e.png", tmp_path / "e.rrd"
    args = argparse.Namespace(
        config=embed_config(tmp_path, "bp-isomap"), plot=str(png), rrd=str(rrd), json=True
    )
    assert run(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["embedder"] == "bp-isomap"
    for key in ("consistency_error", "continuity_error", "trustworthiness", "removed_edges"):
        assert key in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from sparsectl.testing import recorded_rows

    paths = recorded_rows(rrd)
    assert "/embedding/points" in paths and "/embedding/trajectory" in paths


def test_embed_needs_an_embedder_section(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("name: x\nseed: 0\ndataset: {type: synthetic-hand}\n")
    with pytest.raises(UserError, match="needs both a dataset and an embedder"):
        run(argparse.Namespace(config=str(p), plot=None, rrd=None, json=False))
