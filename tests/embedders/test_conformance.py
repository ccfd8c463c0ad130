"""scikit-learn's estimator checks on every built-in embedder."""

from __future__ import annotations

import pytest

from sparsectl.plugins.embedders.hlle import HLLEEmbedder
from sparsectl.registry import registry

# every built-in embedder the registry lists (tests/test_builtin_conformance.py runs the
# sparsectl kit on them; here they meet scikit-learn's own estimator checks)
ALL = sorted(
    (
        i.cls
        for i in registry.discover("sparsectl.embedders")
        if i.distribution == "sparsectl" and i.ok
    ),
    key=lambda c: c.name(),
)


def test_the_registry_lists_the_embedders_of_the_seeds():
    names = {cls.name() for cls in ALL}
    assert {"pca", "isomap", "hlle", "windowed-isomap", "st-isomap", "mvu", "bp-isomap"} <= names


# ------------------------------------------------------------------ scikit-learn's checks

_TEMPORAL = (
    "sklearn calls fit(X, y): y arrives as `times`, and unordered labels are rejected as "
    "timestamps (times must be non-decreasing)"
)


# measured: these are exactly the checks that call fit(X, y) with a non-monotonic y
_TEMPORAL_FAILS = (
    "check_dict_unchanged",
    "check_dont_overwrite_parameters",
    "check_dtype_object",
    "check_estimators_dtypes",
    "check_estimators_fit_returns_self",
    "check_estimators_overwrite_params",
    "check_estimators_pickle",
    "check_f_contiguous_array_estimator",
    "check_fit2d_1feature",
    "check_fit2d_predict1d",
    "check_fit_check_is_fitted",
    "check_fit_idempotent",
    "check_methods_sample_order_invariance",
    "check_methods_subset_invariance",
    "check_n_features_in",
    "check_n_features_in_after_fitting",
    "check_pipeline_consistency",
    "check_readonly_memmap_input",
    "check_transformer_data_not_an_array",
    "check_transformer_general",
    "check_transformer_preserve_dtypes",
)


def _expected_failures(est):
    """Checks that do not apply to a 2-D control-space embedder, with the reason."""
    out = {
        # the control space is always 2-D: sklearn's checks with 1 feature still work, but
        # n_components is not a parameter and output shape is fixed
        "check_transformer_n_iter": "no n_iter_: not an iterative solver",
        "check_fit_score_takes_y": "sparsectl's Embedder contract is fit(X, times=None, "
        "graph=None): the second argument is the frames' timestamps, not y",
    }
    name = est.name()
    if name in ("windowed-isomap", "st-isomap"):
        for c in _TEMPORAL_FAILS:
            out[c] = _TEMPORAL
    return out


def _sklearn_cases():
    # small neighbourhoods and bases: sklearn's check data has 20-30 samples
    cases = []
    for cls in ALL:
        params = {}
        fields = cls.Config.model_fields
        if "n_neighbors" in fields:
            params["n_neighbors"] = 6 if cls is HLLEEmbedder else 5
        if "n_eigenvectors" in fields:
            params["n_eigenvectors"] = 4
        cases.append(cls(**params))
    return cases


def _ids(est):
    return est.name()


@pytest.mark.parametrize("est", _sklearn_cases(), ids=_ids)
def test_sklearn_estimator_checks(est):
    from sklearn.utils.estimator_checks import check_estimator

    results = check_estimator(est, expected_failed_checks=_expected_failures(est), on_fail=None)
    failed = [r for r in results if r["status"] == "failed"]
    assert not failed, "\n".join(
        f"{r['check_name']}: {type(r['exception']).__name__}: {r['exception']}" for r in failed
    )
