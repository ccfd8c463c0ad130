"""The ``leap`` input: a Leap-Motion-style hand stream -> filtered hand frames and gestures.

Seed 004, section 2.1: hand data from a Leap Motion reach the program as UDP datagrams, a neural
network classifies nine gestures. Per frame: parse and validate the LeapJS JSON (malformed
datagrams are counted by reason and dropped), Kalman-filter the palm and fingertips, compute the
fingers' bending angles and extension flags, classify with the sigmoid/softmax MLP, debounce over
n frames. Each poll emits the newest :class:`HandFrameEvent` and a :class:`GestureEvent` (the
debounced label and its confidence; ``G21`` when no hand is seen or the stream went silent for
``timeout_s``).

Sources: ``udp`` (listen on a loopback port; optionally the plugin sends a synthetic stream or a
recording to that port itself, either in lock-step with the loop - deterministic - or from a
thread at the wall-clock rate), ``websocket`` (a client of the Leap service's v6 WebSocket, or of
``sparsectl leap-serve``; reconnects with back-off), ``replay`` (a recording in any layout of
:mod:`.recordings`, timed by its timestamps) and ``synthetic`` (the seeded generator, no
sockets). UDP datagrams and WebSocket messages are parsed, checked and counted the same way.

The classifier is the shipped model (:mod:`.model_store`, trained once by ``sparsectl
leap-train``), loaded, not trained, when the input opens; it has a reject output
(:data:`REJECT`) for hand shapes that are none of the nine, which the state machine ignores.
"""

from __future__ import annotations

import gc
import logging
import math
import sys
import time
import warnings
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import replace
from itertools import chain
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from sparsectl import GestureEvent, HandFrameEvent, InputDevice, PluginConfig
from sparsectl.errors import UserError
from sparsectl.plugins.inputs.leap.frame import (
    JITTER_MM,
    LeapFrame,
    MalformedFrame,
    pick_hand,
)
from sparsectl.plugins.inputs.leap.gesture_features import (
    FEATURE_SETS,
    GESTURE_NAMES,
    NO_HAND,
    hand_features,
    row_tracking_failure,
)
from sparsectl.plugins.inputs.leap.gesture_mlp import (
    DecisionRule,
    GestureMLP,
    ProbabilitySmoother,
)
from sparsectl.plugins.inputs.leap.recordings import parse_message, read_recording
from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap
from sparsectl.plugins.inputs.leap.ws import LEAP_WS_URL
from sparsectl.types import Event

__all__ = ["LeapInput", "train_default_classifier"]

log = logging.getLogger(__name__)


def _any_finite(a: Any) -> bool:
    """``np.isfinite(a).any()`` of a (5, 4, 3) joints array: on its floats, which for a frame
    with joints stops at the first one (two array operations cost more, a frame at a time)."""
    if a.ndim != 3:
        return bool(np.isfinite(a).any())
    return any(map(math.isfinite, chain.from_iterable(chain.from_iterable(a.tolist()))))


_MODEL_CACHE: dict[tuple[Any, ...], GestureMLP] = {}

_FREEZES = [0]
"""How many open inputs have frozen the garbage collector's long-lived objects."""


def _freeze_long_lived() -> None:
    """Move every object alive now out of the collector's generations (``gc.freeze``).

    By the time the input has opened, the process holds what lives for the whole run: the
    imported modules, the model, the robot's scene. A full (generation 2) collection walks all
    of them, and one took 46-62 ms in the latency benchmark, inside a frame whose budget is 1 ms
    at p99 (issue 17). Frozen objects are never walked; what the loop allocates afterwards is
    collected as usual (the collector stays on). Frozen cyclic garbage is not freed, so the last
    input to close gives the objects back (:func:`_thaw`): a process that opens many inputs in
    turn (the tests) does not accumulate them.
    """
    gc.freeze()
    _FREEZES[0] += 1


def _thaw() -> None:
    _FREEZES[0] -= 1
    if _FREEZES[0] == 0:
        gc.unfreeze()


def train_default_classifier(
    seed: int, n_segments: int = 36, hidden: Sequence[int] = (20, 20), use_cache: bool = True
) -> GestureMLP:
    """The gesture MLP trained on labelled synthetic frames (steady segments only).

    Kept per process and in the model cache (:mod:`sparsectl.cache`, kind ``gestures``) under
    its arguments and the code that generates the frames and trains: training takes seconds.
    """
    from sparsectl.cache import Cache, code_fingerprint

    key = (int(seed), int(n_segments), tuple(hidden))
    model = _MODEL_CACHE.get(key) if use_cache else None
    if model is not None:
        return model
    cache = Cache("gestures", enabled=use_cache)
    path = cache.path(
        "default-mlp",
        Cache.key(data="synthetic", config=list(key), code=code_fingerprint(__name__)),
    )
    model, _ = cache.load(path, GestureMLP.load)
    if model is None:
        gen = SyntheticLeap(
            SynthConfig(n_segments=n_segments, no_hand_prob=0.0), np.random.default_rng(seed)
        )
        X, y = [], []
        # every third frame: neighbours are near duplicates and training time scales with N
        for s in gen.samples()[::3]:
            if s.frame is None or s.label in ("", NO_HAND):
                continue
            X.append(hand_features(s.frame.hands[0]))
            y.append(s.label)
        model = GestureMLP(hidden=hidden, seed=int(seed) % (2**31)).fit(np.asarray(X), y)
        cache.store(path, model.save, plugin="leap", seed=int(seed), segments=int(n_segments))
    _MODEL_CACHE[key] = model
    return model


class LeapInput(InputDevice["LeapInput.Config"]):
    """Leap-style hand stream with gesture classification (seed 004, section 2.1)."""

    @classmethod
    def views(cls, config: Any) -> list[Any]:
        """The tracked hand in a 3-D view of its own (it is in the device's frame, metres, not
        the robot's world: in the Scene it sat under the table), seen from the person's side
        with the device's +y up, the palm's path so far drawn (the view is framed on the
        whole run's, so a hand alone would be a speck in it); the classifier's confidence and
        the gestures decided."""
        import math

        from sparsectl.blueprint import Style, View, series, state

        hand = View(
            "3d",
            "Hand",
            ("hand/**",),
            eye=(0.0, 0.6, 1.0),
            up=(0.0, 1.0, 0.0),
            styles=(
                # sizes are in the data (UI points); the palm's trail is the view's
                Style("hand/palm", "Points3D", trail_s=math.inf),
            ),
        )
        return [
            hand,
            series("Tracking confidence", "confidence", unit="p"),
            state("Gestures", "gesture"),
        ]

    produces: ClassVar[tuple[type[Event], ...]] = (HandFrameEvent, GestureEvent)

    class Config(PluginConfig):
        type: Literal["leap"] = "leap"
        source: Literal["udp", "websocket", "replay", "synthetic"] = Field(
            "synthetic",
            description="Where frames come from: a UDP port, the Leap service's WebSocket, a "
            "file, or generated.",
        )
        url: str = Field(
            LEAP_WS_URL,
            description="websocket: the Leap service's v6 endpoint (or `sparsectl leap-serve`).",
        )
        reconnect_s: tuple[float, float] = Field(
            (0.1, 2.0),
            description="websocket: first and longest wait between reconnection attempts (s); "
            "the wait doubles after each failure.",
        )
        host: str = Field(
            "127.0.0.1", description="Address to listen on (udp); loopback by default."
        )
        port: int = Field(
            0, ge=0, le=65535, description="UDP port to listen on; 0 picks a free one."
        )
        send: Literal["none", "synthetic", "file"] = Field(
            "none",
            description="udp only: what the plugin itself sends to its port (none: an external "
            "sender such as `sparsectl leap-send`).",
        )
        send_mode: Literal["lockstep", "thread"] = Field(
            "lockstep",
            description="lockstep: frames due by the loop's time are sent and read back each "
            "poll (deterministic); thread: a sender thread paced by the wall clock.",
        )
        file: str | None = Field(
            None,
            description="Recording to replay or send: LeapJS JSON (a document or lines, "
            "optionally gzipped) or .lmr.",
        )
        replay_speed: float = Field(1.0, gt=0, le=100, description="Replay time scale.")
        synthetic: SynthConfig = Field(
            default_factory=SynthConfig, description="The synthetic stream's parameters."
        )
        max_datagram_bytes: int = Field(
            32768, ge=512, le=65507, description="Larger datagrams are dropped as oversized."
        )
        timeout_s: float = Field(
            0.25, gt=0, le=10, description="No valid frame for this long -> no hand (hold)."
        )
        filter: bool = Field(True, description="Kalman-filter palm and fingertips.")
        kalman: Literal["vectorized", "filterpy"] | None = Field(
            None,
            description="Deprecated, ignored: there is one Kalman filter since 0.2 (the "
            "closed-form arrays, which gave filterpy's numbers to 1e-12); goes in 0.3.",
        )
        accel_std: float = Field(
            1.0, gt=0, le=100, description="Kalman process noise: hand acceleration std (m/s^2)."
        )
        jitter_mm: tuple[float, float, float] = Field(
            JITTER_MM, description="Kalman measurement noise per axis x y z (mm; seed 004)."
        )
        coast_s: float = Field(
            0.1, ge=0, le=2, description="A missed fingertip is predicted for this long (s)."
        )
        model: str | None = Field(
            None,
            description="Gesture model file (from `sparsectl leap-train`); None: the shipped "
            "one (nine gestures and a reject output); 'synthetic': train one on synthetic "
            "frames when opened (no reject output).",
        )
        train_segments: int = Field(
            36, ge=5, le=2000, description="model 'synthetic': segments to train on."
        )
        hidden: tuple[int, int] = Field(
            (20, 20), description="model 'synthetic': hidden layer sizes (seed 004: two)."
        )
        features: Literal["bending", "bending+geometry", "shape"] | None = Field(
            None,
            description="Deprecated: a model file says which features it reads; when given, "
            "it must match the model's.",
        )
        smooth_s: float | None = Field(
            None,
            ge=0,
            le=2,
            description="Average class probabilities over this window (s); None: the model's "
            "decision rule (models/README.md), else 0.",
        )
        debounce_frames: int | None = Field(
            None,
            ge=1,
            le=120,
            description="A new gesture needs this many consecutive frames; None: the model's.",
        )
        hold_s: float | None = Field(
            None, ge=0, le=5, description="... spanning this long (s); None: the model's."
        )
        min_confidence: float | None = Field(
            None,
            ge=0,
            le=1,
            description="Frames with a lower top probability are 'unsure'; None: the model's.",
        )
        reject_margin: float | None = Field(
            None,
            ge=0,
            le=1,
            description="A gesture's probability must exceed the reject output's by this; "
            "None: the model's.",
        )
        skip_tracking_failures: bool | None = Field(
            None,
            description="Frames showing Leap's occlusion failure decide nothing (shape "
            "features); None: the model's.",
        )
        reject_needs_confidence: bool | None = Field(
            None,
            description="The reject output, too, needs min_confidence (else it is a candidate "
            "at any probability); None: the model's.",
        )
        inert_min_confidence: float | None = Field(
            None,
            ge=0,
            le=1,
            description="The floor for G5..G9, which seed 004's state machine does not act on "
            "(a state machine that does: set it to min_confidence); None: the model's.",
        )
        sure_frames: int | None = Field(
            None,
            ge=0,
            le=120,
            description="A new gesture is also accepted after this many consecutive frames at "
            "sure_confidence (0: only after debounce_frames); None: the model's.",
        )
        sure_confidence: float | None = Field(
            None, ge=0, le=1, description="The floor of a sure frame; None: the model's."
        )
        loop: bool = Field(
            False,
            description="replay/synthetic: start again at the end (a recording's ids and "
            "timestamps go on from the last pass).",
        )

        @model_validator(mode="after")
        def _check(self) -> LeapInput.Config:
            needs_file = self.source == "replay" or (self.source == "udp" and self.send == "file")
            if needs_file and not self.file:
                raise ValueError("file is required for source 'replay' and for send 'file'")
            if self.send != "none" and self.source != "udp":
                raise ValueError("send applies to source 'udp' only")
            if not 0 < self.reconnect_s[0] <= self.reconnect_s[1] <= 60:
                raise ValueError(
                    "reconnect_s must be (first, longest) with 0 < first <= longest <= 60"
                )
            if self.source == "websocket" and not self.url.startswith(("ws://", "wss://")):
                raise ValueError(f"url must be a ws:// or wss:// URL, got {self.url!r}")
            return self

    # ------------------------------------------------------------------ lifecycle

    def __init__(self, config: Any = None, **context: Any) -> None:
        super().__init__(config, **context)
        self._rec = self.recorder
        self._rx: Any = None
        self._sender: Any = None
        self._frozen = False
        self._reset_counters()

    def _reset_counters(self) -> None:
        self.port = 0
        self.counts: Counter[str] = Counter()
        self.malformed: Counter[str] = Counter()
        self.gesture_counts: Counter[str] = Counter()
        self.transitions: list[dict[str, Any]] = []
        self.latency_s: list[float] = []
        self._frames: Iterator[Any] | None = None
        self._pending: Any = None
        self._exhausted = False
        self._t_last_valid: float | None = None
        self._last_frame_id: int | None = None
        self._last_ts: float | None = None
        self._sent = 0
        self._truth: dict[int, Any] = {}
        self._acc = Counter[str]()
        self._jit: dict[str, list[float]] = {"raw": [], "filtered": []}
        self.model: GestureMLP | None = None
        self.current = NO_HAND
        self.confidence = 1.0

    def open(self) -> LeapInput:
        super().open()
        self._reset_counters()
        cfg = self.config
        # the base's recorder property builds a NullRecorder on every access when standalone
        self._rec = self.recorder
        seed = int(self.rng.integers(2**32))
        if cfg.model == "synthetic":
            self.model = train_default_classifier(
                seed, cfg.train_segments, cfg.hidden, self.context.get("use_cache", True)
            )
        else:
            from sparsectl.plugins.inputs.leap.model_store import load_model

            try:
                self.model = load_model(cfg.model)
            except ValueError as exc:
                raise UserError(f"input.model: {exc}") from None
        if cfg.features is not None and cfg.features != self.model.features:
            raise ValueError(
                f"features {cfg.features!r}: the model reads {self.model.features!r} "
                "(leave `features` out: the model file says which it reads)"
            )
        from sparsectl.plugins.inputs.leap.filter import HandFilter

        if cfg.kalman is not None:
            warnings.warn(
                "leap: `kalman` is deprecated and ignored (one filter since sparsectl 0.2); "
                "remove it from the config",
                DeprecationWarning,
                stacklevel=2,
            )
        self._filter = HandFilter(cfg.jitter_mm, cfg.accel_std, cfg.coast_s)
        # the model's decision rule (chosen with it by leave-people-out), with what the config sets
        overrides: dict[str, Any] = {
            "smooth_s": cfg.smooth_s,
            "frames": cfg.debounce_frames,
            "hold_s": cfg.hold_s,
            "min_confidence": cfg.min_confidence,
            "reject_margin": cfg.reject_margin,
            "skip_tracking_failures": cfg.skip_tracking_failures,
            "reject_needs_confidence": cfg.reject_needs_confidence,
            "inert_min_confidence": cfg.inert_min_confidence,
            "sure_frames": cfg.sure_frames,
            "sure_confidence": cfg.sure_confidence,
        }
        self._rule = replace(
            self.model.decision or DecisionRule(),
            **{k: v for k, v in overrides.items() if v is not None},
        )
        self._check_tracking = self._rule.skip_tracking_failures and self.model.features == "shape"
        self._deb = self._rule.debouncer()
        self._smooth = ProbabilitySmoother(self._rule.smooth_s)
        self._featurize = FEATURE_SETS[self.model.features]
        self._deb.current = NO_HAND
        if cfg.source == "synthetic" or (cfg.source == "udp" and cfg.send == "synthetic"):
            self._synth = SyntheticLeap(cfg.synthetic, self.rng)
            self._frames = self._synth_iter()
        elif cfg.source == "replay" or cfg.send == "file":
            assert cfg.file is not None
            try:
                self._file_frames = read_recording(Path(cfg.file))
            except MalformedFrame as exc:  # it names the file and the entry
                raise UserError(f"input.file: not a Leap recording: {exc}") from None
            except (OSError, UnicodeDecodeError) as exc:
                raise UserError(f"input.file: {cfg.file}: {exc}") from None
            self._frames = self._file_iter()
        if cfg.source == "websocket":
            from sparsectl.plugins.inputs.leap.ws import WebSocketReceiver

            self._rx = WebSocketReceiver(cfg.url, cfg.reconnect_s).open()
            self._announce(f"listening on {cfg.url} (a client: reconnects with back-off)")
        if cfg.source == "udp":
            from sparsectl.plugins.inputs.leap.udp import LeapSender, UdpReceiver

            self._rx = UdpReceiver(cfg.host, cfg.port).open()
            self.port = self._rx.port
            self._announce(f"listening on udp://{cfg.host}:{self.port}")
            if cfg.send != "none" and cfg.send_mode == "thread":
                frames = self._frames
                assert frames is not None
                self._frames = None
                self._sender = LeapSender(
                    lambda: (f for _, f in frames), self.port, cfg.host, loop=False
                ).start()
        if not self._frozen:  # the loop's first tick comes next
            _freeze_long_lived()
            self._frozen = True
        return self

    def _announce(self, text: str) -> None:
        """Say where frames are expected, before the first tick: an external sender needs it
        (and the loop's ``realtime: true``, else the loop outruns the sender)."""
        hint = "" if self.config.send != "none" else "; external senders need loop.realtime: true"
        print(f"leap: {text}{hint}", file=sys.stderr, flush=True)
        log.info("leap: %s", text)
        self._rec.text("status", text)

    def close(self) -> None:
        if self._sender is not None:
            self._sender.stop()
            self._sender = None
        if self._rx is not None:
            self._rx.close()
            self._rx = None
        if self._frozen:
            self._frozen = False
            _thaw()

    # ------------------------------------------------------------------ sources

    def _synth_iter(self) -> Iterator[tuple[float, LeapFrame]]:
        offset_t, offset_id = 0.0, 0  # a new stream each pass, going on from the last
        while True:
            gen = self._synth
            for i in range(len(gen)):
                s = gen.sample(i)
                if s.frame is None:
                    continue
                f = s.frame
                if offset_id:
                    f = LeapFrame(
                        id=f.id + offset_id, timestamp=f.timestamp + offset_t, hands=f.hands
                    )
                self._truth[f.id] = s
                if len(self._truth) > 512:  # keep the truth of recent frames only
                    self._truth.pop(next(iter(self._truth)))
                yield offset_t + s.t, f
            if not self.config.loop:
                return
            offset_t, offset_id = offset_t + gen.duration, offset_id + len(gen)
            self._synth = SyntheticLeap(self.config.synthetic, self.rng)

    def _file_iter(self) -> Iterator[tuple[float, LeapFrame]]:
        frames = self._file_frames
        if not frames:
            return
        from sparsectl.plugins.inputs.leap.recordings import loop_pass

        t0, speed = frames[0].timestamp, self.config.replay_speed
        k = 0
        while True:  # each pass goes on from the last in ids and timestamps, as a device's do
            for f in loop_pass(frames, k):
                yield (f.timestamp - t0) / speed, f
            if not self.config.loop:
                return
            k += 1

    def _due(self, t: float) -> list[LeapFrame]:
        """Frames of the generator/file whose time has come by loop time t."""
        out: list[LeapFrame] = []
        if self._frames is None:
            return out
        while True:
            if self._pending is None:
                try:
                    self._pending = next(self._frames)
                except StopIteration:
                    self._frames = None
                    self._exhausted = True
                    return out
            ft, frame = self._pending
            if ft > t + 1e-9:
                return out
            out.append(frame)
            self._pending = None

    # ------------------------------------------------------------------ per poll

    def poll(self, t: float) -> Sequence[Event]:
        cfg = self.config
        frames: list[LeapFrame] = []
        if self._rx is not None:
            if self._frames is not None:  # lock-step sender: send what is due, read it back
                from sparsectl.plugins.inputs.leap.udp import encode_frame

                for f in self._due(t):
                    self._rx.sock.sendto(encode_frame(f), (cfg.host, self.port))
                    self._sent += 1
            datagrams = self._rx.drain()
            expect = self._sent - self.counts["datagrams"] - len(datagrams)
            deadline = time.perf_counter() + 0.05
            while expect > 0 and time.perf_counter() < deadline and self._rx.wait(0.01):
                more = self._rx.drain()
                datagrams += more
                expect -= len(more)
            parse_s: list[float] = []  # parse time of each valid frame, for the latency
            for data in datagrams:
                self.counts["datagrams"] += 1
                t0 = time.perf_counter()
                try:
                    frame = parse_message(data, cfg.max_datagram_bytes)
                    if frame is None:  # a service's version or device event
                        self.counts["protocol_messages"] += 1
                        continue
                    frames.append(frame)
                    parse_s.append(time.perf_counter() - t0)
                except MalformedFrame as exc:
                    self.malformed[exc.reason] += 1
                    self.counts["malformed"] += 1
        else:
            frames = self._due(t)
            parse_s = [0.0] * len(frames)
        events: list[Event] = []
        hand_event: HandFrameEvent | None = None
        processed = False
        for frame, dt_parse in zip(frames, parse_s, strict=True):
            if self._stale(frame):
                continue
            processed = True
            t0 = time.perf_counter()
            ev = self.process(frame, t)
            if ev is not None:
                hand_event = ev
            self.latency_s.append(dt_parse + time.perf_counter() - t0)
        if not processed and self._t_last_valid is not None:
            if t - self._t_last_valid > cfg.timeout_s and self.current != NO_HAND:
                self.counts["timeouts"] += 1
                self._set_label(NO_HAND, 1.0, t, reason="timeout")
                self._deb.reset()
                self._deb.current = NO_HAND
                self._filter.reset()
        if hand_event is not None:
            events.append(hand_event)
            self._log(hand_event)
        if processed or self.current == NO_HAND:
            events.append(GestureEvent(t=t, gesture=self.current, confidence=self.confidence))
        return events

    def _stale(self, frame: LeapFrame) -> bool:
        """A frame older than the last processed one: UDP reordered or duplicated it (dropped,
        counted). A jump back of more than a second is a restarted stream, not a stale frame."""
        last = self._last_ts
        if last is not None and frame.timestamp <= last and last - frame.timestamp < 1.0:
            self.counts["stale"] += 1
            return True
        self._last_ts = frame.timestamp
        return False

    def process(self, frame: LeapFrame, t: float) -> HandFrameEvent | None:
        """Filter and classify one valid frame; returns its hand event (None: no hand)."""
        assert self.model is not None
        self.counts["frames"] += 1
        if self._last_frame_id is not None and frame.id > self._last_frame_id + 1:
            self.counts["frame_gaps"] += frame.id - self._last_frame_id - 1
        self._last_frame_id = frame.id
        self._t_last_valid = t
        hand = pick_hand(frame.hands)
        if hand is None:
            self.counts["no_hand_frames"] += 1
            self._filter.reset()
            self._smooth.reset()
            label, changed = self._deb.update(NO_HAND, 1.0, frame.timestamp)
            if changed:
                self._set_label(NO_HAND, 1.0, t)
            self._score(frame, NO_HAND)
            return None
        feats = self._featurize(hand)
        if self._check_tracking and row_tracking_failure(feats):
            # no decision: as a frame not received, the held gesture stays (training.py scores
            # these frames the same way)
            self.counts["tracking_failures"] += 1
        else:
            probs = self._smooth.update(frame.timestamp, self.model.predict_proba(feats))
            cand, conf = self._rule.candidate(probs, self.model.classes_)
            label, changed = self._deb.update(cand, conf, frame.timestamp)
            if changed and label is not None:
                self._set_label(label, self._deb.confidence, t)
            elif label == self.current:
                self.confidence = self._deb.confidence
        palm, tips = hand.palm_position, hand.tips
        if self.config.filter:
            # on floats (HandFilter.step_floats), as the filter works: the arrays of its step()
            # and np.where to merge them cost more than the filter for a frame that comes alone
            raw_tips = hand.tips.tolist()
            filt = self._filter
            est = filt.step_floats(frame.timestamp, hand.palm_position.tolist(), raw_tips)
            live = filt.live
            if live[0]:
                palm = np.array(est[0])
            # a tip with a track is its estimate, one without is the measurement (NaN if none)
            tips = np.array([est[i + 1] if live[i + 1] else raw_tips[i] for i in range(5)])
            self._jitter_score(frame, palm, hand.palm_position)
        self._score(frame, self.current)
        joints = hand.joints[:, :4]
        return HandFrameEvent(
            t=t,
            palm_position=palm,
            palm_normal=hand.palm_normal,
            direction=hand.direction,
            fingertips=tips,
            grab_strength=hand.grab_strength,
            pinch_strength=hand.pinch_strength,
            joints=joints if _any_finite(joints) else None,
        )

    def _log(self, hand: HandFrameEvent) -> None:
        """The hand (device frame, m) and the gesture's confidence in the recording."""
        rec = self._rec
        if not rec.enabled:
            return
        import rerun as rr

        tips = hand.fingertips[np.isfinite(hand.fingertips).all(axis=1)]
        rec.log("hand/palm", rr.Points3D([hand.palm_position], radii=-3.0))
        rec.log("hand/tips", rr.Points3D(tips, radii=-3.0))
        rec.scalar("confidence", self.confidence)

    def _set_label(self, label: str, conf: float, t: float, reason: str = "") -> None:
        if label != self.current:
            self.transitions.append(
                {
                    "t": round(t, 4),
                    "from": self.current,
                    "to": label,
                    **({"reason": reason} if reason else {}),
                }
            )
            self._rec.text("gesture", f"{self.current} -> {label} ({conf:.2f}) {reason}")
        self.current, self.confidence = label, conf
        self.gesture_counts[label] += 1

    def _score(self, frame: LeapFrame, label: str) -> None:
        truth = self._truth.get(frame.id)
        if truth is None or truth.label == "":
            return
        self._acc["frames"] += 1
        self._acc["correct"] += int(truth.label == label)

    def _jitter_score(self, frame: LeapFrame, filtered: Any, raw: Any) -> None:
        truth = self._truth.get(frame.id)
        if truth is None or truth.true_palm is None:
            return
        self._jit["raw"].append(float(np.sum((raw - truth.true_palm) ** 2)))
        self._jit["filtered"].append(float(np.sum((filtered - truth.true_palm) ** 2)))

    def done(self) -> bool:
        if self.config.source == "websocket":
            return False  # a live stream: the run's duration ends it
        if self._sender is not None:
            # a thread sender: done when it has sent everything and nothing is left to read
            return bool(self._sender.finished and self._rx is not None and not self._rx.wait(0))
        return self._exhausted and self._pending is None

    def metrics(self) -> dict[str, Any]:
        lat = np.asarray(self.latency_s) * 1e3
        out: dict[str, Any] = {
            "port": self.port,
            "datagrams": int(self.counts["datagrams"]),
            "frames": int(self.counts["frames"]),
            "malformed": int(self.counts["malformed"]),
            "malformed_by_reason": dict(self.malformed),
            "frame_gaps": int(self.counts["frame_gaps"]),
            "stale_frames": int(self.counts["stale"]),
            "no_hand_frames": int(self.counts["no_hand_frames"]),
            "tracking_failures": int(self.counts["tracking_failures"]),
            "decision": self._rule.as_dict() if self.model else {},
            "timeouts": int(self.counts["timeouts"]),
            "gesture_changes": len(self.transitions),
            "transitions": self.transitions[:200],
            "gesture": self.current,
            "classes": list(self.model.classes_) if self.model else list(GESTURE_NAMES),
            "model": self.model.provenance if self.model else {},
        }
        if self.config.source == "websocket" and self._rx is not None:
            out["url"] = self.config.url
            out["protocol_messages"] = int(self.counts["protocol_messages"])
            out["websocket"] = {
                **{k: int(v) for k, v in self._rx.counts.items()},
                "service_version": self._rx.service_version,
                "last_error": self._rx.last_error,
            }
        if len(lat):
            out["frame_ms_p50"] = float(np.percentile(lat, 50))
            out["frame_ms_p99"] = float(np.percentile(lat, 99))
        if self._acc["frames"]:
            out["gesture_accuracy"] = self._acc["correct"] / self._acc["frames"]
        if self._jit["raw"]:
            out["palm_rms_error_raw_mm"] = float(np.sqrt(np.mean(self._jit["raw"])) * 1e3)
            out["palm_rms_error_filtered_mm"] = float(np.sqrt(np.mean(self._jit["filtered"])) * 1e3)
        return out
