"""The run recorder's row buffers: what reaches the file equals what ``rr.log`` per row writes."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pytest

rr = pytest.importorskip("rerun")

from sparsectl import InputDevice, PluginConfig  # noqa: E402
from sparsectl.recording import Recorder, RecordingWarning, RunRecorder  # noqa: E402
from sparsectl.testing import recorded_rows  # noqa: E402
from sparsectl.testing.doubles import doubles_registry  # noqa: E402
from sparsectl.types import CursorEvent  # noqa: E402


def _rows(path: Path) -> dict[str, list[tuple[Any, ...]]]:
    """Entity -> rows sorted by (tick, RowId): (tick, sim_time ns, has log_time, components)."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    out: dict[str, list[tuple[Any, ...]]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "tick" not in names:
            continue
        cols = {}
        for n in names:
            col = batch.column(n)
            if pa.types.is_duration(col.type) or pa.types.is_timestamp(col.type):
                col = col.cast(pa.int64())
            cols[n] = col.to_pylist()
        rid = [str(r) for r in cols["rerun.controls.RowId"]]
        for k in range(chunk.num_rows):
            comps = tuple(
                sorted((n, repr(cols[n][k])) for n in names if ":" in n and cols[n][k] is not None)
            )
            row = (cols["tick"][k], cols["sim_time"][k], cols["log_time"][k] is not None, comps)
            out.setdefault(str(chunk.entity_path), []).append((rid[k], row))
    return {p: [r for _, r in sorted(v, key=lambda x: (x[1][0], x[0]))] for p, v in out.items()}


def _script(rec: Recorder, ticks: int = 40) -> None:
    """A plugin-like logging sequence: per-tick points, sparse scalars, texts, a switch of
    archetype on one entity (arrows or a clear), vectors of scalars."""
    inp = rec.scoped("/input")
    robot = rec.scoped("/robot")
    for i in range(ticks):
        rec.set_time(i, i / 60)
        inp.log("cursor", rr.Points2D([[0.1 * i, -0.2 * i]], radii=0.02, colors=[[230, 40, 40]]))
        inp.row("fast", rr.Points2D, positions=[[0.1 * i, 1.0]], radii=0.02, colors=[[1, 2, 3]])
        robot.row("joints/q", rr.Scalars, scalars=np.linspace(0, 1, 13) * i)
        if i % 4 == 0:
            rec.scoped("/grasp").scalar("phase_index", float(i // 4))
            rec.scoped("/grasp").text("phase", f"phase {i // 4}", level="WARN")
        if i % 3 == 0:
            robot.log("contacts", rr.Clear(recursive=False))
        else:
            robot.row(
                "contacts",
                rr.Arrows3D,
                origins=np.zeros((i % 3 + 1, 3)),
                vectors=np.ones((i % 3 + 1, 3)) * i,
                colors=[[255, 80, 0]],
            )
        robot.row(
            "links/palm",
            rr.Transform3D,
            translation=[[i, 0.0, 1.0]],
            quaternion=[[0.0, 0.0, np.sin(i / 10), np.cos(i / 10)]],
        )


def _direct(path: Path) -> None:
    stream = rr.RecordingStream("batch-test")
    stream.set_sinks(rr.FileSink(str(path)))
    _script(Recorder(stream))  # a plain recorder logs every call at once
    stream.disconnect()


def test_batched_rows_are_the_rows_rr_log_writes(tmp_path: Path) -> None:
    _direct(tmp_path / "direct.rrd")
    rec = RunRecorder(tmp_path / "batched.rrd", max_rows=16)
    _script(rec)
    rec.close()
    direct, batched = _rows(tmp_path / "direct.rrd"), _rows(tmp_path / "batched.rrd")
    assert set(direct) == set(batched)
    for path in direct:
        assert batched[path] == direct[path], path
    assert recorded_rows(tmp_path / "batched.rrd")["/input/cursor"] == 40
    stats = rec.stats()
    # 40 ticks of 5 entities, 10 scalars and texts, every row went through the buffers
    assert stats["batched_rows"] == 5 * 40 + 2 * 10
    assert stats["chunks"] < stats["batched_rows"] / 4
    assert "errors" not in stats


def test_rows_go_out_by_size_time_and_close(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "a.rrd", max_rows=8, flush_s=1e9)
    for i in range(20):
        rec.set_time(i, i * 0.01)
        rec.scalar("/x", i)
    assert rec.stats()["chunks"] == 2  # two full chunks of 8; 4 rows still buffered
    rec.close()
    rec.close()  # safe twice
    assert rec.stats() == {"batched_rows": 20, "chunks": 3}
    assert recorded_rows(tmp_path / "a.rrd")["/x"] == 20

    timed = RunRecorder(tmp_path / "b.rrd", flush_s=0.0)
    timed.set_time(0, 0.0)
    timed.scalar("/x", 1.0)
    assert timed.stats()["chunks"] == 0
    timed.set_time(1, 0.01)  # the loop moving the clock sends what is due
    assert timed.stats()["chunks"] == 1
    timed.close()


def test_same_time_rows_of_two_archetypes_keep_their_order(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rec = RunRecorder(tmp_path / "o.rrd")
    rec.set_time(0, 0.0)
    rec.row("/e", rr.Points2D, positions=[[1.0, 2.0]])
    rec.log("/e", rr.Clear(recursive=False))  # must win over the points logged before it
    rec.row("/e", rr.Points2D, positions=[[3.0, 4.0]])  # and lose against these
    rec.close()
    rows = []
    for chunk in RrdReader(str(tmp_path / "o.rrd")).stream().to_chunks():
        if str(chunk.entity_path) == "/e":
            batch = chunk.to_record_batch()
            kinds = [n for n in batch.schema.names if ":" in n]
            # a RowId is a TUID, 16 bytes big-endian (nanoseconds, then a counter): its order
            # is the bytes' order. (Sorting their repr() strings, as this test once did, is
            # not: it passed or failed with the clock's digits.)
            for k, rid in enumerate(batch.column("rerun.controls.RowId").to_pylist()):
                assert isinstance(rid, bytes) and len(rid) == 16
                rows.append((rid, [n for n in kinds if batch.column(n)[k].is_valid]))
    assert [kinds for _, kinds in sorted(rows)] == [
        ["Points2D:positions"],
        ["Clear:is_recursive"],
        ["Points2D:positions"],
    ]


def test_bad_rows_fail_at_the_call_or_are_reported_not_fatal(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "bad.rrd")
    rec.set_time(0, 0.0)
    with pytest.raises(TypeError, match="Points2D has no field 'position'"):
        rec.row("/p", rr.Points2D, position=[[0.0, 0.0]])
    # three numbers given as one colour: the instances do not add up when the chunk is built
    rec.row("/p", rr.Points2D, positions=[[0.0, 0.0]], colors=[255, 0, 0])
    rec.scalar("/ok", 1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec.close()
    assert any(issubclass(w.category, RecordingWarning) for w in caught)
    assert rec.stats()["errors"] and "/p: 1 rows not recorded" in rec.stats()["errors"][0]
    # its one sample, and the points style a series of one sample gets at close
    assert recorded_rows(tmp_path / "bad.rrd")["/ok"] == 2


class RowInput(InputDevice[Any]):
    """An input that logs one raw-field row and one archetype per tick (and can fail)."""

    produces = (CursorEvent,)

    class Config(PluginConfig):
        type: Literal["row-input"] = "row-input"
        fail_at: int = -1

    def poll(self, t: float) -> list[CursorEvent]:
        k = round(t * 100)
        if k == self.config.fail_at:
            raise RuntimeError("failed on purpose")
        self.recorder.row("cursor", rr.Points2D, positions=[[t, -t]], radii=0.02)
        self.recorder.log("echo", rr.Points2D([[t, t]]))
        return [CursorEvent(t=t, z=np.array([t, -t]))]


@pytest.mark.parametrize("fail_at", [-1, 37])
def test_a_run_ending_early_or_in_error_still_records_every_buffered_row(tmp_path, fail_at):
    from sparsectl.config import validate
    from sparsectl.pipeline import execute

    reg = doubles_registry(RowInput)
    run = validate(
        {
            "loop": {"rate_hz": 100, "duration_s": 1.0},
            "input": {"type": "row-input", "fail_at": fail_at},
        },
        registry=reg,
    )
    result = execute(run, tmp_path / "run", registry=reg)
    ticks = result.metrics["ticks"]
    assert (result.status, ticks) == (("ok", 100) if fail_at < 0 else ("error", 37))
    rows = recorded_rows(tmp_path / "run" / "recording.rrd")
    assert rows["/input/cursor"] == rows["/input/echo"] == rows["/metrics/tick_ms"] == ticks
    rec = result.metrics["recording"]
    assert rec["batched_rows"] == 2 * ticks and "errors" not in rec


def test_a_row_names_its_archetype_without_importing_rerun(tmp_path: Path) -> None:
    import rerun as rr

    by_class = RunRecorder(tmp_path / "class.rrd")
    by_name = RunRecorder(tmp_path / "name.rrd")
    for rec, arch in ((by_class, rr.Points2D), (by_name, "Points2D")):
        for i in range(5):
            rec.set_time(i, i * 0.1)
            rec.row("cursor", arch, positions=[[i, 2.0 * i]])
        rec.close()
    assert _rows(tmp_path / "name.rrd") == _rows(tmp_path / "class.rrd")
    bad = RunRecorder(tmp_path / "bad.rrd")
    with pytest.raises(ValueError, match="rerun has no archetype 'Pointz2D'"):
        bad.row("cursor", "Pointz2D", positions=[[0, 0]])
    bad.close()


def test_the_same_static_data_twice_is_logged_once(tmp_path: Path) -> None:
    """A robot that resets for each task logs its shapes again: the same static data at a path
    is sent once; other data, or the first data again after it, is sent."""
    from rerun.chunk import RrdReader

    rec = RunRecorder(tmp_path / "s.rrd")
    names = rr.SeriesLines(names=["a", "b"])
    rec.log("/q", names, static=True)
    rec.log("/q", rr.SeriesLines(names=["a", "b"]), static=True)  # equal: not sent again
    rec.log("/r", names, static=True)  # another path
    rec.log("/q", rr.SeriesLines(names=["a", "c"]), static=True)
    rec.log("/q", names, static=True)  # back to the first: sent
    rec.close()
    sent: dict[str, list[Any]] = {}  # the SDK may put a path's static rows in one chunk
    for c in RrdReader(str(tmp_path / "s.rrd")).stream().to_chunks():
        if c.is_static and str(c.entity_path) in ("/q", "/r"):
            rows = c.to_record_batch().column("SeriesLines:names").to_pylist()
            sent.setdefault(str(c.entity_path), []).extend(rows)
    assert sent == {"/q": [["a", "b"], ["a", "c"], ["a", "b"]], "/r": [["a", "b"]]}
