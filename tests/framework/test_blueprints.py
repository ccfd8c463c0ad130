"""The layout a recording opens on, read back from the file: composed from the plugins' views,
views with nothing recorded left out, series split by sub-tree, the 3-D eye framed on what
was recorded (what would run out of the frame hidden), control-space styles expanded to the
recorded entities; and several runs side by side in one recording, read back too."""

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
    framing,
    scene,
    series,
)
from sparsectl.pipeline import execute
from sparsectl.recording import RunRecorder

ROOT = Path(__file__).resolve().parents[2]


def read_views(rrd: Path) -> list[dict[str, Any]]:
    """The views of the one blueprint stored in a recording, in no particular order: each
    {"id", "class", "name", "origin", "contents", "eye", "overrides": {entity: {component:
    value}}}."""
    return read_layout(rrd)[0]


def read_layout(rrd: Path) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]], str]:
    """The views, the containers (id -> {"kind", "contents", "shares"}) and the root
    container's id of the one blueprint stored in a recording."""
    import uuid

    from rerun.chunk import RrdReader

    reader = RrdReader(str(rrd))
    (store,) = reader.blueprints()
    by_id: dict[str, dict[str, Any]] = {}
    containers: dict[str, dict[str, Any]] = {}
    root = ""
    for chunk in reader.stream(store=store).to_chunks():
        path = str(chunk.entity_path)
        batch = chunk.to_record_batch()
        row = {n: batch.column(n).to_pylist()[-1] for n in batch.schema.names if ":" in n}
        parts = path.split("/")
        if path == "/viewport":
            root = str(uuid.UUID(bytes=bytes(row["ViewportBlueprint:root_container"][0])))
        elif parts[1] == "container":
            containers[parts[2]] = {
                "kind": row["ContainerBlueprint:container_kind"][0],
                "contents": [c.split("/")[1] for c in row["ContainerBlueprint:contents"]],
                "shares": row.get("ContainerBlueprint:col_shares")
                or row.get("ContainerBlueprint:row_shares"),
            }
        if not path.startswith("/view/"):
            continue
        view = by_id.setdefault(parts[2], {"id": parts[2], "overrides": {}})
        if len(parts) == 3:
            view["class"] = row["ViewBlueprint:class_identifier"][0]
            view["name"] = row["ViewBlueprint:display_name"][0]
            view["origin"] = row["ViewBlueprint:space_origin"][0]
        elif parts[3] == "ViewContents" and len(parts) == 4:
            view["contents"] = row["ViewContents:query"]
        elif parts[3] == "EyeControls3D":
            view["eye"] = {k.split(":")[1]: v[0] for k, v in row.items()}
        elif "overrides" in parts:
            at = "/" + "/".join(parts[parts.index("overrides") + 1 : parts.index("visualizers")])
            view["overrides"].setdefault(at, {}).update(
                {k: v for k, v in row.items() if not k.startswith(("Active", "Visualizer"))}
            )
    return list(by_id.values()), containers, root


def read_blueprint(rrd: Path) -> dict[str, dict[str, Any]]:
    """Display name -> view (:func:`read_views`) of a recording with one view per name."""
    views = read_views(rrd)
    by_name = {v["name"]: v for v in views}
    assert len(by_name) == len(views), "two views of one name: use read_views"
    return by_name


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
    # the embedder's fitted points are drawn small and unlabelled by their own data (a label
    # per point hid the path), so the layout needs no override for them
    assert "/embedding/points" not in views["Control space"].get("overrides", {})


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
                [control_space("**", styles=[Style("by_label/*", "Points2D", {"radii": -2.0})])],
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
    # the glob became one override per recorded entity (Rerun's overrides take exact paths)
    assert over["/embedding/by_label/power"] == {"Points2D:radii": [-2.0]}
    assert over["/embedding/by_label/precision"] == {"Points2D:radii": [-2.0]}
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


def test_3d_content_that_would_run_out_of_the_frame_starts_hidden(tmp_path):
    """The eye frames the robot's scene; what else the Scene shows counts in the frame when it
    stays near it, and starts hidden when it reaches far out (a depth camera's cloud of the
    whole floor, the camera itself standing off the table, a depth image drawn in 3-D):
    nothing drawn at the view's edges. An object of the scene knocked across the floor is left
    out of the frame, not hidden."""
    import rerun as rr

    layout = Layout.compose(
        [
            ("robot", [scene("**", "/scene/**", frame=("**", "/scene/**"))]),
            ("perception", [scene("**")]),
        ]
    )
    rec = RunRecorder(tmp_path / "r.rrd", layout=layout)
    rec.set_time(0, 0.0)
    table = rr.Boxes3D(centers=[[0.0, 0.0, 0.7]], half_sizes=[[0.5, 0.3, 0.02]])
    rec.log("/scene/table", table, static=True)
    rec.log("/scene/bottle/shape", rr.Cylinders3D(lengths=[0.2], radii=[0.03]), static=True)
    rec.log("/scene/bottle", rr.Transform3D(translation=[0.2, 0.0, 0.8]))
    rec.set_time(1, 1.0)
    rec.log("/scene/bottle", rr.Transform3D(translation=[-8.0, 0.0, 0.03]))
    # an estimate just beyond the table's edge (within FRAME_SLACK of the 1 m box)
    rec.log("/perception/estimates", rr.Points3D([[0.6, 0.0, 0.8]]), static=True)
    rec.log("/perception/cloud", rr.Points3D([[-2.0, -2.0, 0.0], [0.3, 2.0, 0.7]]), static=True)
    rec.log("/perception/camera0", rr.Transform3D(translation=[3.0, 0.0, 1.5]), static=True)
    rec.log("/perception/camera0/image", rr.Pinhole(focal_length=50, width=64, height=48))
    # a camera over the table stays, but its depth image would be drawn as a cloud of the floor
    rec.log("/perception/camera1", rr.Transform3D(translation=[0.3, 0.0, 0.9]), static=True)
    rec.log("/perception/camera1/image", rr.Pinhole(focal_length=50, width=4, height=4))
    rec.log("/perception/camera1/image/depth", rr.DepthImage(np.full((4, 4), 900, np.uint16)))
    rec.close()
    (view,) = read_views(tmp_path / "r.rrd")
    assert view["name"] == "Scene"
    assert view["overrides"] == {
        "/perception/cloud": {"EntityBehavior:visible": [False]},
        "/perception/camera0/image": {"EntityBehavior:visible": [False]},
        "/perception/camera1/image/depth": {"EntityBehavior:visible": [False]},
    }
    # framed: the table, the estimate and the camera over it (x from -0.5 to 0.6, z from 0.68
    # to 0.9)
    np.testing.assert_allclose(view["eye"]["look_target"], [0.05, 0.0, 0.79], atol=1e-6)
    recorded = Recorded()
    recorded.add("/scene/table", "Boxes3D:centers", np.array([[0.0, 0.0, 0.7]]))
    recorded.add("/scene/table", "Boxes3D:half_sizes", np.array([[0.5, 0.3, 0.02]]))
    recorded.add("/perception/cloud", "Points3D:positions", np.array([[-2.0, -2.0, 0.0]]))
    (merged,) = layout.resolved(recorded)
    box, hidden = framing(merged, recorded)
    assert box is not None and hidden == ["/perception/cloud"]
    np.testing.assert_allclose(box[0], [-0.5, -0.3, 0.68])
    # the bottle's 8 m slide is its travel; the table, however large, never moved
    assert recorded.travel("/scene/table") == 0.0


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two short runs of one real config (the hand and its objects), seeds 1 and 2."""
    base = tmp_path_factory.mktemp("seeds")
    outs = []
    for seed in (1, 2):
        run = config.load(
            ROOT / "configs" / "robots_hand_bottle.yaml", ["loop.duration_s=0.3", f"seed={seed}"]
        )
        assert execute(run, base / f"seed-{seed}").exit_code == 0
        outs.append(base / f"seed-{seed}")
    return outs


def _chunk_rows(rrd: Path, store: Any = None) -> dict[str, int]:
    from rerun.chunk import RrdReader

    reader = RrdReader(str(rrd))
    rows: dict[str, int] = {}
    for chunk in reader.stream(store=store or reader.recordings()[0]).to_chunks():
        path = str(chunk.entity_path)
        rows[path] = rows.get(path, 0) + chunk.num_rows
    return rows


def test_several_runs_open_side_by_side_in_one_recording(two_seeds, tmp_path):
    """Each run's data moved under /runs/<id>/ (all of it), a column per run: the run's metrics
    summary as a text document over the same views as the run's own layout, framed alike."""
    from rerun.chunk import RrdReader

    from sparsectl.view import find_runs, write_review

    runs = find_runs([str(d) for d in two_seeds])
    regions = write_review(runs, tmp_path / "compare.rrd")
    rows = _chunk_rows(tmp_path / "compare.rrd")
    texts = {
        str(c.entity_path): c.to_record_batch().column("TextDocument:text").to_pylist()[0][0]
        for c in RrdReader(str(tmp_path / "compare.rrd")).stream().to_chunks()
        if str(c.entity_path).endswith("/summary")
    }
    views, containers, root = read_layout(tmp_path / "compare.rrd")
    # the root: one column per run, as wide as each other
    assert containers[root]["shares"] == [1.0, 1.0]

    def leaves(cid: str) -> set[str]:
        if cid not in containers:
            return {cid}
        return set().union(*(leaves(c) for c in containers[cid]["contents"]))

    for run, column in zip(runs, containers[root]["contents"], strict=True):
        prefix = f"/runs/{run.name}"
        own = {p: n for p, n in _chunk_rows(run.rrd).items() if p != "/__properties"}
        moved = {p[len(prefix) :]: n for p, n in rows.items() if p.startswith(prefix + "/")}
        assert moved.pop("/summary") == 1 and moved == own
        assert f"**ticks** {run.metrics['ticks']} · " in texts[f"{prefix}/summary"]

        mine = [v for v in views if v["id"] in leaves(column)]
        (doc,) = [v for v in mine if v["class"] == "TextDocument"]
        assert doc["name"] == run.name and doc["contents"] == [f"{prefix}/summary"]
        body = {v["name"]: v for v in mine if v is not doc}
        own_views = read_blueprint(run.rrd)
        assert set(body) == set(own_views)
        for name, v in body.items():
            assert v["class"] == own_views[name]["class"]
            assert v["contents"] == [prefix + q for q in own_views[name]["contents"]]
            assert v["origin"] == prefix
        # the same box framed, where the run's data now is (the prefix moves nothing)
        np.testing.assert_allclose(
            body["Scene"]["eye"]["look_target"], own_views["Scene"]["eye"]["look_target"], atol=1e-6
        )
    assert [r["run"] for r in regions if r["kind"] == "document"] == [r.name for r in runs]


def test_one_run_is_served_on_its_layout_before_its_data(two_seeds, tmp_path):
    """What `sparsectl view --web` serves for one run: its recording (the same rows) with the
    blueprint the recorder wrote at the end, but first in the file (the web viewer applies a
    blueprint once it has it whole)."""
    import re
    import subprocess
    import sys

    from sparsectl.view import find_runs, write_review

    (run,) = find_runs([str(two_seeds[0])])
    write_review([run], tmp_path / "review.rrd", compact=False)
    assert _chunk_rows(tmp_path / "review.rrd") == _chunk_rows(run.rrd)
    served, own = read_blueprint(tmp_path / "review.rrd"), read_blueprint(run.rrd)
    assert {n: {k: v[k] for k in v if k != "id"} for n, v in served.items()} == {
        n: {k: v[k] for k in v if k != "id"} for n, v in own.items()
    }
    rerun = Path(sys.executable).with_name("rerun")
    printed = subprocess.run(
        [str(rerun), "rrd", "print", str(tmp_path / "review.rrd")],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    paths = re.findall(r"^Chunk\(.*? - (/\S*) - ", printed, flags=re.M)
    blueprint = [k for k, p in enumerate(paths) if p.startswith(("/view/", "/container/"))]
    data = [k for k, p in enumerate(paths) if p.startswith(("/robot/", "/scene/"))]
    assert blueprint and data and max(blueprint) < min(data)
    # compacted (the default), the same rows in fewer chunks
    write_review([run], tmp_path / "compact.rrd")
    assert _chunk_rows(tmp_path / "compact.rrd") == _chunk_rows(run.rrd)


def test_a_series_of_one_or_two_samples_is_drawn_as_points(tmp_path):
    """A task's success logged once would be an invisible line: its view draws it as points;
    a series sampled every tick stays a line."""
    layout = Layout.compose([("grasp", [series("Task success", "success/**")])])
    rec = RunRecorder(tmp_path / "r.rrd", layout=layout)
    for k in range(5):
        rec.set_time(k, k / 10)
        rec.scalar("/grasp/success/every_tick", k % 2)
    rec.scalar("/grasp/success/once", 1.0)
    rec.close()
    import rerun as rr
    from rerun.chunk import RrdReader

    # the style is in the data (one message), not a blueprint override (three)
    assert not read_blueprint(tmp_path / "r.rrd")["Task success"].get("overrides")
    styled = {}
    for chunk in RrdReader(str(tmp_path / "r.rrd")).stream().to_chunks():
        if chunk.is_static:
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name.startswith("SeriesPoints:"):
                    styled[str(chunk.entity_path)] = batch.column(name).to_pylist()
    assert styled == {"/grasp/success/once": [[5.0]]}
    # a recording made without it (an older run's) gets the override from the layout
    recorded = Recorded()
    recorded.add("/grasp/success/once", "Scalars:scalars", np.array([1.0]))
    recorded.add("/grasp/success/every_tick", "Scalars:scalars", np.zeros(5))
    old = rr.RecordingStream("sparsectl")
    old.set_sinks(rr.FileSink(str(tmp_path / "old.rrd")))
    old.send_blueprint(layout.blueprint(recorded))
    old.disconnect()
    over = read_blueprint(tmp_path / "old.rrd")["Task success"]["overrides"]
    assert over == {"/grasp/success/once": {"SeriesPoints:marker_sizes": [5.0]}}


def test_ui_point_radii_give_no_scene_extent():
    """Negative radii are UI points (constant on screen): they must not widen the framed box
    (a Leap hand's tips drawn at -3 UI points would have framed a 3 m margin)."""
    rec = Recorded()
    rec.add("/input/hand/tips", "Points3D:positions", np.array([[0.0, 0.2, 0.0], [0.05, 0.2, 0.0]]))
    rec.add("/input/hand/tips", "Points3D:radii", np.array([-3.0]))
    assert rec.sizes.get("/input/hand/tips", {}) == {}
    rec.add("/input/hand/tips", "Points3D:radii", np.array([0.004]))
    assert rec.sizes["/input/hand/tips"] == {"radii": 0.004}
