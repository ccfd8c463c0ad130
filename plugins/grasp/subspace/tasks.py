"""Grasp tasks of sparse control and named poses of a training set.

A :class:`Task` says what one trial is: which scene object, where the wrist goes (the user only
controls the fingers, as in seed 000), which named training poses the person shapes the hand to
(``preshape`` then ``target``) and when the grasp counts as a success. :data:`DEFAULT_TASKS` are
seed 000's two experiments: a power grasp of the water bottle and a thumb-index precision grasp
of the eraser.

Named poses
-----------
A name selects frames of the training data by motion label and, optionally, phase:
``"power"`` (every frame labelled power), ``"power/hold"`` (its hold phase, from
``PoseSequence.meta['phase']``). :func:`named_frames` returns their indices among the *valid*
frames (the rows the embedder was fitted on), :func:`named_control_point` the medoid of their
embedded points (a point that really lies in the data, also for a curved cluster).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sparsectl.types import FloatArray, PoseSequence

__all__ = [
    "FINGER_NAMES",
    "WristPlacement",
    "HandApproach",
    "enclosure_point",
    "SuccessCondition",
    "Task",
    "DEFAULT_TASKS",
    "named_frames",
    "named_control_point",
    "named_pose",
    "known_names",
    "medoid",
]

Vec3 = tuple[float, float, float]

FINGER_NAMES = ("thumb", "index", "middle", "ring")
"""The hand's digits, in the order of the fingertip features and of the robot's fingertip IK."""


class WristPlacement(BaseModel):
    """Where the hand goes for a task: a hand-frame point placed on the object's centre.

    The wrist moves on a minimum-jerk path from where it is, up to ``clearance`` above the grasp
    pose, across, and down to the approach pose ``grasp + approach`` (``transit_s``); then
    straight to the grasp pose (``approach_s``).
    """

    model_config = ConfigDict(extra="forbid")

    grasp_point: Vec3 | Literal["pinch", "enclosure"] = Field(
        "pinch",
        description="Point in the hand frame (m) put on the object's centre, or computed from "
        "the task's target pose: 'pinch' (the mean of the success fingers' tips) or "
        "'enclosure' (the centre of the largest disc the palm and digits enclose in the "
        "flexion plane, for wrapping an object whose axis runs along the hand's y).",
    )
    offset: Vec3 = Field(
        (0.0, 0.0, 0.0),
        description="Added to the (given or computed) grasp point (m, hand frame): moves the "
        "object that far along the hand's axes.",
    )
    rpy: Vec3 = Field(
        (0.0, 0.0, 0.0),
        description="Hand orientation in the world, roll-pitch-yaw (rad); (pi/2, 0, 0) puts the "
        "palm vertical, facing +y; (0, 0, 0) palm down.",
    )
    approach: Vec3 = Field(
        (0.0, 0.0, 0.08),
        description="Where the final straight approach starts, relative to the grasp pose (m, "
        "world): above it for a grasp from the top, beside it for one from the side.",
    )
    clearance: float = Field(
        0.15,
        ge=0.0,
        le=1.0,
        description="The transit goes this far above the grasp pose (m) before it comes down "
        "to the approach pose, so that the hand does not sweep through the scene.",
    )
    transit_s: float = Field(0.8, gt=0, le=10, description="Time to reach the approach pose (s).")
    approach_s: float = Field(1.0, gt=0, le=10, description="Time of the descent (s).")


class HandApproach(BaseModel):
    """What the fingers do while the wrist moves to the object."""

    model_config = ConfigDict(extra="forbid")

    hand: Literal["user", "open", "pinch-open"] = Field(
        "user",
        description="'user': the cursor drives the fingers all the time; 'open': the planner "
        "holds the hand open (all joints at `open_joints`, others 0) until the grasp pose; "
        "'pinch-open': it holds the target pose with the thumb and index tips `open_gap` "
        "apart along the pinch axis, so that the pinch closes from both sides at once.",
    )
    open_gap: float = Field(
        0.05, gt=0.0, le=0.15, description="'pinch-open': thumb-index tip distance (m)."
    )
    open_joints: dict[str, float] = Field(
        default_factory=dict, description="Joint angles (rad) of the open hand by name."
    )
    thumb: Literal["open", "target"] = Field(
        "open",
        description="The thumb of the open hand: 'open' (as open_joints) or 'target' (already "
        "where the target pose puts it: opposed before the fingers wrap, as people do).",
    )


class SuccessCondition(BaseModel):
    """When to lift and what counts as a success.

    The planner lifts once ``min_fingers`` of ``fingers`` touch the object with a total normal
    force of at least ``min_force_n`` for ``settle_s``. Success is the robot's grasp monitor
    rule: the object rose ``lift_m`` above its rest height and then stayed up ``hold_s`` moving
    less than ``slip_m`` relative to the hand.
    """

    model_config = ConfigDict(extra="forbid")

    fingers: list[Literal["thumb", "index", "middle", "ring"]] = Field(
        default_factory=lambda: ["thumb", "index", "middle", "ring"],  # type: ignore[arg-type]
        min_length=1,
        description="Fingers whose contact with the object counts.",
    )
    min_fingers: int = Field(3, ge=1, le=4, description="How many of them must touch.")
    min_force_n: float = Field(
        2.0, ge=0, description="Least total normal force on the object before lifting (N)."
    )
    settle_s: float = Field(0.3, ge=0, le=5, description="Contact held this long first (s).")
    lift_height: float = Field(
        0.10, gt=0, le=0.5, description="How far the wrist is raised once grasped (m)."
    )
    lift_s: float = Field(1.0, gt=0, le=10, description="Time of the lift (s).")
    grip_s: float = Field(
        0.0,
        ge=0,
        le=5,
        description="Once grasped, the wrist waits this long before it rises, while the grip "
        "reflex (squeeze_rad) closes the fingers on the object (s).",
    )
    lift_m: float = Field(0.05, gt=0, le=0.5, description="Success: least lift of the object (m).")
    hold_s: float = Field(2.0, gt=0, le=30, description="Success: time held up (s).")
    slip_m: float = Field(
        0.01, gt=0, le=0.2, description="Success: largest drift relative to the hand (m)."
    )


class Task(BaseModel):
    """One trial: object, wrist placement, the poses the user aims for, success rule."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, description="Task name (reports, recording).")
    object: str = Field(min_length=1, description="Scene object label to grasp.")
    preshape: str | None = Field(
        None, description="Named pose to hold while the hand approaches (e.g. 'idle')."
    )
    target: str = Field(
        min_length=1, description="Named pose that closes the grasp (e.g. 'power/hold')."
    )
    wrist: WristPlacement = Field(
        default_factory=WristPlacement, description="Where the wrist goes."
    )
    approach: HandApproach = Field(
        default_factory=HandApproach, description="The fingers during transit and approach."
    )
    success: SuccessCondition = Field(
        default_factory=SuccessCondition, description="When to lift; what a success is."
    )
    timeout_s: float = Field(
        15.0, gt=0, le=600, description="The trial fails when not over after this long (s)."
    )
    squeeze_rad: float | None = Field(
        None,
        ge=0.0,
        le=1.0,
        description="Grip reflex of this task (rad); null: the planner's squeeze_rad. A pinch "
        "wants 0: flexing thumb and index further moves their tips along arcs, not together.",
    )
    pinch: bool = Field(
        False,
        description="A thumb-index pinch: while the task runs the thumb and index tips stay on "
        "the hand's pinch line (the retargeting's pinch weight held at 1), as far apart as the "
        "person's thumb-index aperture says. The person opens and closes the pinch; the hand's "
        "geometry decides where it closes. Without it the two close along their own arcs and "
        "the thumb rides over a small object's top edge instead of meeting its side.",
    )


DEFAULT_TASKS: tuple[Task, ...] = (
    Task(
        name="power-bottle",
        object="water_bottle",
        # the hand is held open on the way (below), so the person can already go to the grasp
        # pose: the fingers then close straight from open to it
        preshape=None,
        target="power/hold",
        # palm vertical, the bottle 115 mm along the fingers and 53 mm in front of the palm
        # (the placement the robot's scripted power grasp holds with)
        # palm vertical; the bottle's axis runs along the hand's y, so the open hand (thumb
        # opposed and straight) comes down over the bottle like a ring over a post. The point:
        # the middle of the region where closing to the retargeted power/hold pose lifted
        # and held the bottle in a 4 x 3 grid search (docs/sparse-control.md)
        wrist=WristPlacement(
            grasp_point=(0.14, 0.013, -0.062),
            rpy=(math.pi / 2, 0.0, 0.0),
            approach=(0.0, 0.0, 0.2),
            approach_s=1.2,
        ),
        approach=HandApproach(hand="open", open_joints={"thumb_opp": math.pi / 2}),
        # the thumb and one finger pressing with 5 N are enough to start the lift: the grip
        # reflex then closes the rest (with 3 fingers required, 3 of 10 simulated users timed
        # out waiting while the middle finger stayed off the bottle)
        # the grip reflex closes for 0.3 s before the lift: lifting while it tightened let the
        # bottle settle about 1 cm in the hand (the slip limit) for 1 of 10 users at 120 Hz
        success=SuccessCondition(min_fingers=2, min_force_n=5.0, grip_s=0.3),
    ),
    Task(
        name="precision-eraser",
        object="eraser",
        preshape="precision-index/approach",
        target="precision-index/hold",
        wrist=WristPlacement(grasp_point="pinch", rpy=(0.0, 0.0, 0.0), approach=(0.0, 0.0, 0.08)),
        success=SuccessCondition(fingers=["thumb", "index"], min_fingers=2, min_force_n=1.0),
        squeeze_rad=0.0,
        pinch=True,
    ),
)


# --------------------------------------------------------------------------- named poses


def _valid(data: PoseSequence) -> np.ndarray:
    return np.asarray(data.mask, bool)


def known_names(data: PoseSequence) -> list[str]:
    """Every name :func:`named_frames` accepts for this data (labels and label/phase)."""
    mask = _valid(data)
    labels = np.asarray(data.labels)[mask]
    names = {str(x) for x in labels if x} | {"most-closed", "most-open", "frame:N"}
    phase = data.meta.get("phase")
    if phase is not None:
        ph = np.asarray(phase).astype(str)[mask]
        names |= {f"{a}/{b}" for a, b in zip(labels, ph, strict=True) if a and b}
    return sorted(names)


def named_frames(data: PoseSequence, name: str) -> np.ndarray:
    """Indices (among the valid frames) of the frames a pose name selects.

    Names: a motion label (``power``), label/phase (``power/hold``), ``frame:N`` (the N-th
    valid frame), or ``most-closed`` / ``most-open`` for unlabelled data: the 5 % of frames
    whose fingertips lie closest together / farthest apart (mean distance from their
    centroid; the pose features are taken as 3-D points). Raises ValueError naming the known
    names when nothing matches.
    """
    mask = _valid(data)
    n_valid = int(mask.sum())
    if name.startswith("frame:"):
        try:
            k = int(name.split(":", 1)[1])
        except ValueError:
            raise ValueError(f"pose name {name!r}: frame:N needs a whole number") from None
        if not 0 <= k < n_valid:
            raise ValueError(f"pose name {name!r}: the data has {n_valid} valid frames")
        return np.array([k])
    if name in ("most-closed", "most-open"):
        P = np.asarray(data.poses, float)[mask]
        if P.shape[1] % 3:
            raise ValueError(f"{name!r} needs point features (a multiple of 3 values per frame)")
        pts = P.reshape(len(P), -1, 3)
        spread = np.linalg.norm(pts - pts.mean(axis=1, keepdims=True), axis=2).mean(axis=1)
        m = max(1, int(round(0.05 * len(P))))
        order = np.argsort(spread, kind="stable")
        return np.sort(order[:m] if name == "most-closed" else order[-m:])
    labels = np.asarray(data.labels).astype(str)[mask]
    label, _, phase = name.partition("/")
    sel = labels == label
    if phase:
        ph = data.meta.get("phase")
        if ph is None:
            raise ValueError(f"pose name {name!r} has a phase but the data has no phases")
        sel &= np.asarray(ph).astype(str)[mask] == phase
    idx = np.flatnonzero(sel)
    if idx.size == 0:
        known = ", ".join(known_names(data)) or "none (the data has no labels)"
        raise ValueError(f"no training frames are named {name!r}; known: {known}")
    return idx


def medoid(points: FloatArray) -> int:
    """Row index of the point with the least summed distance to the others."""
    P = np.asarray(points, float)
    d = np.sqrt(((P[:, None, :] - P[None, :, :]) ** 2).sum(-1))
    return int(np.argmin(d.sum(axis=1)))


def named_control_point(embedder: Any, data: PoseSequence, name: str) -> FloatArray:
    """Where a named pose lies in the control space: the medoid of its embedded frames."""
    emb = np.asarray(embedder.embedding_, float)
    idx = named_frames(data, name)
    if idx.max() >= len(emb):
        raise ValueError(
            f"the embedder holds {len(emb)} points but the data has more valid frames: "
            "was it fitted on this data?"
        )
    pts = emb[idx]
    return np.asarray(pts[medoid(pts)], float)


def named_pose(data: PoseSequence, name: str, poses: FloatArray | None = None) -> FloatArray:
    """The pose (features) of a name: the pose space medoid of its frames.

    ``poses``: the rows the embedder was fitted on (its ``X_fit_``), when it kept them; the
    data's valid frames otherwise.
    """
    X = np.asarray(data.poses[_valid(data)] if poses is None else poses)
    idx = named_frames(data, name)
    return np.asarray(X[idx][medoid(X[idx])], float)


def enclosure_point(
    robot: Any, q: FloatArray, reach: float = 0.06, rays: int = 16
) -> tuple[FloatArray, float]:
    """Centre (hand frame) and free radius (m) of the largest disc the hand encloses at ``q``.

    Works in the hand's x-z plane (the flexion plane of the fingers): the palm's front face and
    every phalanx (its axis, less its radius) are walls. A candidate centre (2 mm grid) counts as
    enclosed when a ray in every one of ``rays`` directions meets a wall within ``reach`` (m);
    of those, the one farthest from every wall wins. The y coordinate is the mean fingertip y.
    Raises ValueError when no point is enclosed (an open hand).
    """
    kin = robot.kinematics
    palm = robot.model.links[0].shapes[0]
    pl, _, pt = palm.size
    radius = 0.0
    for link in robot.model.links:
        if link.name.endswith("_proximal") and link.shapes:
            radius = float(link.shapes[0].size[0])
            break
    segs = [(np.array([0.0, -pt / 2]), np.array([pl, -pt / 2]))]
    ys = []
    for f in FINGER_NAMES:
        chain = [
            kin.forward(f"{f}_{part}", q)[:3, 3] for part in ("proximal", "middle", "distal", "tip")
        ]
        ys.append(chain[-1][1])
        xz = [c[[0, 2]] for c in chain]
        segs += list(zip(xz[:-1], xz[1:], strict=True))
    A = np.array([a for a, _ in segs])
    B = np.array([b for _, b in segs])
    pts = np.vstack([A, B])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    gx, gz = np.meshgrid(np.arange(lo[0], hi[0], 0.002), np.arange(lo[1], hi[1], 0.002))
    G = np.c_[gx.ravel(), gz.ravel()]
    G = G[G[:, 1] < -pt / 2]  # in front of the palm, not in it or behind it
    # distance from every candidate to every wall
    AB = B - A
    t = np.clip(
        np.einsum("gsk,sk->gs", G[:, None, :] - A[None], AB) / np.maximum((AB * AB).sum(1), 1e-12),
        0.0,
        1.0,
    )
    near = A[None] + t[..., None] * AB[None]
    dmin = np.linalg.norm(G[:, None, :] - near, axis=2).min(axis=1) - radius
    # ray casting: parameter of the hit of ray G + r u with each segment A + s AB
    ang = np.linspace(0, 2 * np.pi, rays, endpoint=False)
    U = np.c_[np.cos(ang), np.sin(ang)]
    enclosed = np.ones(len(G), bool)
    for u in U:
        den = u[0] * AB[:, 1] - u[1] * AB[:, 0]  # cross(u, AB)
        w = A[None] - G[:, None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            r = (w[..., 0] * AB[None, :, 1] - w[..., 1] * AB[None, :, 0]) / den
            s = (w[..., 0] * u[1] - w[..., 1] * u[0]) / den
        hit = (r >= 0) & (s >= 0) & (s <= 1) & np.isfinite(r)
        first = np.where(hit, r, np.inf).min(axis=1)
        enclosed &= first <= reach
    if not enclosed.any():
        raise ValueError("the hand encloses nothing at this pose")
    idx = np.flatnonzero(enclosed)
    i = int(idx[np.argmax(dmin[idx])])
    centre = np.array([G[i, 0], float(np.mean(ys)), G[i, 1]])
    return centre, float(dmin[i])
