"""The layout a run's recording opens on, composed from what its plugins contribute.

Each plugin class says which views show what it records (:meth:`sparsectl.plugin.Plugin.views`,
with a default per family); the pipeline composes them into one layout per run. Views that
share a kind and a name merge (the robot, the perception and the planner all draw into one
``Scene``; the embedder and the input into one ``Control space``). The blueprint itself is built
when the recording is closed, from what was recorded (:class:`Recorded`):

- a view whose queries match no recorded entity of a kind it can show is left out (no empty
  panels); a ``split`` series view becomes one view per recorded sub-tree;
- the 3D scene's eye is set from the recorded extent of the entities it frames, so that the
  robot and its objects are in the picture whatever the robot; what else it shows starts
  hidden when it would run out of the picture (:func:`framing`);
- a series of one or two samples is drawn as points (a line through them is invisible);
- glob styles (``by_label/*``) are expanded to the recorded entities (Rerun's overrides take
  exact paths only).

Several runs open side by side as one recording (:class:`Comparison`): each run's entities
under ``/runs/<id>``, a column per run with its metrics and its own views.

This module imports nothing heavy (plugin modules stay cheap to import): ``rerun`` is imported
only to build the blueprint.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

KINDS = {
    "3d": "Spatial3DView",
    "2d": "Spatial2DView",
    "image": "Spatial2DView",
    "series": "TimeSeriesView",
    "state": "TextLogView",
    "log": "TextLogView",
    "document": "TextDocumentView",
}
"""View kinds a plugin can contribute -> the Rerun view class that shows them."""

SHOWS = {
    "3d": {
        "Points3D",
        "Boxes3D",
        "Capsules3D",
        "Cylinders3D",
        "Ellipsoids3D",
        "Arrows3D",
        "LineStrips3D",
        "Mesh3D",
        "Asset3D",
        "Pinhole",
    },
    "2d": {"Points2D", "LineStrips2D", "Boxes2D", "Arrows2D"},
    "image": {"Image", "DepthImage", "SegmentationImage", "EncodedImage"},
    "series": {"Scalars"},
    "state": {"TextLog"},
    "log": {"TextLog"},
    "document": {"TextDocument"},
}
"""Which recorded archetypes give each kind of view something to show."""

FOV_DEG = 55.0
"""The vertical field of view the eye distance assumes (Rerun's own is not in its API). In the
screenshots of ``benchmarks/screenshots.py``, with 45 assumed the quickstart's scene filled
about 40 % of the view's height, with 70 the table's near edge ran out of the bottom of the
view (in the quickstart and semg_hand); 55 keeps it in with a margin."""

FRAME_SLACK = 0.25
"""How far (a share of the framed box's largest side) 3-D content the eye does not frame may
reach out of that box and still be drawn from the start: what reaches further (a camera's
point cloud of the whole floor, a pointing ray's spot on the horizon) would run out of the
view, so it starts hidden (one click on the eye in the view's entity list shows it)."""

FRAME_OUTLIER = 3.0
"""An entity the eye should frame that travelled more than this many times what the others
span together is left out of the frame (see :func:`framing`)."""

SCENE = "Scene"
CONTROL_SPACE = "Control space"
MAIN_SPATIAL = (SCENE, CONTROL_SPACE)
"""The spatial views that get the space; other spatial views (camera images, a device-frame
hand) share a row under them."""

RUNS_ENTITY = "/runs"
"""Where a comparison recording puts each run's entities: ``/runs/<id>/...``."""
SUMMARY_LEAF = "summary"
"""The text document of a run's headline metrics in a comparison: ``/runs/<id>/summary``."""

WINDOW_ASPECT = 1.6
"""Width / height of the viewer's window assumed to set the 3-D view's horizontal field of
view from its share of the window (a 16:9 window, less a margin for narrower ones)."""


@dataclass(frozen=True)
class Style:
    """How a view draws some of its entities (a Rerun visualizer override).

    ``query`` is an entity path or a one-level glob (``by_label/*``), relative to the plugin's
    root unless absolute. ``fields`` are the archetype's fields to override (radii below 0 are
    UI points, constant on screen whatever the zoom).
    ``trail_s`` shows the last seconds of ``sim_time`` instead of the latest row only
    (``math.inf``: everything up to the time cursor).
    """

    query: str
    archetype: str
    fields: Mapping[str, Any] = field(default_factory=dict)
    trail_s: float | None = None


@dataclass(frozen=True)
class View:
    """One view a plugin contributes. Paths are relative to the plugin's entity root unless
    they start with ``/``; ``**`` is the whole sub-tree, ``/*`` one level (styles only), a
    leading ``-`` excludes. ``unit`` (of a series) goes into the title; ``split`` makes one
    series view per recorded sub-tree (when the units are not known); ``frame`` (3D) lists
    the queries whose recorded extent the eye frames, ``eye`` the direction it looks from and
    ``up`` the world direction that is up on screen; ``origin`` is the space the view is in
    (an image view's camera: its ``Pinhole`` entity)."""

    kind: str
    name: str
    contents: tuple[str, ...]
    unit: str = ""
    split: bool = False
    frame: tuple[str, ...] = ()
    eye: tuple[float, float, float] = (1.0, -0.45, 0.6)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    styles: tuple[Style, ...] = ()
    origin: str = "/"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"view {self.name!r}: kind {self.kind!r} is not one of {list(KINDS)}")
        if not self.contents:
            raise ValueError(f"view {self.name!r}: no contents")

    @property
    def title(self) -> str:
        return f"{self.name} ({self.unit})" if self.unit else self.name

    def rooted(self, root: str) -> View:
        """The view with its relative paths made absolute under ``root``."""
        return replace(
            self,
            contents=tuple(_rooted(root, q) for q in self.contents),
            origin=_rooted(root, self.origin) if self.origin != "/" else "/",
            frame=tuple(_rooted(root, q) for q in self.frame),
            styles=tuple(replace(s, query=_rooted(root, s.query)) for s in self.styles),
        )

    def prefixed(self, prefix: str) -> View:
        """The view of the same (absolute) entities moved under ``prefix`` (a run's place in
        a comparison recording); its origin too, so a 3-D view's space is the run's."""
        return replace(
            self,
            contents=tuple(_prefixed(prefix, q) for q in self.contents),
            origin=_prefixed(prefix, self.origin),
            frame=tuple(_prefixed(prefix, q) for q in self.frame),
            styles=tuple(replace(s, query=_prefixed(prefix, s.query)) for s in self.styles),
        )


# ---------------------------------------------------------------- what plugins write


def scene(*contents: str, frame: Sequence[str] = (), eye: Sequence[float] | None = None) -> View:
    """A contribution to the run's 3D ``Scene`` (``frame``: what the eye must keep in view)."""
    extra = {"eye": tuple(float(v) for v in eye)} if eye is not None else {}
    return View("3d", SCENE, tuple(contents), frame=tuple(frame), **extra)  # type: ignore[arg-type]


def control_space(*contents: str, styles: Sequence[Style] = ()) -> View:
    """A contribution to the run's 2-D ``Control space``."""
    return View("2d", CONTROL_SPACE, tuple(contents), styles=tuple(styles))


def series(name: str, *contents: str, unit: str = "", split: bool = False) -> View:
    """A time-series view of the scalars at ``contents`` (one unit per view)."""
    return View("series", name, tuple(contents), unit=unit, split=split)


def image(name: str, camera: str, *contents: str) -> View:
    """A 2-D view of a camera's images and what is drawn on them (detections): ``camera`` is
    the entity of its ``Pinhole``, ``contents`` what to show there (default: all of it)."""
    return View("image", name, tuple(contents) or (f"{camera}/**",), origin=camera)


def state(name: str, *contents: str) -> View:
    """The state of a state machine, as its transitions (text rows)."""
    return View("state", name, tuple(contents))


def log(name: str, *contents: str) -> View:
    """A text-log view."""
    return View("log", name, tuple(contents))


def document(name: str, *contents: str) -> View:
    """A text document (a static summary)."""
    return View("document", name, tuple(contents))


# ---------------------------------------------------------------- entity queries


def _rooted(root: str, query: str) -> str:
    neg = query.startswith("-")
    q = query.lstrip("+-").strip()
    if not q.startswith("/"):
        q = root.rstrip("/") + ("/" + q if q else "")
    return ("- " if neg else "") + q


def _prefixed(prefix: str, query: str) -> str:
    neg = query.startswith("-")
    q = query.lstrip("+-").strip()
    q = prefix.rstrip("/") + (q if q != "/" else "")
    return ("- " if neg else "") + q


def matches(query: str, path: str) -> bool:
    """Whether entity ``path`` is selected by one query (``/a/**``, ``/a/*``, ``/a``)."""
    q = query.lstrip("+-").strip()
    if q.endswith("/**"):
        base = q[:-3]
        return path == base or path.startswith(base.rstrip("/") + "/") or base == ""
    if q.endswith("/*"):
        base = q[:-2]
        return path.startswith(base + "/") and "/" not in path[len(base) + 1 :]
    return path == q


def selected(queries: Iterable[str], path: str) -> bool:
    """Rerun's rule: the last matching query wins (``- /a/b`` after ``/a/**`` excludes)."""
    hit = False
    for q in queries:
        if matches(q, path):
            hit = not q.startswith("-")
    return hit


# ---------------------------------------------------------------- what was recorded

_POSITIONS = {
    "Points3D:positions",
    "Boxes3D:centers",
    "Capsules3D:translations",
    "Cylinders3D:centers",
    "Ellipsoids3D:centers",
    "Arrows3D:origins",
    "LineStrips3D:strips",
    "Transform3D:translation",
}
_SIZES = {
    "Boxes3D:half_sizes",
    "Ellipsoids3D:half_sizes",
    "Capsules3D:radii",
    "Capsules3D:lengths",
    "Cylinders3D:radii",
    "Cylinders3D:lengths",
    "Points3D:radii",
}
_COUNTED = "Scalars:scalars"
"""The component whose rows :class:`Recorded` counts (a series of one sample is invisible as a
line: :data:`SPARSE_ROWS`)."""
SPARSE_ROWS = 2
"""A series with at most this many samples is drawn as points (:func:`sparse_style`)."""


def sparse_style() -> Any:
    """How a sparse series is drawn: points of 5 UI points."""
    import rerun as rr

    return rr.SeriesPoints(marker_sizes=[5.0])


_ROTATIONS = {"Transform3D:quaternion", "Transform3D:mat3x3", "Transform3D:rotation_axis_angle"} | {
    f"{shape}:{rot}"
    for shape in ("Boxes3D", "Ellipsoids3D", "Capsules3D", "Cylinders3D")
    for rot in ("quaternions", "rotation_axis_angles")
}


def _floats(values: Any) -> np.ndarray:
    """A numpy array of the numbers in an Arrow array (nested lists flattened) or array-like."""
    flatten = getattr(values, "flatten", None)
    if flatten is not None and hasattr(values, "type"):  # pyarrow: unnest lists
        while hasattr(values, "flatten") and hasattr(values.type, "value_type"):
            values = values.flatten()
        return np.asarray(values.to_numpy(zero_copy_only=False), float)
    return np.asarray(values, float).reshape(-1)


class Recorded:
    """What a run recorded, as far as its layout cares: the archetypes at each entity, the
    extent of 3-D positions (entity-local, with sizes as a margin) and which transforms
    rotate. Fed by the recorder once per chunk of rows, not per row."""

    def __init__(self) -> None:
        self.archetypes: dict[str, set[str]] = {}
        self.lo: dict[str, np.ndarray] = {}
        self.hi: dict[str, np.ndarray] = {}
        self.sizes: dict[str, dict[str, float]] = {}
        self.half: dict[str, np.ndarray] = {}
        self.rotates: set[str] = set()
        self.rows: dict[str, int] = {}

    @staticmethod
    def wants(component: str) -> bool:
        """Whether :meth:`add` reads the values of ``component`` (the rest: only its name)."""
        return (
            component in _POSITIONS
            or component in _SIZES
            or component in _ROTATIONS
            or component == _COUNTED
        )

    def add(self, path: str, component: str, values: Any = None) -> None:
        """Rows of ``component`` (``"Points3D:positions"``) at ``path``; ``values`` for the
        components that tell extents (positions, sizes, rotations), else may be None."""
        arch = component.split(":", 1)[0]
        self.archetypes.setdefault(path, set()).add(arch)
        if arch == "Pinhole" and path not in self.lo:
            # a camera is drawn (its frustum, its images) at the origin of its entity's frame
            self.lo[path], self.hi[path] = np.zeros(3), np.zeros(3)
        if values is None or not self.wants(component):
            return
        if component == _COUNTED:  # one row per entry (the recorder's and the file's columns)
            self.rows[path] = self.rows.get(path, 0) + len(values)
            return
        a = _floats(values)
        a = a[np.isfinite(a)]
        if component.endswith(":radii"):
            a = a[a >= 0]  # negative radii are UI points: constant on screen, no size in the scene
        if not a.size:
            return
        if component in _POSITIONS:
            xyz = a.reshape(-1, 3)
            lo, hi = xyz.min(0), xyz.max(0)
            if path in self.lo:
                lo, hi = np.minimum(lo, self.lo[path]), np.maximum(hi, self.hi[path])
            self.lo[path], self.hi[path] = lo, hi
        elif component in _SIZES:
            if component.endswith("half_sizes"):  # per axis, and the half diagonal
                halves = np.abs(a.reshape(-1, 3))
                self.half[path] = np.maximum(self.half.get(path, np.zeros(3)), halves.max(0))
                size = float(np.linalg.norm(halves, axis=1).max())
            else:
                size = float(np.abs(a).max())
            sizes = self.sizes.setdefault(path, {})
            key = component.split(":", 1)[1]
            sizes[key] = max(sizes.get(key, 0.0), size)
        elif component.endswith(("quaternion", "quaternions")):
            q = a.reshape(-1, 4)
            if np.any(np.abs(np.abs(q[:, 3]) - 1.0) > 1e-6):
                self.rotates.add(path)
        else:
            self.rotates.add(path)

    def prefixed(self, prefix: str) -> Recorded:
        """The same record with every entity moved under ``prefix`` (see :meth:`View.prefixed`)."""
        out = Recorded()
        p = prefix.rstrip("/")
        for name in ("archetypes", "lo", "hi", "sizes", "half", "rows"):
            setattr(out, name, {p + k: v for k, v in getattr(self, name).items()})
        out.rotates = {p + k for k in self.rotates}
        return out

    def merge(self, other: Recorded) -> None:
        """Add the record of other entities (another run's, prefixed) to this one."""
        for name in ("archetypes", "lo", "hi", "sizes", "half", "rows"):
            getattr(self, name).update(getattr(other, name))
        self.rotates |= other.rotates

    def paths(self, kind: str) -> list[str]:
        """Recorded entities that a view of ``kind`` can show."""
        shows = SHOWS[kind]
        return sorted(p for p, a in self.archetypes.items() if a & shows)

    def sparse_series(self) -> list[str]:
        """Series of at most :data:`SPARSE_ROWS` samples not yet styled as points (a line
        through one or two samples is (almost) nothing on screen)."""
        return [
            p
            for p in self.paths("series")
            if 0 < self.rows.get(p, 0) <= SPARSE_ROWS and "SeriesPoints" not in self.archetypes[p]
        ]

    def extent(self, queries: Sequence[str]) -> tuple[np.ndarray, np.ndarray] | None:
        """World-space box of the 3-D content at the entities ``queries`` select, over the
        whole run (the robot where it went, the objects where they were moved).

        An entity's local extent is shifted by the range of its ancestors' translations. A
        shape that never rotates (itself or through an ancestor) counts with its half sizes
        per axis, one that does with the ball that holds it in any orientation (loose, never
        too small).
        """
        chosen = [p for p in sorted(set(self.lo) | set(self.sizes)) if selected(queries, p)]
        lo_all: np.ndarray | None = None
        hi_all: np.ndarray | None = None
        zero = np.zeros(3)
        for path in chosen:
            ancestors = _ancestors(path)
            turned = any(a in self.rotates for a in ancestors)
            lo, hi = self.lo.get(path, zero), self.hi.get(path, zero)
            radius = self._radius(path)
            if turned:  # any orientation: the ball around the local origin that holds it all
                r = float(np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi)))) + radius
                lo, hi = np.full(3, -r), np.full(3, r)
            else:
                pad: Any = radius
                if path in self.half and path not in self.rotates:
                    pad = np.maximum(self.half[path], self._radius(path, halves=False))
                # sizes without positions (a shape under its transform) centre on the origin
                lo, hi = lo - pad, hi + pad
            for a in ancestors:
                if a in self.lo and "Transform3D" in self.archetypes.get(a, set()):
                    lo, hi = lo + self.lo[a], hi + self.hi[a]
            lo_all = lo if lo_all is None else np.minimum(lo_all, lo)
            hi_all = hi if hi_all is None else np.maximum(hi_all, hi)
        if lo_all is None or hi_all is None:
            return None
        return lo_all, hi_all

    def travel(self, path: str) -> float:
        """How far the entity's positions ranged over the run, its ancestors' moves included
        (the largest side of that range; sizes not counted: a table that never moved, 0)."""
        rng = self.hi[path] - self.lo[path] if path in self.lo else np.zeros(3)
        for a in _ancestors(path):
            if a in self.lo and "Transform3D" in self.archetypes.get(a, set()):
                rng = rng + (self.hi[a] - self.lo[a])
        return float(np.max(rng))

    def _radius(self, path: str, halves: bool = True) -> float:
        """The radius of a ball around each position that holds its shape in any rotation: a
        capsule is placed by its start point, a cylinder by its centre (``halves``: count the
        half sizes too)."""
        s = self.sizes.get(path, {})
        half = s.get("half_sizes", 0.0) if halves else 0.0
        radius, length = s.get("radii", 0.0), s.get("lengths", 0.0)
        if path in self.archetypes and "Capsules3D" in self.archetypes[path]:
            return length + radius
        return max(half, math.hypot(length / 2, radius))


def _ancestors(path: str) -> list[str]:
    parts = path.strip("/").split("/")
    return ["/" + "/".join(parts[:k]) for k in range(1, len(parts))]


def eye_for(
    lo: np.ndarray,
    hi: np.ndarray,
    direction: Sequence[float],
    aspect: float = 1.0,
    up: Sequence[float] = (0.0, 0.0, 1.0),
) -> dict[str, Any]:
    """Where an orbital eye looks from so that the box ``lo``-``hi`` fills the view: at the
    box's centre, from ``direction``, ``up`` up on screen, at the least distance at which
    every corner of the box is inside a pinhole view of :data:`FOV_DEG` vertically and
    ``aspect`` times as wide."""
    centre = (lo + hi) / 2
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    up_w = np.asarray(up, float)
    right = np.cross(up_w, d)
    right /= np.linalg.norm(right)
    up_v = np.cross(d, right)
    half = (hi - lo) / 2
    corners = centre + half * np.array(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    )
    rel = corners - centre
    tan_v = math.tan(math.radians(FOV_DEG / 2))
    # a corner at depth rel.d (towards the eye) needs the eye lateral / tan beyond it
    need = np.maximum(np.abs(rel @ up_v) / tan_v, np.abs(rel @ right) / (tan_v * aspect))
    distance = float(np.max(rel @ d + need))
    distance = max(distance, 0.1)
    return {
        "position": (centre + d * distance).tolist(),
        "look_target": centre.tolist(),
        "eye_up": up_w.tolist(),
    }


def framing(v: View, recorded: Recorded) -> tuple[tuple[np.ndarray, np.ndarray] | None, list[str]]:
    """The box a 3-D view's eye frames and the entities it starts with hidden.

    The box holds the recorded extent of each entity the view's ``frame`` queries select (all
    its contents when it names none) but one that travelled more than :data:`FRAME_OUTLIER`
    times what the others span together: an object knocked off the table and across the floor
    is drawn where it went, but the eye stays on the robot and the table. Every other 3-D entity
    the view shows counts in the box when it stays within :data:`FRAME_SLACK` of it; one that
    reaches further is hidden at first, so that what the view draws is inside it (the
    reviewer can show it from the view's entities). So is a depth image under a camera: a
    3-D view draws it as the cloud of everything the camera saw, the floor as far as it
    reaches (its 2-D view shows it).
    """
    framed = v.frame or v.contents
    shown = [p for p in recorded.paths(v.kind) if selected(v.contents, p) or selected(framed, p)]
    extents = {p: e for p in shown if (e := recorded.extent([p])) is not None}
    core = {p: e for p, e in extents.items() if selected(framed, p)}

    kept = [
        e
        for p, e in core.items()
        if len(core) == 1
        or recorded.travel(p) <= FRAME_OUTLIER * _span(_union(f for q, f in core.items() if q != p))
    ]
    if not kept:
        kept = list(core.values())
    if not kept:
        return None, []
    box = _union(kept)
    out = box
    hidden = [
        p
        for p, archetypes in sorted(recorded.archetypes.items())
        if "DepthImage" in archetypes and selected(v.contents, p)
    ]
    for path, e in extents.items():
        if path in core:
            continue
        if _within(e, box):
            out = _union([out, e])
        else:
            hidden.append(path)
    return out, hidden


def _span(box: tuple[np.ndarray, np.ndarray]) -> float:
    return float(np.max(box[1] - box[0]))


def _union(boxes: Iterable[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    los, his = zip(*boxes, strict=True)
    return np.min(los, axis=0), np.max(his, axis=0)


def _within(e: tuple[np.ndarray, np.ndarray], box: tuple[np.ndarray, np.ndarray]) -> bool:
    """Whether extent ``e`` stays within :data:`FRAME_SLACK` of ``box``."""
    slack = FRAME_SLACK * _span(box)
    return bool(np.all(e[0] >= box[0] - slack) and np.all(e[1] <= box[1] + slack))


# ---------------------------------------------------------------- the layout


class Layout:
    """The views of one run, merged by kind and name, in the order they were contributed."""

    def __init__(self, views: Iterable[View]) -> None:
        merged: dict[tuple[str, str], View] = {}
        for v in views:
            key = (v.kind, v.name)
            old = merged.get(key)
            if old is None:
                merged[key] = v
                continue
            merged[key] = replace(
                old,
                contents=old.contents + tuple(q for q in v.contents if q not in old.contents),
                frame=old.frame + tuple(q for q in v.frame if q not in old.frame),
                styles=old.styles + v.styles,
                unit=old.unit or v.unit,
            )
        self.views = list(merged.values())

    @classmethod
    def compose(cls, contributions: Iterable[tuple[str, Sequence[View]]]) -> Layout:
        """The layout of a run from each slot's views (slot, views), plus the framework's own:
        the loop's tick time and every text log as ``Events``."""
        from sparsectl.recording import METRICS_ENTITY, SLOT_ENTITY

        views: list[View] = []
        for slot, vs in contributions:
            root = SLOT_ENTITY[slot]
            views += [v.rooted(root) for v in vs]
        views.append(series("Loop tick", f"{METRICS_ENTITY}/**", unit="ms"))
        views.append(log("Events", "/**"))
        return cls(views)

    @classmethod
    def for_slots(cls, slots: Iterable[str]) -> Layout:
        """The family defaults of the slots (no plugin classes at hand)."""
        from sparsectl.plugin import FAMILIES, PluginConfig

        return cls.compose(
            (slot, FAMILIES[slot].views(PluginConfig(type="")))
            for slot in slots
            if slot in FAMILIES
        )

    @classmethod
    def for_run(cls, run: Any, registry: Any = None) -> Layout:
        """The layout of a validated config: each configured plugin's :meth:`views`."""
        from sparsectl.registry import GROUPS
        from sparsectl.registry import registry as default_registry

        reg = registry or default_registry
        order = ("dataset", "embedder", "robot", "perception", "input", "grasp")
        sections = run.slots()
        return cls.compose(
            (slot, reg.get(GROUPS[slot], sections[slot].type).views(sections[slot]))
            for slot in order
            if slot in sections
        )

    # -------------------------------------------------------------- resolving

    def resolved(self, recorded: Recorded | None) -> list[View]:
        """The views that have something to show (all of them when nothing is known yet),
        split series expanded to one view per recorded sub-tree."""
        if recorded is None:
            return list(self.views)
        out: list[View] = []
        for v in self.views:
            paths = [p for p in recorded.paths(v.kind) if selected(v.contents, p)]
            if not paths:
                continue
            if v.kind == "series" and v.split:
                out += _split(v, paths)
            else:
                out.append(v)
        return out

    def arrangement(self, recorded: Recorded | None = None) -> Any:
        """The layout as a tree: ``(direction, shares, children)`` with direction ``"h"``
        (side by side) or ``"v"`` (stacked), leaves are :class:`View` s. Spatial views on the
        left (the 3D scene and the control space stacked, camera images and the like in a
        row under them), signals (series grouped by unit, two columns when there are many)
        then states and events on the right."""
        views = self.resolved(recorded)
        spatial = _spatial(views)
        plots = [v for v in views if v.kind == "series"]
        texts = [v for v in views if v.kind in ("state", "log", "document")]
        right: list[Any] = []
        if len(plots) >= 4:
            right.append(_grid(plots, 2))
        elif plots:
            right.append(("v", [1] * len(plots), plots))
        if texts:
            right.append(("h", [1] * len(texts), texts))
        columns: list[Any] = []
        if spatial is not None:
            columns.append(spatial)
        if right:
            columns.append(("v", [3, 1] if plots and texts else [1] * len(right), right))
        return ("h", [3, 2] if len(columns) == 2 else [1] * len(columns), columns)

    def column(self, recorded: Recorded | None = None) -> Any:
        """The layout as a narrow column (one run of several side by side): the spatial
        views, then the series in two columns, then the texts, stacked."""
        views = self.resolved(recorded)
        spatial = _spatial(views, stacked=False)
        plots = [v for v in views if v.kind == "series"]
        texts = [v for v in views if v.kind in ("state", "log", "document")]
        rows: list[Any] = []
        shares: list[float] = []
        if spatial is not None:
            rows.append(spatial)
            shares.append(4)
        if plots:
            rows.append(_grid(plots, 2) if len(plots) > 1 else plots[0])
            shares.append(4)
        if texts:
            rows.append(("h", [1] * len(texts), texts))
            shares.append(2)
        return ("v", shares, rows)

    def blueprint(self, recorded: Recorded | None = None, *, timeline: str = "sim_time") -> Any:
        """The Rerun blueprint of :meth:`arrangement`. The side panels start collapsed and
        the time panel compact, so the views get the window (the top bar opens them)."""
        return _blueprint(self.arrangement(recorded), recorded, timeline)

    def regions(self, recorded: Recorded | None = None) -> list[dict[str, Any]]:
        """Where each view lands in the viewport, as fractions ``(x0, y0, x1, y1)`` of it
        (containers share their space by their shares, as the viewer does): what the
        screenshot checks look at."""
        return [_region(v, box) for v, box in _place(self.arrangement(recorded))]

    def describe(self, recorded: Recorded | None = None) -> dict[str, str]:
        """Title -> Rerun view class of the views the blueprint would hold."""
        return {v.title: KINDS[v.kind] for v in self.resolved(recorded)}


class Comparison:
    """Several runs side by side in one recording (the viewer shows one recording at a time).

    Each run's entities are moved under ``/runs/<id>`` (:data:`RUNS_ENTITY`); the layout has
    a column per run, in the order given: the run's headline metrics (a text document at
    ``/runs/<id>/summary``, titled with the run's name) over the run's own views
    (:meth:`Layout.column`), so that runs of one config get the same views in the same
    places, and one time cursor (``sim_time``) moves them all.
    """

    def __init__(self, runs: Sequence[tuple[str, Layout, Recorded | None]]) -> None:
        self.ids = _unique_ids([name for name, _, _ in runs])
        self.recorded = Recorded()
        self.columns: list[Any] = []
        for (name, layout, recorded), rid in zip(runs, self.ids, strict=True):
            prefix = self.prefix(rid)
            moved = recorded.prefixed(prefix) if recorded is not None else None
            if moved is not None:
                self.recorded.merge(moved)
            views = [v.prefixed(prefix) for v in layout.resolved(recorded)]
            summary = document(name, f"{prefix}/{SUMMARY_LEAF}")
            body = Layout(views).column(moved)
            self.columns.append(("v", [2, 8], [summary, body]))

    @staticmethod
    def prefix(run_id: str) -> str:
        return f"{RUNS_ENTITY}/{run_id}"

    def arrangement(self) -> Any:
        return ("h", [1] * len(self.columns), self.columns)

    def blueprint(self, *, timeline: str = "sim_time") -> Any:
        return _blueprint(self.arrangement(), self.recorded, timeline)

    def regions(self) -> list[dict[str, Any]]:
        """As :meth:`Layout.regions`, each with the ``run`` (its id) its column shows."""
        leaves = _place(self.arrangement())  # column by column, in order
        out: list[dict[str, Any]] = []
        for rid, col in zip(self.ids, self.columns, strict=True):
            n = len(_place(col))
            out += [{**_region(v, box), "run": rid} for v, box in leaves[len(out) : len(out) + n]]
        return out


def _unique_ids(names: Sequence[str]) -> list[str]:
    """Entity-path-safe, distinct ids for the runs' names (``a``, ``a-2`` for a repeat)."""
    ids: list[str] = []
    for name in names:
        base = "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "run"
        rid, k = base, 1
        while rid in ids:
            k += 1
            rid = f"{base}-{k}"
        ids.append(rid)
    return ids


def _spatial(views: Sequence[View], stacked: bool = True) -> Any:
    """The spatial views as a tree: the main ones (:data:`MAIN_SPATIAL`) stacked (side by
    side when not ``stacked``), the others in a row under them with half their height."""
    spatial = [v for v in views if v.kind in ("3d", "2d", "image")]
    main = [v for v in spatial if v.name in MAIN_SPATIAL]
    aside = [v for v in spatial if v.name not in MAIN_SPATIAL]
    parts: list[Any] = []
    if main:
        parts.append(("v" if stacked else "h", [1] * len(main), main))
    if aside:
        parts.append(("h", [1] * len(aside), aside))
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    return ("v", [2 * len(main) if stacked else 2, 1], parts)


def _grid(views: Sequence[View], ncols: int) -> Any:
    """Views in ``ncols`` columns, filled row by row."""
    cols = [list(views[k::ncols]) for k in range(ncols)]
    return ("h", [1] * ncols, [("v", [1] * len(c), c) for c in cols if c])


def _place(
    node: Any, box: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)
) -> list[tuple[View, tuple[float, float, float, float]]]:
    """Each leaf view of a layout tree with its box in the viewport (fractions)."""
    if isinstance(node, View):
        return [(node, box)]
    direction, shares, children = node
    x0, y0, x1, y1 = box
    total = float(sum(shares)) or 1.0
    at = 0.0
    out = []
    for share, child in zip(shares, children, strict=True):
        lo, hi = at / total, (at + share) / total
        at += share
        if direction == "h":
            out += _place(child, (x0 + (x1 - x0) * lo, y0, x0 + (x1 - x0) * hi, y1))
        else:
            out += _place(child, (x0, y0 + (y1 - y0) * lo, x1, y0 + (y1 - y0) * hi))
    return out


def _region(v: View, box: tuple[float, float, float, float]) -> dict[str, Any]:
    return {"title": v.title, "kind": v.kind, "box": box}


def _blueprint(tree: Any, recorded: Recorded | None, timeline: str) -> Any:
    """The Rerun blueprint of a layout tree; a 3-D view's eye is framed for its box's shape."""
    import rerun.blueprint as rrb

    aspects = {
        id(v): WINDOW_ASPECT * (x1 - x0) / max(y1 - y0, 1e-6)
        for v, (x0, y0, x1, y1) in _place(tree)
    }

    def build(node: Any) -> Any:
        if isinstance(node, View):
            return _rerun_view(node, recorded, aspects[id(node)])
        direction, shares, children = node
        if direction == "h":
            return rrb.Horizontal(*map(build, children), column_shares=shares)
        return rrb.Vertical(*map(build, children), row_shares=shares)

    return rrb.Blueprint(
        build(tree),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=timeline, state="collapsed"),
        auto_views=False,
    )


def _split(v: View, paths: Sequence[str]) -> list[View]:
    """One series view per first-level sub-tree under the view's common root."""
    roots = [q.lstrip("+").strip()[:-3] for q in v.contents if q.endswith("/**")]
    groups: dict[str, list[str]] = {}
    for p in paths:
        base = next((r for r in roots if p.startswith(r.rstrip("/") + "/")), "")
        rest = p[len(base) :].strip("/").split("/")
        key = f"{base.rstrip('/')}/{rest[0]}" if base else p
        groups.setdefault(key, []).append(p)
    return [
        replace(
            v,
            name=f"{v.name}: {key.rsplit('/', 1)[-1]}",
            contents=(f"{key}/**" if any(p != key for p in ps) else key,),
            split=False,
        )
        for key, ps in groups.items()
    ]


def _expand(query: str, recorded: Recorded | None) -> list[str]:
    q = query.lstrip("+").strip()
    if "*" not in q:
        return [q]
    if recorded is None:
        return []
    return [p for p in sorted(recorded.archetypes) if matches(q, p)]


def _rerun_view(v: View, recorded: Recorded | None, aspect: float = 1.0) -> Any:
    import rerun as rr
    import rerun.blueprint as rrb

    overrides: dict[str, list[Any]] = {}
    for s in v.styles:
        arch = getattr(rr, s.archetype)
        for path in _expand(s.query, recorded):
            fields = dict(s.fields)
            items = overrides.setdefault(path, [])
            if fields:
                items.append(arch.from_fields(**fields))
            if s.trail_s is not None:
                start = (
                    rrb.TimeRangeBoundary.infinite()
                    if math.isinf(s.trail_s)
                    else rrb.TimeRangeBoundary.cursor_relative(seconds=-s.trail_s)
                )
                items.append(
                    rrb.VisibleTimeRanges(
                        timeline="sim_time",
                        start=start,
                        end=rrb.TimeRangeBoundary.cursor_relative(),
                    )
                )
    extent, hidden = framing(v, recorded) if v.kind == "3d" and recorded is not None else (None, [])
    for path in hidden:
        overrides.setdefault(path, []).append(rrb.EntityBehavior(visible=False))
    if v.kind == "series" and recorded is not None:
        # a run's recorder styles its sparse series as points in the data (RunRecorder.close);
        # a recording made before that gets the style here
        for path in recorded.sparse_series():
            if selected(v.contents, path):
                overrides.setdefault(path, []).append(sparse_style())
    common: dict[str, Any] = {"name": v.title, "origin": v.origin, "contents": list(v.contents)}
    if overrides:
        common["overrides"] = overrides
    if v.kind == "3d":
        eye = (
            rrb.EyeControls3D(**eye_for(*extent, v.eye, aspect, v.up))
            if extent is not None
            else None
        )
        # no floor grid: the table is the ground, and the content's extent stays measurable
        return rrb.Spatial3DView(
            **common,
            eye_controls=eye,
            line_grid=rrb.LineGrid3D(visible=False),
            background=rrb.Background(kind="SolidColor", color=[250, 250, 250]),
        )
    if v.kind in ("2d", "image"):
        return rrb.Spatial2DView(**common)
    if v.kind == "series":
        # the viewer shows a plot's legend by default: an explicit PlotLegend would be one more
        # blueprint message per plot, and every message delays the web viewer's first frame
        # (docs/review.md)
        return rrb.TimeSeriesView(**common)
    if v.kind == "document":
        return rrb.TextDocumentView(**common)
    return rrb.TextLogView(**common)
