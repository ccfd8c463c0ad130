"""The layout a recording opens on, read back from the file: composed from the plugins' views,
views with nothing recorded left out, series split by sub-tree, the 3-D eye framed on what
was recorded, control-space styles expanded to the recorded entities."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sparsectl import config
from sparsectl.blueprint import (
    FOV_DEG,
    WINDOW_ASPECT,
    Layout,
    Recorded,
    Style,
    View,
    control_space,
    series,
)
from sparsectl.pipeline import execute
from sparsectl.recording import RunRecorder

ROOT = Path(__file__).resolve().parents[2]


def read_blueprint(rrd: Path) -> dict[str, dict[str, Any]]:
    """Display name -> {"class", "contents", "eye", "overrides": {entity: {component: value}}}
    of the one blueprint stored in a recording."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(rrd))
    (store,) = reader.blueprints()
    by_id: dict[str, dict[str, Any]] = {}
    for chunk in reader.stream(store=store).to_chunks():
        path = str(chunk.entity_path)
        if not path.startswith("/view/"):
            continue
        batch = chunk.to_record_batch()
        row = {n: batch.column(n).to_pylist()[-1] for n in batch.schema.names if ":" in n}
        parts = path.split("/")
        view = by_id.setdefault(parts[2], {"overrides": {}})
        if len(parts) == 3:
            view["class"] = row["ViewBlueprint:class_identifier"][0]
            view["name"] = row["ViewBlueprint:display_name"][0]
        elif parts[3] == "ViewContents" and len(parts) == 4:
            view["contents"] = row["ViewContents:query"]
        elif parts[3] == "EyeControls3D":
            view["eye"] = {k.split(":")[1]: v[0] for k, v in row.items()}
        elif "overrides" in parts:
            at = "/" + "/".join(parts[parts.index("overrides") + 1 : parts.index("visualizers")])
            view["overrides"].setdefault(at, {}).update(
                {k: v for k, v in row.items() if not k.startswith(("Active", "Visualizer"))}
            )
    return {v["name"]: v for v in by_id.values()}


def test_a_run_of_the_doubles_opens_on_the_views_of_what_it_recorded(
    doubles_dist, full_config, tmp_path
):
    run = config.load(full_config)
    assert execute(run, tmp_path / "run").exit_code == 0
    views = read_blueprint(tmp_path / "run" / "recording.rrd")
    # the point robot and the fixed object record no 3-D content and nothing logs text: no
    # Scene, no Events; the robot's scalars (joints/q0) get a view of their own, apart from
    # the loop's milliseconds
    assert {name: v["class"] for name, v in views.items()} == {
        "Dataset": "TextDocument",
        "Control space": "2D",
        "robot: joints": "TimeSeries",
        "Loop tick (ms)": "TimeSeries",
    }
    assert views["robot: joints"]["contents"] == ["/robot/joints/**"]
    assert views["Loop tick (ms)"]["contents"] == ["/metrics/**"]
    # the embedder's fitted points drawn small and unlabelled (a label per point hid the path)
    assert views["Control space"]["overrides"]["/embedding/points"] == {
        "Points2D:radii": [-2.0],
        "Points2D:show_labels": [False],
    }


def test_the_hand_and_its_objects_are_framed_from_the_recorded_extent(tmp_path):
    """A real robot: the eye looks at the centre of what the hand and its scene recorded and
    sees every corner of that box inside the field of view."""
    from sparsectl.view import read_recorded

    run = config.load(ROOT / "configs" / "robots_hand_bottle.yaml", ["loop.duration_s=0.2"])
    out = tmp_path / "hand"
    assert execute(run, out).exit_code == 0
    views = read_blueprint(out / "recording.rrd")
    scene = views["Scene"]
    assert scene["class"] == "3D" and "/scene/**" in scene["contents"]
    recorded, _ = read_recorded(out / "recording.rrd")
    lo, hi = recorded.extent(["/robot/**", "/scene/**"])
    # the table (1.2 m across) and the hand above it, not the inside of a finger
    assert 0.5 < float(np.linalg.norm(hi - lo)) < 3.0
    eye, target = np.array(scene["eye"]["position"]), np.array(scene["eye"]["look_target"])
    np.testing.assert_allclose(target, (lo + hi) / 2, atol=1e-5)
    # every corner of the box inside the pinhole the eye assumes, one of them on its edge
    (box,) = [r["box"] for r in Layout.for_run(run).regions(recorded) if r["title"] == "Scene"]
    aspect = WINDOW_ASPECT * (box[2] - box[0]) / (box[3] - box[1])
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    to = corners - eye
    tan_v = math.tan(math.radians(FOV_DEG / 2))
    used = np.maximum(np.abs(to @ up) / tan_v, np.abs(to @ right) / (tan_v * aspect)) / (to @ fwd)
    assert used.max() == pytest.approx(1.0, abs=1e-6)


def test_views_with_nothing_recorded_are_left_out_and_split_series_follow_the_data():
    layout = Layout.compose(
        [
            ("robot", [series("robot", "**", split=True), View("3d", "Scene", ("**",))]),
            ("input", [series("Decisions", "decision", unit="class")]),
        ]
    )
    rec = Recorded()
    rec.add("/robot/joints/q", "Scalars:scalars")
    rec.add("/robot/joints/target", "Scalars:scalars")
    rec.add("/robot/force", "Scalars:scalars")
    rec.add("/metrics/tick_ms", "Scalars:scalars")
    rec.add("/grasp/log", "TextLog:text")
    assert layout.describe(rec) == {
        "robot: joints": "TimeSeriesView",
        "robot: force": "TimeSeriesView",
        "Loop tick (ms)": "TimeSeriesView",
        "Events": "TextLogView",
    }
    # before anything is recorded (a live viewer at the start) every view is there
    assert set(layout.describe(None)) == {
        "robot",
        "Scene",
        "Decisions (class)",
        "Loop tick (ms)",
        "Events",
    }


def test_views_of_one_kind_and_name_merge_across_plugins_and_globs_expand(tmp_path):
    layout = Layout.compose(
        [
            (
                "embedder",
                [control_space("**", styles=[Style("by_label/*", "Points2D", label_leaf=True)])],
            ),
            ("input", [control_space("cursor", styles=[Style("cursor", "Points2D", trail_s=2.0)])]),
        ]
    )
    (space,) = [v for v in layout.views if v.kind == "2d"]
    assert space.contents == ("/embedding/**", "/input/cursor")
    import rerun as rr

    rec = RunRecorder(tmp_path / "r.rrd", layout=layout)
    rec.set_time(0, 0.0)
    for k, name in enumerate(("power", "precision")):
        rec.log(f"/embedding/by_label/{name}", rr.Points2D([[k, 0.0], [k, 1.0]]), static=True)
    rec.row("/input/cursor", rr.Points2D, positions=[[0.5, 0.5]])
    rec.close()
    views = read_blueprint(tmp_path / "r.rrd")
    over = views["Control space"]["overrides"]
    assert over["/embedding/by_label/power"] == {
        "Points2D:labels": ["power"],
        "Points2D:show_labels": [True],
    }
    assert over["/embedding/by_label/precision"]["Points2D:labels"] == ["precision"]
    (trail,) = over["/input/cursor"]["VisibleTimeRanges:ranges"]
    assert trail["timeline"] == "sim_time" and trail["range"] == {"start": -2_000_000_000, "end": 0}


def test_the_scene_box_holds_shapes_under_moving_and_turning_transforms():
    rec = Recorded()
    # a table: a fixed 1.0 x 0.6 x 0.04 box 0.7 m up, never rotated
    rec.add("/scene/table", "Transform3D:translation", np.array([[0.0, 0.0, 0.7]]))
    rec.add("/scene/table", "Transform3D:quaternion", np.array([[0.0, 0.0, 0.0, 1.0]]))
    rec.add("/scene/table/shape", "Boxes3D:half_sizes", np.array([[0.5, 0.3, 0.02]]))
    # a bottle carried from x = 0.2 to 0.4, turning: its 0.1-long, 0.03-wide cylinder as a ball
    rec.add("/scene/bottle", "Transform3D:translation", np.array([[0.2, 0, 0.8], [0.4, 0, 0.9]]))
    rec.add("/scene/bottle", "Transform3D:quaternion", np.array([[0.0, 0.0, 0.38, 0.92]]))
    rec.add("/scene/bottle/shape", "Cylinders3D:lengths", np.array([0.1]))
    rec.add("/scene/bottle/shape", "Cylinders3D:radii", np.array([0.03]))
    lo, hi = rec.extent(["/scene/**"])
    r = math.hypot(0.05, 0.03)
    np.testing.assert_allclose(lo, [-0.5, -0.3, 0.68])
    np.testing.assert_allclose(hi, [0.5, 0.3, 0.9 + r])
    assert rec.extent(["/robot/**"]) is None


def test_a_view_of_an_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="kind 'plot' is not one of"):
        View("plot", "x", ("a",))
