"""The ``semg`` input plugin: a surface-EMG decoder that emits hand decisions (seed 003, IV).

Samples come from a source (a recording replayed in simulated time, the seeded synthetic
generator, or a loopback UDP stream from an amplifier bridge); every increment the last window is
classified by the trained decoder (LS4 features and LDA by default, chosen across sessions;
seed 003's Hudgins features and AdaBoost-SVM on request), decisions are
smoothed by a majority vote and rejected below a confidence threshold, and every change of the
resulting hand command (``commands`` maps class names to the planner's words: power, open,
precision, hold) is emitted as a :class:`~sparsectl.types.DecisionEvent` whose ``onset`` is the
stream time of the first window that decided it.

The decoder is loaded from ``model_path`` when that file exists, else trained in ``open()`` on
``train_source`` and saved there (``SemgInput.fit`` does the same for ``sparsectl emg fit``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from sparsectl.errors import UserError
from sparsectl.plugin import InputDevice, PluginConfig
from sparsectl.plugins.inputs.semg.decoder import DecoderConfig, EmgDecoder, ModelMismatchError
from sparsectl.plugins.inputs.semg.evaluation import SplitConfig, decision_delays, delay_summary
from sparsectl.plugins.inputs.semg.online import HOLD, OnlineDecoder, WindowDecision
from sparsectl.plugins.inputs.semg.sources import (
    EmgRecording,
    FileSourceConfig,
    SourceConfig,
    SyntheticSourceConfig,
    UdpReceiver,
    UdpSourceConfig,
    load_file,
    synthesize,
)
from sparsectl.types import DecisionEvent, Event

DEFAULT_COMMANDS = {
    # seed 003's postures (synthetic source)
    "close": "power",
    "open": "open",
    "pinch": "precision",
    "relax": HOLD,
    # the classes of ../shared/data/emg_myo_one_subject
    "Hand_Close": "power",
    "Hand_Open": "open",
    "No_Motion": HOLD,
    "Wrist_Extension": HOLD,
    "Wrist_Flexion": HOLD,
}


class SemgInput(InputDevice["SemgInput.Config"]):
    """sEMG decoder input device producing :class:`~sparsectl.types.DecisionEvent`.

    Event labels are hand commands (``commands`` values; ``hold`` when nothing is decided, a
    window is rejected, or an electrode problem is detected); ``confidence`` is the mean class
    score over the voting windows; ``onset`` the stream time the decision first appeared.
    """

    produces: ClassVar[tuple[type[Event], ...]] = (DecisionEvent,)

    class Config(PluginConfig):
        type: Literal["semg"] = "semg"
        source: SourceConfig = Field(
            default_factory=SyntheticSourceConfig,
            description="Where the samples come from: file, synthetic or udp (key 'kind').",
        )
        train_source: SourceConfig | None = Field(
            None,
            description="What the decoder is trained on when no model file exists (None: for a "
            "synthetic source the same generator with seed_offset + 1000, i.e. another session; "
            "for a file source the same files).",
        )
        decoder: DecoderConfig = Field(
            default_factory=DecoderConfig, description="Windows, features, classifier, voting."
        )
        model_path: str | None = Field(
            None,
            description="Decoder model (.npz): loaded when it exists, else written after training "
            "(None: train in open() and keep it in the run folder).",
        )
        retrain: bool = Field(False, description="Train even when model_path exists.")
        evaluation: SplitConfig = Field(
            default_factory=SplitConfig,
            description="Held-out split of the training recording for `sparsectl emg eval`.",
        )
        commands: dict[str, str] = Field(
            default_factory=lambda: dict(DEFAULT_COMMANDS),
            description="Class name -> hand command in the events (unknown classes: hold).",
        )
        emit: Literal["change", "every"] = Field(
            "change", description="Emit an event when the command changes, or every increment."
        )
        loop_replay: bool = Field(
            False, description="Replay a file/synthetic source again when it ends (else done)."
        )
        log_raw_every: int = Field(
            4, ge=1, description="Log every k-th raw sample to Rerun (1: all of them)."
        )

    def __init__(self, config: Any = None, **context: Any) -> None:
        super().__init__(config, **context)
        self.decoder: EmgDecoder | None = None
        self._online: OnlineDecoder | None = None
        self._rec: EmgRecording | None = None
        self._udp: UdpReceiver | None = None
        self._reset_state()

    def _reset_state(self) -> None:
        self._cursor = 0
        self._replays = 0
        self._last_cmd: str | None = None
        self._onset: float | None = None
        # per window: time, raw class, voted class (small items only: a live session may run
        # for hours at 60 windows/s, so the features and scores are not kept)
        self._dec_t: list[float] = []
        self._dec_raw: list[str] = []
        self._dec_label: list[str | None] = []
        self._truth: list[str] = []
        self._events = 0
        self._cmd_counts: dict[str, int] = {}
        self._compute: list[float] = []
        self._channel_mismatch = 0
        self._done = False
        self._model_source = ""

    # ------------------------------------------------------------------ training

    def _train_config(self) -> SourceConfig:
        cfg = self.config
        if cfg.train_source is not None:
            return cfg.train_source
        src = cfg.source
        if isinstance(src, SyntheticSourceConfig):
            return src.model_copy(update={"seed_offset": src.seed_offset + 1000})
        if isinstance(src, FileSourceConfig):
            return src
        raise ModelMismatchError(
            "a udp source has nothing to train on: set input.train_source or input.model_path"
        )

    def _seed(self) -> int:
        return int(self.context.get("seed", 0))

    def load_recording(self, src: SourceConfig) -> EmgRecording:
        """The offline recording of a file or synthetic source (seeded from the run's seed)."""
        if isinstance(src, SyntheticSourceConfig):
            return synthesize(src, np.random.default_rng([self._seed(), src.seed_offset]))
        if isinstance(src, FileSourceConfig):
            return load_file(src)
        raise ValueError("a udp source is live: it has no recording to load")

    def fit(self, path: str | Path | None = None) -> EmgDecoder:
        """Train the decoder on ``train_source`` and save it (to ``path`` or ``model_path``)."""
        rec = self.load_recording(self._train_config())
        self.decoder = EmgDecoder(self.config.decoder).fit(rec, rng=self.rng)
        target = path or self.config.model_path
        if target is not None:
            self.decoder.save(target)
        self._model_source = f"trained ({self.decoder.train_info_.get('windows')} windows)"
        return self.decoder

    def _cache_key(self, rec: EmgRecording) -> str:
        """The decoder's cache key: the recording, the decoder config, the seed (training
        draws from the rng) and the code of the decoder (see :mod:`sparsectl.cache`)."""
        import hashlib

        from sparsectl.cache import Cache, code_fingerprint

        h = hashlib.sha256(f"{rec.fs}".encode())
        for arr in (rec.data, rec.segment):
            h.update(np.ascontiguousarray(arr).tobytes())
        h.update("\x00".join(rec.labels.tolist()).encode())
        return Cache.key(
            data=h.hexdigest(),
            config=self.config.decoder.model_dump(mode="json"),
            code=code_fingerprint(EmgDecoder),
            seed=self._seed(),
        )

    def _get_decoder(self) -> EmgDecoder:
        cfg = self.config
        path = Path(cfg.model_path) if cfg.model_path else None
        if path is not None and path.exists() and not cfg.retrain:
            decoder = EmgDecoder.load(path, expect=cfg.decoder)
            self._model_source = f"loaded {path}"
            return decoder
        if path is not None or self.context.get("run_dir") is None:
            return self.fit(path)
        # inside a pipeline run without a model_path: reuse a decoder trained on the same data
        # with the same settings (the content-hash cache the embedders use), else train it
        from sparsectl.cache import Cache

        rec = self.load_recording(self._train_config())
        use_cache = self.context.get("use_cache", True) and not cfg.retrain  # --no-cache
        cache = Cache("decoders", enabled=use_cache)
        cached = cache.path("emg", self._cache_key(rec))
        run_model = Path(self.context["run_dir"]) / "semg_model.npz"
        hit, _ = cache.load(cached, lambda p: EmgDecoder.load(p, expect=cfg.decoder))
        if hit is not None:
            self._model_source = f"cached {cached}"
            # the run folder always holds the model the run used (`sparsectl fit` output)
            with contextlib.suppress(OSError):
                hit.save(run_model)
            return hit
        self.decoder = EmgDecoder(cfg.decoder).fit(rec, rng=self.rng)
        self._model_source = f"trained ({self.decoder.train_info_.get('windows')} windows)"
        with contextlib.suppress(OSError):
            self.decoder.save(run_model)
        # a read-only cache must not stop the run; the model is in memory
        cache.store(cached, self.decoder.save, plugin=self.name(), source=self._model_source)
        return self.decoder

    # ------------------------------------------------------------------ lifecycle

    @classmethod
    def views(cls, config: Any) -> list[Any]:
        """The raw channels (in the source's units: volts, or counts for a Myo), the class
        probabilities, the decided class and its confidence, the features, and the commands
        decided as a state (text rows)."""
        from sparsectl.blueprint import series, state

        return [
            series("sEMG channels", "raw/**"),
            series("Class probabilities", "proba/**", unit="p"),
            series("Decision", "decision", unit="class index, -1 none"),
            series("Confidence", "confidence", unit="p"),
            series("Features", "features"),
            state("sEMG decisions", "decisions"),
        ]

    def open(self) -> SemgInput:
        """Load or train the decoder, then open the source (read the recording or bind the port).

        Raises a :class:`~sparsectl.errors.UserError` (one line) when the model does not fit
        the config or the stream, or the source cannot be read or bound.
        """
        super().open()
        self._reset_state()
        try:
            self._open()
        except (OSError, ValueError) as exc:
            if isinstance(exc, UserError):
                raise
            raise UserError(f"semg input: {exc}") from exc
        return self

    def _open(self) -> None:
        self.decoder = self._get_decoder()
        src = self.config.source
        if isinstance(src, UdpSourceConfig):
            if src.n_channels != self.decoder.n_channels_:
                raise ModelMismatchError(
                    f"input.source.n_channels is {src.n_channels}, the decoder was trained on "
                    f"{self.decoder.n_channels_} channels"
                )
            self._udp = UdpReceiver(src)
            self._udp.open()
        else:
            self._rec = self.load_recording(src)
            self.decoder._check_stream(self._rec.fs, self._rec.n_channels)
        self._online = OnlineDecoder(self.decoder)
        self._log_static()

    def close(self) -> None:
        """Release the UDP socket (safe twice, and without open())."""
        # the socket goes; the receiver and decoder objects stay so that metrics() still reports
        if self._udp is not None:
            self._udp.close()

    @property
    def address(self) -> tuple[str, int]:
        """The bound UDP (host, port) of a udp source (after open())."""
        if self._udp is None:
            raise RuntimeError("no UDP source is open")
        return self._udp.address

    def done(self) -> bool:
        """True once a replayed recording has ended (never for udp or ``loop_replay``)."""
        return self._done

    # ------------------------------------------------------------------ the stream

    def poll(self, t: float) -> Sequence[Event]:
        """Decode every increment completed by simulated time t; events for command changes."""
        if self._online is None:
            raise RuntimeError("SemgInput.poll() before open()")
        if self._udp is not None and self._udp.sock is None:
            raise RuntimeError("SemgInput.poll() after close()")
        results: list[WindowDecision] = []
        if self._udp is not None:
            before = self._udp.errors.get("channels", 0)
            block = self._udp.read()
            if block.shape[0]:
                results += self._online.push(block, t)
            if self._udp.errors.get("channels", 0) > before:
                # datagrams with another channel count than the model: say so, and hold
                self._channel_mismatch += self._udp.errors["channels"] - before
                results.append(self._online.report_issue("channels", t))
        else:
            results += self._replay(t)
        events: list[Event] = []
        for r in results:
            events += self._handle(r, t)
        return events

    def _replay(self, t: float) -> list[WindowDecision]:
        rec = self._rec
        assert rec is not None and self._online is not None
        n = rec.data.shape[0]
        target = min(n, int(np.floor(t * rec.fs + 1e-9)) + 1 - self._replays * n)
        out: list[WindowDecision] = []
        if target > self._cursor:
            block = rec.data[self._cursor : target]
            out = self._online.push(block, (self._replays * n + target - 1) / rec.fs)
            self._log_raw(block, self._cursor + self._replays * n, rec.fs)
            ends = [int(round(r.t * rec.fs)) - self._replays * n for r in out]
            self._truth += [str(rec.labels[min(max(e, 0), n - 1)]) for e in ends]
            self._cursor = target
        if self._cursor >= n:
            if self.config.loop_replay:
                self._replays += 1
                self._cursor = 0
            else:
                self._done = True
        return out

    def _command(self, label: str | None) -> str:
        if label is None:
            return HOLD
        return self.config.commands.get(label, HOLD)

    def _handle(self, r: WindowDecision, t: float) -> list[Event]:
        self._dec_t.append(r.t)
        self._dec_raw.append(r.raw or "")
        self._dec_label.append(r.label)
        self._compute.append(r.compute_s)
        if self._udp is not None:
            self._truth.append("")
        cmd = self._command(r.label)
        self._log_window(r, cmd)
        changed = cmd != self._last_cmd
        if changed:
            self._onset = r.t
            self._last_cmd = cmd
        if changed or self.config.emit == "every":
            self._events += 1
            self._cmd_counts[cmd] = self._cmd_counts.get(cmd, 0) + 1
            return [DecisionEvent(t=t, label=cmd, confidence=r.confidence, onset=self._onset)]
        return []

    # ------------------------------------------------------------------ recording

    def _log_static(self) -> None:
        rec = self.recorder
        if not rec.enabled or self.decoder is None:
            return
        rec.text("log", f"semg decoder {self._model_source}: classes {list(self.decoder.classes_)}")

    def _log_raw(self, block: np.ndarray, first: int, fs: float) -> None:
        rec = self.recorder
        if not rec.enabled:
            return
        import rerun as rr

        k = self.config.log_raw_every
        idx = np.arange(first, first + len(block))
        sel = (idx % k) == 0
        if not np.any(sel):
            return
        times = idx[sel] / fs
        names = self.decoder.channel_names_ if self.decoder is not None else ()
        for c in range(block.shape[1]):
            name = names[c] if c < len(names) else f"ch{c}"
            rec.send_columns(
                f"raw/{name}",
                indexes=[rr.TimeColumn("sim_time", duration=times)],
                columns=rr.Scalars.columns(scalars=block[sel, c]),
            )

    def _log_window(self, r: WindowDecision, cmd: str) -> None:
        rec = self.recorder
        if not rec.enabled or self.decoder is None:
            return
        import rerun as rr

        if r.features is not None:
            rec.log("features", rr.Scalars(r.features))
        if r.proba is not None:
            for name, p in zip(self.decoder.classes_, r.proba, strict=False):
                rec.scalar(f"proba/{name}", float(p))
        rec.scalar("confidence", r.confidence)
        # the decision as a time series: index of the decided class, -1 for no motion / hold
        classes = self.decoder.classes_
        rec.scalar("decision", float(classes.index(r.label)) if r.label in classes else -1.0)
        if cmd != self._last_cmd or len(self._dec_t) == 1:
            level = "WARN" if r.issue else "INFO"
            why = f" ({r.issue})" if r.issue else ""
            rec.text("decisions", f"{cmd}{why} at {r.t:.3f} s", level=level)

    # ------------------------------------------------------------------ metrics

    def summary(self) -> str | None:
        """One line for ``sparsectl run``: windows, accuracy, delay, commands, problems."""
        if not self._dec_t:
            return None
        m = self.metrics()
        parts = [f"semg ({m['model']}): {m['windows']} windows"]
        if "online_window_accuracy" in m:
            parts.append(f"window accuracy {m['online_window_accuracy']:.3f}")
        if "decision_delay_s" in m:
            parts.append(f"decision delay p50 {m['decision_delay_s']['p50'] * 1e3:.0f} ms")
        parts.append("commands " + ", ".join(f"{k} x{v}" for k, v in m["commands"].items()))
        if m.get("issues"):
            parts.append("electrode/stream issues " + str(m["issues"]))
        if "udp" in m:
            u = m["udp"]
            parts.append(
                f"udp {u['received']} datagrams, {u['malformed']} malformed, {u['gaps']} lost"
            )
        return "; ".join(parts)

    def metrics(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "model": self._model_source,
            "windows": len(self._dec_t),
            "events": self._events,
            "commands": dict(self._cmd_counts),
        }
        if self.decoder is not None and self.decoder.fitted:
            out["classes"] = list(self.decoder.classes_)
            out["train"] = {
                k: v
                for k, v in self.decoder.train_info_.items()
                if k not in ("alphas", "errors", "classes")
            }
        if self._online is not None:
            out["issues"] = dict(self._online.issues)
        if self._compute:
            c = np.asarray(self._compute) * 1e3
            out["compute_ms"] = {
                "p50": float(np.percentile(c, 50)),
                "p99": float(np.percentile(c, 99)),
                "max": float(c.max()),
            }
        if self._udp is not None:
            out["udp"] = self._udp.counters()
        truth = self._truth
        if self._dec_t and any(truth):
            t = np.asarray(self._dec_t)
            raw = np.asarray(self._dec_raw)
            tr = np.asarray(truth)
            known = tr != ""
            out["online_window_accuracy"] = float(np.mean(raw[known] == tr[known]))
            # at gesture onsets only (from a rest class), as `sparsectl emg eval` measures
            delays = decision_delays(
                t, self._dec_label, t, truth, rest=self.config.evaluation.rest_classes
            )
            if delays:
                out["decision_delay_s"] = delay_summary(delays)
        return out
