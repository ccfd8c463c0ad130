"""Seed 004's gesture network (its Fig. 5 and Eqs. 1-4) and the debouncer.

Finger bending angles (and extension flags) go in, two hidden layers with the sigmoid, a softmax
out: ``h1 = sigmoid(W1 x + b1)``, ``h2 = sigmoid(W2 h1 + b2)``, ``p = softmax(W3 h2 + b3)``.
Training uses scikit-learn's ``MLPClassifier`` with ``activation="logistic"`` (the same network:
scikit-learn puts a softmax on a multi-class output); the forward pass at run time is our own
NumPy code on the learned weights, a few microseconds per frame, and is checked against
scikit-learn's ``predict_proba``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sparsectl.plugins.inputs.leap.gesture_features import INERT_GESTURES, REJECT

# the ufunc behind np.clip (same numbers, without np.clip's Python-level dispatch); numpy 2
# names its core _core, numpy 1 core, and the stubs name neither
_clip: np.ufunc = (getattr(np, "_core", None) or getattr(np, "core")).umath.clip  # noqa: B009

__all__ = ["DecisionRule", "GestureMLP", "Debouncer", "ProbabilitySmoother"]


def _sigmoid(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``1 / (1 + exp(-clip(x, -60, 60)))``, computed in place: x must be a fresh array.

    The clip, because exp overflows for very negative inputs (sigmoid is flat there anyway),
    as np.maximum and np.minimum: the same numbers without np.clip's Python-level dispatch (a
    microsecond a call, more than the arithmetic for one frame's 32 values)."""
    np.maximum(x, -60.0, out=x)
    np.minimum(x, 60.0, out=x)
    np.negative(x, out=x)
    np.exp(x, out=x)
    x += 1.0
    return np.divide(1.0, x, out=x)


def _reject_index(classes: Sequence[str]) -> int:
    """The reject output's index among ``classes``, -1 when the model has none."""
    return list(classes).index(REJECT) if REJECT in classes else -1


@dataclass(frozen=True)
class DecisionRule:
    """When the input emits a gesture: the temporal part of the classifier, shipped with it.

    Per frame the class probabilities are averaged over the last ``smooth_s`` seconds; the top
    class is a *candidate* only if its probability is at least ``min_confidence`` and exceeds
    the reject output's by ``reject_margin``. Two refinements: ``inert_min_confidence`` (None:
    ``min_confidence``) is the floor instead for the gestures that no state of seed 004's
    machine acts on (:data:`~.gesture_features.INERT_GESTURES`, G5..G9: a wrong one changes
    nothing, a missed one is missed); and unless ``reject_needs_confidence``, a reject top
    class is a candidate at any probability (the old rule: moving towards "none of the nine"
    looked like the safe direction, but then a hand the network is unsure of is soon reported
    as none of the nine, and the gesture it shows is lost). A candidate becomes the output after
    ``frames`` consecutive frames spanning at least ``hold_s`` seconds, or sooner, after
    ``sure_frames`` consecutive frames at ``sure_confidence`` or more (0: never sooner): the
    evidence a run needs falls with how sure its frames are, so a clear gesture is not kept
    waiting for the frames an unclear one needs. A frame that is no candidate breaks the run;
    with ``skip_tracking_failures`` one that shows Leap's occlusion failure
    (:func:`~.gesture_features.tracking_failure`; shape features) is as one not received.
    ``hold_s`` is in seconds because devices run at 10-120 frames/s. The values come from
    leave-people-out (``leap-train``'s ``decision``, docs/leap.md).
    """

    smooth_s: float = 0.0
    hold_s: float = 0.0
    frames: int = 4
    min_confidence: float = 0.6
    reject_margin: float = 0.0
    skip_tracking_failures: bool = False
    reject_needs_confidence: bool = False
    inert_min_confidence: float | None = None
    sure_frames: int = 0
    sure_confidence: float = 1.0

    def debouncer(self) -> Debouncer:
        """A :class:`Debouncer` counting runs as this rule does (the candidates come decided)."""
        return Debouncer(self.frames, 0.0, self.hold_s, self.sure_frames, self.sure_confidence)

    def candidates(
        self, P: NDArray[np.float64], classes: Sequence[str]
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The candidate class index of each row of (smoothed) probabilities ``P`` (N, C), -1
        when unsure, and the top probability."""
        P = np.atleast_2d(P)
        k = np.argmax(P, axis=1)
        conf = P[np.arange(len(P)), k]
        r = _reject_index(classes)
        p_reject = P[:, r] if r >= 0 else np.zeros(len(P))
        floor: Any = self.min_confidence
        if self.inert_min_confidence is not None:
            inert = np.isin(np.asarray(classes)[k], INERT_GESTURES)
            floor = np.where(inert, self.inert_min_confidence, floor)
        return np.where(self._is_candidate(k, conf, p_reject, r, floor), k, -1), conf

    def candidate(self, p: NDArray[np.float64], classes: Sequence[str]) -> tuple[str | None, float]:
        """:meth:`candidates` of one frame: its label (None: unsure) and top probability.

        The same rule on the frame's floats (the input calls this once a frame, where the
        arrays of :meth:`candidates` cost ten times as much)."""
        row = np.ravel(p).tolist() if type(p) is not np.ndarray or p.ndim != 1 else p.tolist()
        total = sum(row)
        if total == total:  # no NaN: the first of the largest, argmax's choice among ties
            k = row.index(max(row))
        else:  # max() of floats with a NaN depends on where it stands; argmax takes the first
            k = int(np.argmax(p))
        conf = row[k]
        r = _reject_index(classes)
        p_reject = row[r] if r >= 0 else 0.0
        floor = self.min_confidence
        if self.inert_min_confidence is not None and classes[k] in INERT_GESTURES:
            floor = self.inert_min_confidence
        return (classes[k] if self._is_candidate(k, conf, p_reject, r, floor) else None), conf

    def _is_candidate(self, k: Any, conf: Any, p_reject: Any, r: int, floor: Any) -> Any:
        """The rule, on arrays (a row each) or on one frame's numbers alike: the top class
        ``k`` with probability ``conf`` is a candidate when at least its ``floor``
        (``min_confidence``, or ``inert_min_confidence`` for a gesture no state acts on) and,
        a gesture, clear enough of the reject output's ``p_reject``; the reject output ``r``
        itself also when unsure, unless ``reject_needs_confidence``."""
        is_reject = k == r
        sure = (conf >= floor) & ((conf - p_reject >= self.reject_margin) | is_reject)
        return sure if self.reject_needs_confidence else sure | is_reject

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class GestureMLP:
    """A sigmoid multilayer perceptron with a softmax output over gesture labels.

    Parameters
    ----------
    hidden : sizes of the hidden layers (seed 004: two).
    alpha : L2 penalty of the training.
    max_iter : optimiser iterations.
    seed : seed of the weight initialisation.
    features : the name of the feature function it reads (a key of
        :data:`~.gesture_features.FEATURE_SETS`), saved with the weights.
    """

    def __init__(
        self,
        hidden: Sequence[int] = (20, 20),
        alpha: float = 1e-3,
        max_iter: int = 200,
        seed: int = 0,
        features: str = "bending",
    ) -> None:
        self.hidden = tuple(int(h) for h in hidden)
        self.features = str(features)
        self.provenance: dict[str, Any] = {}
        self.decision: DecisionRule | None = None  # None: the input's defaults
        self.alpha = float(alpha)
        self.max_iter = int(max_iter)
        self.seed = int(seed)
        self.classes_: tuple[str, ...] = ()
        self.weights_: list[NDArray[np.float64]] = []
        self.biases_: list[NDArray[np.float64]] = []
        self.mean_ = np.zeros(0)
        self.scale_ = np.ones(0)

    @property
    def fitted(self) -> bool:
        return bool(self.weights_)

    def fit(
        self,
        X: NDArray[np.float64],
        y: Sequence[str] | NDArray[Any],
        sample_weight: NDArray[np.float64] | None = None,
    ) -> GestureMLP:
        """Train on features X (N, F) with labels y (N,), each row weighted by
        ``sample_weight`` (None: all 1). Returns self."""
        import warnings

        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPClassifier

        X = np.asarray(X, float)
        y_arr = np.asarray(y).astype(str)
        if X.ndim != 2 or len(X) != len(y_arr) or len(X) == 0:
            raise ValueError(f"need X (N, F) and N labels, got {X.shape} and {len(y_arr)}")
        if len(set(y_arr.tolist())) < 2:
            raise ValueError("need at least two gesture classes to train")
        self.mean_ = X.mean(axis=0)
        self.scale_ = np.where(X.std(axis=0) > 1e-9, X.std(axis=0), 1.0)
        clf = MLPClassifier(
            hidden_layer_sizes=self.hidden,
            activation="logistic",
            solver="lbfgs",
            alpha=self.alpha,
            max_iter=self.max_iter,
            random_state=self.seed,
        )
        from threadpoolctl import threadpool_limits

        # one BLAS thread: a fixed summation order, so the same data give the same weights
        with warnings.catch_warnings(), threadpool_limits(1):
            warnings.simplefilter("ignore", ConvergenceWarning)
            clf.fit((X - self.mean_) / self.scale_, y_arr, sample_weight=sample_weight)
        self.classes_ = tuple(str(c) for c in clf.classes_)
        # scikit-learn stores W with inputs as rows (x @ W); keep that layout
        self.weights_ = [np.asarray(w, float) for w in clf.coefs_]
        self.biases_ = [np.asarray(b, float) for b in clf.intercepts_]
        self._sk = clf
        return self

    def _one_sample_layers(self) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """The layers for :meth:`predict_proba` of one sample: each hidden layer's weights and
        bias negated (contiguous), then the output layer's as they are.

        Negated, because the sigmoid needs ``-clip(a, -60, 60)`` of the activation ``a = h W +
        b``, and ``h (-W) + (-b)`` is ``-a`` to the bit (rounding to nearest is symmetric in
        sign, also in BLAS's fused multiply-adds) with ``clip`` symmetric: one array operation
        fewer per layer. Rebuilt when ``weights_`` or ``biases_`` hold other arrays (fit,
        load); arrays changed in place are not noticed (nothing here does that)."""
        key = (*self.weights_, *self.biases_)
        cached = self.__dict__.get("_one_sample")
        if (
            cached is None
            or len(cached[0]) != len(key)
            or any(a is not b for a, b in zip(cached[0], key, strict=True))
        ):
            pairs = list(zip(self.weights_, self.biases_, strict=True))
            layers = [(np.ascontiguousarray(-w), -b) for w, b in pairs[:-1]]
            layers.append((np.ascontiguousarray(pairs[-1][0]), pairs[-1][1]))
            cached = (key, layers)
            self._one_sample = cached
        return cached[1]

    def predict_proba(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """Class probabilities (N, C) or (C,) for one sample (Eqs. 1-4)."""
        if not self.fitted:
            raise RuntimeError("GestureMLP is not trained: call fit() or load() first")
        x = np.asarray(X, float)
        if x.ndim == 1 and len(self.classes_) > 2:
            return self._predict_one(x)
        # every step makes or works in place on a fresh array: at run time this is one frame,
        # where the cost is the number of array operations, not their size
        h = (np.asarray(X, float) - self.mean_) / self.scale_
        for w, b in zip(self.weights_[:-1], self.biases_[:-1], strict=True):
            h = _sigmoid(h @ w + b)
        z = h @ self.weights_[-1] + self.biases_[-1]
        if z.shape[-1] == 1:  # two classes: scikit-learn's single logistic output
            p1 = _sigmoid(z)
            return np.concatenate([1 - p1, p1], axis=-1)
        # softmax; the reductions are ndarray.max's and .sum's, without their Python wrappers
        z -= np.maximum.reduce(z, axis=-1, keepdims=True)
        np.exp(z, out=z)
        z /= np.add.reduce(z, axis=-1, keepdims=True)
        return z

    def _predict_one(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`predict_proba` of one sample (C,), the same numbers to the bit in fewer
        array operations (the input calls this once a frame, where a frame that comes alone
        pays several microseconds for each operation, not for its 67 or 32 values): ``np.dot``
        instead of the ``@`` ufunc (the same BLAS product), the negated hidden layers of
        :meth:`_one_sample_layers`, the clip as numpy's ``clip`` ufunc (np.clip's Python
        wrapper costs more than the clipping) and reductions to scalars."""
        layers = self._one_sample_layers()
        h = (x - self.mean_) / self.scale_
        for w, b in layers[:-1]:
            a = np.dot(h, w)  # -(h W)
            a += b  # -(h W + b)
            _clip(a, -60.0, 60.0, out=a)
            np.exp(a, out=a)
            a += 1.0
            h = np.divide(1.0, a, out=a)
        w, b = layers[-1]
        z = np.dot(h, w)
        z += b
        z -= np.maximum.reduce(z)
        np.exp(z, out=z)
        z /= np.add.reduce(z)
        return z

    def predict(self, X: NDArray[np.float64]) -> NDArray[np.str_]:
        """Most probable label per sample."""
        p = self.predict_proba(np.atleast_2d(X))
        return np.asarray(self.classes_)[np.argmax(p, axis=1)]

    def _meta(self) -> dict[str, Any]:
        return {
            "classes": list(self.classes_),
            "layers": len(self.weights_),
            "hidden": list(self.hidden),
            "features": self.features,
            "provenance": self.provenance,
            **({"decision": self.decision.as_dict()} if self.decision else {}),
        }

    def save(self, path: str | Path) -> None:
        """Write the model: ``.json`` (format 2: text, floats written exactly, so the same
        weights give the same bytes) or anything else as ``.npz`` (format 1)."""
        if Path(path).suffix == ".json":
            doc = {
                "format": "sparsectl-gesture-mlp/2",
                **self._meta(),
                "mean": self.mean_.tolist(),
                "scale": self.scale_.tolist(),
                "weights": [w.tolist() for w in self.weights_],
                "biases": [b.tolist() for b in self.biases_],
            }
            Path(path).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
            return
        arrays: dict[str, Any] = {f"w{i}": w for i, w in enumerate(self.weights_)}
        arrays.update({f"b{i}": b for i, b in enumerate(self.biases_)})
        meta = {"format": "sparsectl-gesture-mlp/1", **self._meta()}
        with open(path, "wb") as fh:
            arrays.update(__meta__=np.array(json.dumps(meta)), mean=self.mean_, scale=self.scale_)
            np.savez(fh, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> GestureMLP:
        """Read a model written by :meth:`save` (either format).

        Raises ValueError naming the file when it is not a saved gesture model.
        """
        try:
            if Path(path).suffix == ".json":
                doc = json.loads(Path(path).read_text(encoding="utf-8"))
                if not isinstance(doc, dict) or doc.get("format") != "sparsectl-gesture-mlp/2":
                    raise ValueError("not a saved gesture model (format sparsectl-gesture-mlp/2)")
                mean = np.asarray(doc["mean"], float)
                scale = np.asarray(doc["scale"], float)
                weights = [np.asarray(w, float) for w in doc["weights"]]
                biases = [np.asarray(b, float) for b in doc["biases"]]
                meta = doc
            else:
                with np.load(path, allow_pickle=False) as z:
                    meta = json.loads(str(z["__meta__"]))
                    if meta.get("format") != "sparsectl-gesture-mlp/1":
                        raise ValueError("not a saved gesture model")
                    mean, scale = z["mean"], z["scale"]
                    weights = [z[f"w{i}"] for i in range(meta["layers"])]
                    biases = [z[f"b{i}"] for i in range(meta["layers"])]
            # format-1 files written before models named their features: the input size says
            features = meta.get("features") or {20: "bending+geometry"}.get(len(mean), "bending")
            obj = cls(hidden=meta["hidden"], features=features)
            obj.classes_ = tuple(str(c) for c in meta["classes"])
            obj.provenance = dict(meta.get("provenance", {}))
            if meta.get("decision") is not None:
                obj.decision = DecisionRule(**meta["decision"])
        except (KeyError, TypeError, OSError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from None
        obj.mean_, obj.scale_ = mean, scale
        obj.weights_, obj.biases_ = weights, biases
        return obj


class ProbabilitySmoother:
    """Causal moving average of the class probabilities over the last ``window_s`` seconds.

    Tracking drops fingers for tens of frames at a time; averaging the probabilities over a
    fraction of a second before taking the top class bridges such gaps at the cost of that
    much latency. ``window_s = 0`` passes each frame through unchanged.
    """

    def __init__(self, window_s: float = 0.0) -> None:
        if window_s < 0:
            raise ValueError("window_s must be >= 0")
        self.window_s = float(window_s)
        self.reset()

    def reset(self) -> None:
        from collections import deque

        self._buf: deque[tuple[float, NDArray[np.float64]]] = deque()
        self._sum: NDArray[np.float64] | None = None

    def update(self, t: float, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """Add the probabilities of the frame at time t (s); returns the window's mean."""
        if self.window_s == 0.0:
            return p
        buf = self._buf
        if buf and t < buf[-1][0]:  # time went back (a replay loop): start over
            self.reset()
            buf = self._buf
        buf.append((t, p))
        self._sum = p.copy() if self._sum is None else self._sum + p
        while buf and buf[0][0] <= t - self.window_s:
            self._sum = self._sum - buf.popleft()[1]
        return np.asarray(self._sum / len(buf), dtype=np.float64)


class Debouncer:
    """Accepts a new label only after ``n`` consecutive frames spanning ``hold_s`` seconds, or
    after ``sure_n`` consecutive frames of it at ``sure_confidence`` or more (0: no such path).

    A frame without a label (None: unsure) or below ``min_confidence`` breaks a run; a frame of
    the run's label below ``sure_confidence`` only restarts the count of sure frames. The
    accepted label and the mean confidence of the run that established it are reported.
    """

    def __init__(
        self,
        n: int = 5,
        min_confidence: float = 0.6,
        hold_s: float = 0.0,
        sure_n: int = 0,
        sure_confidence: float = 1.0,
    ) -> None:
        if n < 1:
            raise ValueError("Debouncer needs n >= 1")
        if sure_n < 0:
            raise ValueError("Debouncer needs sure_n >= 0")
        self.n = int(n)
        self.min_confidence = float(min_confidence)
        self.hold_s = float(hold_s)
        self.sure_n = int(sure_n)
        self.sure_confidence = float(sure_confidence)
        self.reset()

    def reset(self) -> None:
        self.current: str | None = None
        self.confidence = 0.0
        self._cand: str | None = None
        self._run = 0
        self._sure_run = 0
        self._t0 = 0.0
        self._conf_sum = 0.0

    def update(
        self, label: str | None, confidence: float, t: float = 0.0
    ) -> tuple[str | None, bool]:
        """Feed one frame at time t (s); returns (accepted label, whether it changed now)."""
        if label is None or confidence < self.min_confidence:
            self._cand, self._run, self._sure_run, self._conf_sum = None, 0, 0, 0.0
            return self.current, False
        sure = confidence >= self.sure_confidence
        if label == self._cand:
            self._run += 1
            self._sure_run = self._sure_run + 1 if sure else 0
            self._conf_sum += confidence
        else:
            self._cand, self._run, self._conf_sum, self._t0 = label, 1, confidence, t
            self._sure_run = int(sure)
        if label == self.current:
            self.confidence = confidence
            return self.current, False
        if (self._run >= self.n and t - self._t0 >= self.hold_s - 1e-9) or (
            self.sure_n and self._sure_run >= self.sure_n
        ):
            self.current = label
            self.confidence = self._conf_sum / self._run
            return self.current, True
        return self.current, False
