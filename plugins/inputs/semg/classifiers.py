"""Classifiers for sEMG feature windows: seed 003's AdaBoost-SVM, with LDA and SVM baselines.

:class:`AdaBoostSVM` is seed 003's Algorithm 1 (after Li, Wang and Sung's AdaBoostSVM): RBF-SVM
component classifiers trained on re-weighted samples, the kernel width sigma starting large
(a weak, almost linear learner) and decreased by ``sigma_step`` whenever a component's weighted
training error exceeds the limit (0.5), until ``sigma_min``; component weights alpha_t; several
classes by SAMME (Zhu et al. 2009), which for two classes is exactly the seed's binary rule.

Prediction does not go through scikit-learn's per-estimator ``predict``: the fitted support
vectors of every component are compiled into a few numpy arrays (:class:`CompiledSVC`) so that one
window is classified in tens of microseconds and a saved model is plain arrays (no pickle).

scikit-learn is imported inside functions only (importing this module stays cheap).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# --------------------------------------------------------------------------- compiled SVC


class CompiledSVC:
    """A fitted multi-class RBF SVC (one-vs-one, libsvm layout) as plain arrays.

    Attributes
    ----------
    sv : (S, d) support vectors.
    coef : (K-1, S) dual coefficients in libsvm's layout.
    intercept : (K(K-1)/2,) pair intercepts (libsvm's -rho), pairs (0,1), (0,2), ..., (K-2,K-1).
    n_support : (K,) support vectors per class, in order.
    gamma : RBF width, k(x, y) = exp(-gamma ||x - y||^2).
    classes : (K,) indices of this SVC's classes in the ensemble's ``classes_``.
    sv_index : (S,) row of each support vector in a shared reference matrix, or None.
    """

    def __init__(
        self,
        sv: FloatArray,
        coef: FloatArray,
        intercept: FloatArray,
        n_support: NDArray[np.int64],
        gamma: float,
        classes: NDArray[np.int64],
        sv_index: NDArray[np.int64] | None = None,
    ) -> None:
        self.sv = np.ascontiguousarray(sv, dtype=np.float64)
        self.sv_index = None if sv_index is None else np.asarray(sv_index, dtype=np.int64)
        self.coef = np.asarray(coef, dtype=np.float64)
        self.intercept = np.asarray(intercept, dtype=np.float64)
        self.n_support = np.asarray(n_support, dtype=np.int64)
        self.gamma = float(gamma)
        self.classes = np.asarray(classes, dtype=np.int64)
        self.sv_sq = np.einsum("ij,ij->i", self.sv, self.sv)
        k = len(self.classes)
        self._pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
        self._start = np.concatenate([[0], np.cumsum(self.n_support)])
        # Per pair: the signed coefficient of every SV (zero for SVs of other classes), so a pair's
        # decision is one matrix product: dec = K @ W[:, p] + b[p].
        w = np.zeros((self.sv.shape[0], len(self._pairs)))
        s = self._start
        for p, (i, j) in enumerate(self._pairs):
            w[s[i] : s[i + 1], p] = self.coef[j - 1, s[i] : s[i + 1]]
            w[s[j] : s[j + 1], p] = self.coef[i, s[j] : s[j + 1]]
        self._w = w
        self._pi = np.array([i for i, _ in self._pairs], dtype=np.int64)
        self._pj = np.array([j for _, j in self._pairs], dtype=np.int64)
        # votes = [dec > 0] @ A + [dec <= 0] @ B: pair p votes for i when its decision is
        # positive (libsvm's convention), else for j; matrix products count votes fast
        self._A = np.zeros((len(self._pairs), k))
        self._B = np.zeros((len(self._pairs), k))
        self._A[np.arange(len(self._pairs)), self._pi] = 1.0
        self._B[np.arange(len(self._pairs)), self._pj] = 1.0

    def pair_votes(self, dec: FloatArray) -> FloatArray:
        """(M, K) one-vs-one votes from pair decisions (M, P)."""
        pos = (dec > 0).astype(np.float64)
        return pos @ self._A + (1.0 - pos) @ self._B

    @classmethod
    def from_sklearn(
        cls,
        svc: Any,
        class_index: NDArray[np.int64],
        row_index: NDArray[np.int64] | None = None,
    ) -> CompiledSVC:
        """Compile a fitted ``sklearn.svm.SVC`` (rbf kernel, numeric gamma).

        ``row_index`` maps the rows the SVC was fitted on to rows of a reference matrix; the
        support vectors' reference rows are kept as ``sv_index``.
        """
        sv_index = None if row_index is None else np.asarray(row_index)[svc.support_]
        return cls(
            svc.support_vectors_,
            svc._dual_coef_,
            svc._intercept_,
            svc.n_support_,
            float(svc._gamma),
            class_index,
            sv_index,
        )

    def kernel(self, X: FloatArray) -> FloatArray:
        d2 = np.einsum("ij,ij->i", X, X)[:, None] + self.sv_sq[None, :] - 2.0 * (X @ self.sv.T)
        np.maximum(d2, 0.0, out=d2)
        return np.exp(-self.gamma * d2)

    def votes(self, X: FloatArray) -> FloatArray:
        """One-vs-one votes (M, K) of this SVC's own classes."""
        k = len(self.classes)
        m = X.shape[0]
        if k == 1:  # degenerate: a component that only ever saw one class
            return np.ones((m, 1))
        return self.pair_votes(self.kernel(X) @ self._w + self.intercept[None, :])

    def predict_index(self, X: FloatArray) -> NDArray[np.int64]:
        """Ensemble class indices (M,) (ties: the lowest class, as libsvm)."""
        return self.classes[np.argmax(self.votes(X), axis=1)]

    def to_arrays(self, prefix: str) -> dict[str, NDArray[Any]]:
        return {
            f"{prefix}sv": self.sv,
            f"{prefix}coef": self.coef,
            f"{prefix}intercept": self.intercept,
            f"{prefix}n_support": self.n_support,
            f"{prefix}gamma": np.array(self.gamma),
            f"{prefix}classes": self.classes,
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]], prefix: str) -> CompiledSVC:
        return cls(
            arrays[f"{prefix}sv"],
            arrays[f"{prefix}coef"],
            arrays[f"{prefix}intercept"],
            arrays[f"{prefix}n_support"],
            float(arrays[f"{prefix}gamma"]),
            arrays[f"{prefix}classes"],
        )


def make_adaboost_svm(**params: Any) -> Any:
    """Build an :class:`AdaBoostSVM` (imports scikit-learn)."""
    return adaboost_svm_class()(**params)


_CLASS_CACHE: dict[str, type] = {}


def adaboost_svm_class() -> type:
    """The :class:`AdaBoostSVM` estimator class (defined on first use, importing scikit-learn).

    Defining it lazily keeps ``import emg_classifiers`` free of scikit-learn while the class
    still derives from ``BaseEstimator``/``ClassifierMixin`` as scikit-learn's checks want.
    """
    if "adaboost" not in _CLASS_CACHE:
        _CLASS_CACHE["adaboost"] = _define_adaboost()
    return _CLASS_CACHE["adaboost"]


def _define_adaboost() -> type:
    from sklearn.base import BaseEstimator, ClassifierMixin

    class AdaBoostSVM(ClassifierMixin, BaseEstimator):
        """Seed 003's Algorithm 1: AdaBoost with RBF-SVM components of decreasing width.

        Parameters
        ----------
        sigma_ini : initial RBF width (large: weak components). In units of the feature scale
            when ``scale_sigma`` (see below).
        sigma_min : the loop ends when sigma falls to or below this.
        sigma_step : how much sigma decreases after a component's weighted error exceeds
            ``error_limit``.
        C : SVM soft-margin penalty; each sample's penalty is ``C * w_i * sum(sample_weight)``,
            so the mean penalty stays C as the boosting weights move.
        n_estimators : at most this many accepted components (the seed's loop has no cap, but a
            strong component at a fixed sigma can be accepted for ever).
        error_limit : the weighted error above which a component is rejected and sigma lowered
            (the seed: 0.5). None: SAMME's limit 1 - 1/K.
        scale_sigma : multiply the sigmas by sqrt(n_features) so that defaults suit standardised
            features of any dimension (the RMS distance of standardised data grows as sqrt(d)).

        Attributes
        ----------
        classes_ : (K,) class labels.
        estimator_weights_ : (T,) alpha_t of the accepted components.
        sigmas_ : (T,) the kernel width of each accepted component (absolute units).
        estimator_errors_ : (T,) their weighted training errors.
        n_rejected_ : how many trained components were rejected (error above the limit).
        components_ : the compiled components (:class:`CompiledSVC`).
        ensemble_ : the :class:`KernelEnsemble` that predicts.
        """

        def __init__(
            self,
            sigma_ini: float = 4.0,
            sigma_min: float = 0.25,
            sigma_step: float = 0.5,
            C: float = 10.0,
            n_estimators: int = 10,
            error_limit: float | None = 0.5,
            scale_sigma: bool = True,
        ) -> None:
            self.sigma_ini = sigma_ini
            self.sigma_min = sigma_min
            self.sigma_step = sigma_step
            self.C = C
            self.n_estimators = n_estimators
            self.error_limit = error_limit
            self.scale_sigma = scale_sigma

        def __sklearn_tags__(self) -> Any:
            tags = super().__sklearn_tags__()
            tags.input_tags.sparse = False
            return tags

        def fit(self, X: Any, y: Any, sample_weight: Any = None) -> AdaBoostSVM:
            """Boost RBF-SVM components on (X, y); returns self."""
            from sklearn.svm import SVC
            from sklearn.utils.multiclass import check_classification_targets
            from sklearn.utils.validation import _check_sample_weight, validate_data

            X, y = validate_data(self, X, y, dtype=np.float64)
            check_classification_targets(y)
            if not (self.sigma_ini > self.sigma_min > 0 and self.sigma_step > 0):
                raise ValueError(
                    "AdaBoostSVM needs sigma_ini > sigma_min > 0 and sigma_step > 0, got "
                    f"{self.sigma_ini}, {self.sigma_min}, {self.sigma_step}"
                )
            if self.n_estimators < 1 or self.C <= 0:
                raise ValueError("AdaBoostSVM needs n_estimators >= 1 and C > 0")
            self.classes_, yi = np.unique(y, return_inverse=True)
            k = len(self.classes_)
            if k < 2:
                raise ValueError(
                    f"AdaBoostSVM needs samples of at least 2 classes; got 1 class: "
                    f"{self.classes_[0]!r}"
                )
            sw = _check_sample_weight(sample_weight, X, dtype=np.float64)
            total = float(sw.sum())
            if total <= 0:
                raise ValueError("sample weights must not all be zero")
            w = sw / total
            limit = (1.0 - 1.0 / k) if self.error_limit is None else float(self.error_limit)
            scale = np.sqrt(X.shape[1]) if self.scale_sigma else 1.0
            sigma = float(self.sigma_ini)
            comps: list[CompiledSVC] = []
            alphas: list[float] = []
            sigmas: list[float] = []
            errors: list[float] = []
            rejected = 0
            last: CompiledSVC | None = None
            while sigma > self.sigma_min and len(comps) < self.n_estimators:
                s_abs = sigma * scale
                keep = w > 0  # libsvm drops zero-weight samples anyway; skip them explicitly
                svc = SVC(kernel="rbf", gamma=1.0 / (2.0 * s_abs**2), C=self.C)
                svc.fit(X[keep], yi[keep], sample_weight=w[keep] * total)
                comp = CompiledSVC.from_sklearn(
                    svc, svc.classes_.astype(np.int64), np.flatnonzero(keep)
                )
                last = comp
                wrong = comp.predict_index(X) != yi
                err = float(np.sum(w[wrong]))
                # the seed rejects err > 0.5; a component at exactly 0.5 has alpha = 0, leaves the
                # weights as they are and would be retrained identically for ever: reject it too
                if err >= limit - 1e-12:
                    rejected += 1
                    sigma -= self.sigma_step  # seed 003 step (3): weaker fit failed, sharpen it
                    continue
                e = min(max(err, 1e-10), 1.0 - 1e-10)
                # SAMME with the seed's factor 1/2: for K = 2 this is alpha = 1/2 ln((1-e)/e)
                alpha = 0.5 * (np.log((1.0 - e) / e) + np.log(k - 1.0))
                comps.append(comp)
                alphas.append(float(alpha))
                sigmas.append(s_abs)
                errors.append(err)
                if err <= 1e-10:
                    break  # perfect on the weighted set: further rounds learn nothing new
                # binary rule w * exp(-alpha y h) == w * exp(2 alpha [wrong]) after normalising
                w = w * np.exp(2.0 * alpha * wrong)
                w /= w.sum()
            if not comps:
                # every component was weaker than the limit down to sigma_min: keep the sharpest
                # one alone rather than fail (documented in docs/semg.md)
                assert last is not None
                comps, alphas, sigmas, errors = [last], [1.0], [self.sigma_min * scale], [1.0]
            self.components_ = comps
            self.estimator_weights_ = np.asarray(alphas)
            self.sigmas_ = np.asarray(sigmas)
            self.estimator_errors_ = np.asarray(errors)
            self.n_rejected_ = rejected
            used = np.unique(np.concatenate([c.sv_index for c in comps if c.sv_index is not None]))
            remap = np.full(X.shape[0], -1, dtype=np.int64)
            remap[used] = np.arange(len(used))
            for c in comps:
                assert c.sv_index is not None
                c.sv_index = remap[c.sv_index]
            self.ensemble_ = KernelEnsemble(X[used], comps, self.estimator_weights_, k)
            return self

        def _votes(self, X: Any) -> FloatArray:
            from sklearn.utils.validation import check_is_fitted, validate_data

            check_is_fitted(self, "ensemble_")
            X = validate_data(self, X, dtype=np.float64, reset=False)
            return self.ensemble_.votes(X)

        def predict_proba(self, X: Any) -> FloatArray:
            """Share of the alpha-weighted votes per class (rows sum to 1)."""
            v = self._votes(X)
            return v / v.sum(axis=1, keepdims=True)

        def decision_function(self, X: Any) -> FloatArray:
            """Alpha-weighted votes per class ((M,) for two classes: class 1 minus class 0)."""
            v = self._votes(X)
            return v[:, 1] - v[:, 0] if v.shape[1] == 2 else v

        def predict(self, X: Any) -> NDArray[Any]:
            """The class with the largest alpha-weighted vote (SAMME's arg max)."""
            votes = self._votes(X)
            return self.classes_[np.argmax(votes, axis=1)]

    AdaBoostSVM.__module__ = __name__
    AdaBoostSVM.__qualname__ = "AdaBoostSVM"
    return AdaBoostSVM


class _Group(NamedTuple):
    """The components of one kernel width, stacked (see :class:`KernelEnsemble`)."""

    gamma: float
    w: FloatArray  # (N, P) pair coefficients of every component on the reference rows
    b: FloatArray  # (P,) pair intercepts
    A: FloatArray  # (P, T*K) pair -> (component, class) when the decision is positive
    B: FloatArray  # (P, T*K) ... when it is not
    alphas: FloatArray  # (T,)


class KernelEnsemble:
    """Alpha-weighted votes of RBF-SVM components whose support vectors are training rows.

    Every AdaBoost-SVM component is trained on the same training matrix (only the sample
    weights differ), so their support vectors are rows of it. The squared distances to those
    rows are computed once per batch, the kernel once per distinct sigma, and every component's
    pair decisions come out of one matrix product per sigma. This is what makes a 10-component
    ensemble classify thousands of windows per second.

    Parameters
    ----------
    ref : (N, d) the training rows that are a support vector of at least one component.
    components : components with ``sv_index`` into ``ref``.
    alphas : (T,) component weights.
    n_classes : classes of the ensemble.
    """

    def __init__(
        self, ref: FloatArray, components: list[CompiledSVC], alphas: FloatArray, n_classes: int
    ) -> None:
        self.ref = np.ascontiguousarray(ref, dtype=np.float64)
        self.ref_sq = np.einsum("ij,ij->i", self.ref, self.ref)
        self.components = components
        self.alphas = np.asarray(alphas, dtype=np.float64)
        self.n_classes = n_classes
        k = n_classes
        # components that only ever saw one class vote for it whatever x is
        self._constant = np.zeros(k)
        self.groups: list[_Group] = []
        for gamma in sorted({c.gamma for c in components}):
            members = [t for t, c in enumerate(components) if c.gamma == gamma]
            members = [t for t in members if len(components[t].classes) > 1]
            for t in range(len(components)):
                if components[t].gamma == gamma and len(components[t].classes) == 1:
                    self._constant[components[t].classes[0]] += self.alphas[t]
            if not members:
                continue
            cols: list[FloatArray] = []
            bias: list[FloatArray] = []
            a_rows: list[FloatArray] = []
            b_rows: list[FloatArray] = []
            for slot, t in enumerate(members):
                c = components[t]
                if c.sv_index is None:
                    raise ValueError("KernelEnsemble components need sv_index")
                w = np.zeros((len(self.ref), c._w.shape[1]))
                np.add.at(w, c.sv_index, c._w)
                cols.append(w)
                bias.append(c.intercept)
                # pair p of component `slot` votes for global class (slot, classes[i or j])
                n_pairs = len(c._pi)
                pa = np.zeros((n_pairs, len(members) * k))
                pb = np.zeros((n_pairs, len(members) * k))
                pa[np.arange(n_pairs), slot * k + c.classes[c._pi]] = 1.0
                pb[np.arange(n_pairs), slot * k + c.classes[c._pj]] = 1.0
                a_rows.append(pa)
                b_rows.append(pb)
            self.groups.append(
                _Group(
                    gamma,
                    np.hstack(cols),
                    np.concatenate(bias),
                    np.vstack(a_rows),
                    np.vstack(b_rows),
                    self.alphas[members],
                )
            )

    def votes(self, X: FloatArray) -> FloatArray:
        """(M, K) alpha-weighted votes of the components.

        Per sigma: kernel -> every component's pair decisions (one product) -> every component's
        one-vs-one counts (two products into a (M, T, K) block) -> each component's winner
        (libsvm's tie rule: the lowest class) -> alpha-weighted one-hot sum.
        """
        m = X.shape[0]
        k = self.n_classes
        d2 = np.einsum("ij,ij->i", X, X)[:, None] + self.ref_sq[None, :] - 2.0 * (X @ self.ref.T)
        np.maximum(d2, 0.0, out=d2)
        v = np.tile(self._constant, (m, 1))
        for g in self.groups:
            dec = np.exp(-g.gamma * d2) @ g.w + g.b
            pos = (dec > 0).astype(np.float64)
            counts = (pos @ g.A + (1.0 - pos) @ g.B).reshape(m, len(g.alphas), k)
            winner = np.argmax(counts, axis=2)  # (M, T)
            v += np.einsum("mtk,t->mk", winner[..., None] == np.arange(k), g.alphas)
        return v

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        out: dict[str, NDArray[Any]] = {"ens_ref": self.ref, "ens_alphas": self.alphas}
        for t, c in enumerate(self.components):
            p = f"ens_c{t}_"
            assert c.sv_index is not None
            out.update(
                {
                    f"{p}sv_index": c.sv_index,
                    f"{p}coef": c.coef,
                    f"{p}intercept": c.intercept,
                    f"{p}n_support": c.n_support,
                    f"{p}gamma": np.array(c.gamma),
                    f"{p}classes": c.classes,
                }
            )
        return out

    @classmethod
    def from_arrays(
        cls, a: dict[str, NDArray[Any]], n_components: int, n_classes: int
    ) -> KernelEnsemble:
        ref = a["ens_ref"]
        comps = []
        for t in range(n_components):
            p = f"ens_c{t}_"
            idx = np.asarray(a[f"{p}sv_index"], dtype=np.int64)
            comps.append(
                CompiledSVC(
                    ref[idx],
                    a[f"{p}coef"],
                    a[f"{p}intercept"],
                    a[f"{p}n_support"],
                    float(a[f"{p}gamma"]),
                    a[f"{p}classes"],
                    sv_index=idx,
                )
            )
        return cls(ref, comps, a["ens_alphas"], n_classes)


def __getattr__(name: str) -> Any:
    # `from emg_classifiers import AdaBoostSVM` works (and imports scikit-learn then)
    if name == "AdaBoostSVM":
        return adaboost_svm_class()
    raise AttributeError(name)
