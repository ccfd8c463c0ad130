"""The per-frame chain (parse, filter, features, MLP, decision, gesture planner) gives the same
numbers, to the bit, as the implementation before issue 17's fourth latency pass (commit
472eef5), on the shared real recordings and on synthetic frames.

The expected values are SHA-256 digests of every output of every frame, per stage (so a failure
names the first stage that changed), computed with that commit's code by this module's
:func:`chain_digests`. Like ``test_reproduces_the_shipped_model_bit_for_bit`` they hold on this
machine's numpy/BLAS: another BLAS kernel may change the last bits of a matrix product (and the
old code's the same way).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import random
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sparsectl import GestureEvent, Tick
from sparsectl.plugins.grasp.gestures.mapping import GestureMapping
from sparsectl.plugins.inputs.leap.frame import LeapHand, MalformedFrame, parse_datagram, pick_hand
from sparsectl.plugins.inputs.leap.gesture_features import FEATURE_SETS
from sparsectl.plugins.inputs.leap.plugin import LeapInput
from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap
from sparsectl.plugins.inputs.leap.udp import encode_frame

STAGES = ("parse", "features", "probs", "event", "decision", "command")

V3_RULE = {
    "debounce_frames": 5,
    "min_confidence": 0.85,
    "reject_needs_confidence": False,
    "inert_min_confidence": 0.85,
    "sure_frames": 0,
}
"""The decision rule the digests were made with (model v3's); v4 and v5 have v3's network and
other rules, whose parts test_training.py checks."""


def _put(h: Any, *values: Any) -> None:
    for v in values:
        if v is None:
            h.update(b"N")
        elif isinstance(v, np.ndarray):
            h.update(str(v.dtype).encode() + str(v.shape).encode() + v.tobytes())
        elif isinstance(v, float):
            h.update(np.float64(v).tobytes())
        else:
            h.update(repr(v).encode())


def _hand(h: Any, hand: LeapHand) -> None:
    _put(h, hand.id, hand.type, hand.grab_strength, hand.pinch_strength)
    for name in (
        "palm_position",
        "palm_normal",
        "direction",
        "palm_velocity",
        "present",
        "tips",
        "tip_directions",
        "extended",
        "joints",
    ):
        _put(h, np.asarray(getattr(hand, name)))


def chain_digests(
    messages: Iterable[bytes], config: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Run messages through the chain the latency benchmark times; digests of every output."""
    h = {s: hashlib.sha256() for s in STAGES}
    malformed: dict[str, int] = {}
    leap = LeapInput({**V3_RULE, **(config or {})}, rng=np.random.default_rng(0))
    leap.open()
    try:
        planner = GestureMapping().open()
        assert leap.model is not None
        featurize = FEATURE_SETS[leap.model.features]
        n = 0
        for i, d in enumerate(messages):
            try:
                frame = parse_datagram(d)
            except MalformedFrame as exc:
                malformed[exc.reason] = malformed.get(exc.reason, 0) + 1
                _put(h["parse"], exc.reason, str(exc))
                continue
            n += 1
            _put(h["parse"], frame.id, frame.timestamp, len(frame.hands))
            for hand in frame.hands:
                _hand(h["parse"], hand)
            hand = pick_hand(frame.hands)
            if hand is not None:
                feats = featurize(hand)
                _put(h["features"], feats)
                _put(h["probs"], leap.model.predict_proba(feats))
            ev = leap.process(frame, frame.timestamp)
            if ev is not None:
                _put(
                    h["event"],
                    ev.t,
                    ev.palm_position,
                    ev.palm_normal,
                    ev.direction,
                    ev.fingertips,
                    ev.grab_strength,
                    ev.pinch_strength,
                    ev.joints,
                )
            else:
                _put(h["event"], None)
            _put(h["decision"], leap.current, leap.confidence)
            events: list[Any] = [ev] if ev is not None else []
            events.append(GestureEvent(t=frame.timestamp, gesture=leap.current))
            cmd = planner.step(Tick(i, frame.timestamp, 1 / 120, events=events))
            assert cmd is not None
            _put(
                h["command"],
                cmd.wrist.position if cmd.wrist is not None else None,
                cmd.wrist.orientation if cmd.wrist is not None else None,
                cmd.gripper,
                planner.fsm.state,
            )
        m = leap.metrics()
        summary = {
            "frames": n,
            "malformed": dict(sorted(malformed.items())),
            "transitions": len(leap.transitions),
            "fsm": [(t.source, t.target, t.gesture) for t in planner.fsm.transitions],
            "tracking_failures": m["tracking_failures"],
            "no_hand_frames": m["no_hand_frames"],
        }
        _put(h["decision"], json.dumps(leap.transitions))
        _put(h["command"], json.dumps(planner.metrics(), default=str, sort_keys=True))
    finally:
        leap.close()
    return {
        **{s: h[s].hexdigest()[:16] for s in STAGES},
        "fsm_transitions": len(summary["fsm"]),
        **{k: v for k, v in summary.items() if k != "fsm"},
    }


def synthetic_messages(seed: int, n: int) -> list[bytes]:
    """The latency benchmark's 120 Hz stream (``benchmarks/leap.py``'s ``_stream_120hz``)."""
    gen = SyntheticLeap(
        SynthConfig(rate_hz=120, n_segments=max(8, n // 150), drop_prob=0.0),
        np.random.default_rng(seed),
    )
    return [encode_frame(s.frame) for s in gen.samples() if s.frame is not None][:n]


def varied_messages(seed: int, n: int) -> Iterator[bytes]:
    """Synthetic frames edited into the shapes real senders produce: fingers or joints left
    out, optional fields missing, a left or second hand, a finger listed twice, a tool, ints
    for floats, and some malformed ones (counted and dropped, with their reasons)."""
    rnd = random.Random(seed)
    for k, d in enumerate(synthetic_messages(seed, n)):
        obj = json.loads(d)
        r = rnd.random()
        pts = obj.get("pointables", [])
        hands = obj["hands"]
        if r < 0.08 and pts:
            del pts[rnd.randrange(len(pts))]
        elif r < 0.14 and pts:
            p = pts[rnd.randrange(len(pts))]
            for key in rnd.sample(
                ["carpPosition", "mcpPosition", "pipPosition", "dipPosition", "btipPosition"], 2
            ):
                p.pop(key, None)
        elif r < 0.18 and pts:
            pts[rnd.randrange(len(pts))].pop("direction", None)
        elif r < 0.22 and hands:
            for key in ("palmVelocity", "grabStrength", "pinchStrength", "type"):
                hands[0].pop(key, None)
        elif r < 0.26 and hands:
            hands[0]["type"] = "left"
        elif r < 0.30 and hands:
            twin = json.loads(json.dumps(hands[0]))
            twin["id"], twin["type"] = hands[0]["id"] + 1, "left"
            hands.insert(0, twin)
            pts += [{**p, "handId": twin["id"]} for p in json.loads(json.dumps(pts))]
        elif r < 0.33 and pts:
            pts.append(json.loads(json.dumps(pts[rnd.randrange(len(pts))])))
        elif r < 0.35 and pts:
            pts.append({**pts[0], "handId": 999})
        elif r < 0.38 and hands:
            hands[0]["palmPosition"] = [int(round(x)) for x in hands[0]["palmPosition"]]
            hands[0]["grabStrength"] = 1
        elif r < 0.40 and pts:
            pts[0]["extended"] = not pts[0].get("extended", True)
        elif r < 0.41 and pts:
            pts[0]["tipPosition"] = [1e9, 0, 0]
        elif r < 0.42 and hands:
            hands[0]["palmNormal"] = [0, 0, 0]
        elif r < 0.43:
            yield d[: len(d) // 2]
            continue
        elif r < 0.44 and pts:
            pts[0]["type"] = 7
        elif r < 0.45:
            obj["hands"] = []
            obj["pointables"] = []
        if k % 97 == 0:
            obj["extra"] = {"ignored": [1, 2, 3]}
        yield json.dumps(obj).encode()


def real_messages(folder: Path) -> Iterator[bytes]:
    """Every frame of the shared recordings' test split (6,690 frames of all 12 people, every
    class; the whole set takes four times as long for the same code paths), files in name
    order."""
    for path in sorted(folder.glob("user_*/test_pose/*.jsonl.gz")):
        with gzip.open(path, "rb") as fh:
            for line in fh:
                if line.strip():
                    yield line.strip()


# computed at commit 472eef5 (the implementation before this pass) with chain_digests
EXPECTED: dict[str, dict[str, Any]] = {
    "synthetic0": {
        "parse": "5bcb8830d28e258e",
        "features": "b87cbb4f0a04c02c",
        "probs": "f49661b110b87801",
        "event": "a84241cc703176ad",
        "decision": "a423dd1de2d07463",
        "command": "84f2f07b4e1b241d",
        "fsm_transitions": 6,
        "frames": 2400,
        "malformed": {},
        "transitions": 21,
        "tracking_failures": 0,
        "no_hand_frames": 209,
    },
    "synthetic1": {
        "parse": "01c7da22c1ca420d",
        "features": "efa92139b6a0bf71",
        "probs": "50d38a086e23b3dc",
        "event": "1a7c12070dafc4fd",
        "decision": "b3364f11c0758658",
        "command": "d5ed14f575e178af",
        "fsm_transitions": 10,
        "frames": 2400,
        "malformed": {},
        "transitions": 19,
        "tracking_failures": 0,
        "no_hand_frames": 162,
    },
    "varied": {
        "parse": "28fcd1ee97f410a5",
        "features": "cd76bcd54a05f79d",
        "probs": "c28d08074725b89e",
        "event": "e873307a8c1306e5",
        "decision": "c2f931d632dbbda7",
        "command": "2dcc62fc49bff2bf",
        "fsm_transitions": 8,
        "frames": 2241,
        "malformed": {"bad_json": 95, "out_of_range": 64},
        "transitions": 19,
        "tracking_failures": 0,
        "no_hand_frames": 145,
    },
    "smoothed": {
        "parse": "63a3e31565a0e9dd",
        "features": "54e1231dc17661b2",
        "probs": "dea1db265c1c6cbd",
        "event": "67f56d142349b2ef",
        "decision": "0bbf4f1f4700edb8",
        "command": "9fbfd76ec8595e60",
        "fsm_transitions": 5,
        "frames": 1800,
        "malformed": {},
        "transitions": 11,
        "tracking_failures": 0,
        "no_hand_frames": 0,
    },
    "real": {
        "parse": "4145ca39d5e81b7a",
        "features": "76754691133b0192",
        "probs": "3d1316ded229bf0e",
        "event": "5f58552354c9e4d2",
        "decision": "fe939600e7d54434",
        "command": "522d79ae32e65469",
        "fsm_transitions": 50,
        "frames": 6690,
        "malformed": {},
        "transitions": 156,
        "tracking_failures": 105,
        "no_hand_frames": 0,
    },
}


def _check(name: str, got: dict[str, Any]) -> None:
    want = EXPECTED[name]
    for key in want:  # stage by stage, in chain order: the first one that differs is named
        assert got[key] == want[key], f"{name}: {key} differs from the previous implementation"


@pytest.mark.parametrize("seed", [0, 1])
def test_synthetic_chain_is_the_previous_implementations_to_the_bit(seed: int) -> None:
    _check(f"synthetic{seed}", chain_digests(synthetic_messages(seed, 2400)))


def test_varied_frames_give_the_previous_implementations_numbers_and_drops() -> None:
    _check("varied", chain_digests(varied_messages(3, 2400)))


def test_v1_rule_with_smoothing_is_the_previous_implementations_to_the_bit() -> None:
    config = {
        "debounce_frames": 4,
        "min_confidence": 0.6,
        "inert_min_confidence": 0.6,
        "sure_frames": 0,
        "smooth_s": 0.1,
    }
    _check("smoothed", chain_digests(synthetic_messages(4, 1800), config))


def test_real_recordings_chain_is_the_previous_implementations_to_the_bit(
    shared_data: Path,
) -> None:
    folder = shared_data / "leap_multimodal_users01-12"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    _check("real", chain_digests(real_messages(folder)))
