"""PCA: the rank-2 linear map z = A (x - mu) of seed 001, equation 1."""

from __future__ import annotations

import typing
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugin import config_init
from sparsectl.plugins.embedders._base import BaseEmbedder, MappingConfig
from sparsectl.types import FloatArray

__all__ = ["PCAEmbedder"]


@config_init
class PCAEmbedder(BaseEmbedder["PCAEmbedder.Config"]):
    """Principal components analysis onto the two directions of largest variance.

    Fitted attributes: ``mean_`` (D,), ``components_`` (2, D) orthonormal rows,
    ``explained_variance_`` (2,), ``explained_variance_ratio_`` (2,), ``embedding_`` (N, 2).
    ``to_control`` is the exact linear map; ``to_pose`` uses ``to_pose_method``.
    """

    class Config(MappingConfig):
        type: Literal["pca"] = "pca"
        whiten: bool = Field(
            False, description="Scale each axis to unit variance (an isotropic cursor range)."
        )

    min_samples = 2

    def _fit(self, X: FloatArray, times: Any, graph: Any, cfg: Any) -> None:
        self.mean_ = X.mean(axis=0)
        Xc = X - self.mean_
        _, s, Vt = np.linalg.svd(Xc, full_matrices=False)
        comps = np.zeros((2, X.shape[1]))
        k = min(2, Vt.shape[0])
        comps[:k] = Vt[:k]
        # deterministic signs: the largest |loading| of each axis is positive
        for r in range(k):
            j = int(np.argmax(np.abs(comps[r])))
            if comps[r, j] < 0:
                comps[r] = -comps[r]
        var = np.zeros(2)
        var[:k] = s[:k] ** 2 / max(X.shape[0] - 1, 1)
        total = float((s**2).sum()) / max(X.shape[0] - 1, 1)
        self.components_ = comps
        self.explained_variance_ = var
        self.explained_variance_ratio_ = var / total if total > 0 else np.zeros(2)
        self.embedding_ = self._project(X)

    def _scale(self) -> FloatArray:
        if not self.whiten:
            return np.ones(2)
        v = self.explained_variance_
        return np.where(v > 0, 1.0 / np.sqrt(np.where(v > 0, v, 1.0)), 0.0)

    def _project(self, P: FloatArray) -> FloatArray:
        return typing.cast(FloatArray, ((P - self.mean_) @ self.components_.T) * self._scale())

    def _to_control(self, P: FloatArray) -> FloatArray:
        return self._project(P)
