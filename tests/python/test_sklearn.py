"""Tests of levgp.sklearn: scikit-learn's own estimator checks, the estimator inside scikit-learn's
tools, the outlier-detector face, and the estimator against `levgp fit` bit for bit.

Run by ctest (test python_sklearn) with Debian's /usr/bin/python3 and scikit-learn 1.2, as
    LEVGP_CLI=<build>/levgp PYTHONPATH=<build>/python /usr/bin/python3 -m pytest tests/python/test_sklearn.py
"""
import json
import os
import pickle
import subprocess
import warnings

import numpy as np
import pytest

sklearn = pytest.importorskip("sklearn")

import levgp  # noqa: E402
from levgp.sklearn import LeveragedGPOutlierDetector, LeveragedGPRegressor  # noqa: E402
from sklearn.model_selection import GridSearchCV, KFold, cross_val_score  # noqa: E402
from sklearn.pipeline import make_pipeline  # noqa: E402
from sklearn.preprocessing import StandardScaler  # noqa: E402
from sklearn.utils.estimator_checks import check_estimator  # noqa: E402

CLI = os.environ.get("LEVGP_CLI")
needs_cli = pytest.mark.skipif(not CLI or not os.path.exists(CLI), reason="LEVGP_CLI not set")


def field(n=120, rate=0.15, seed=3):
    """A smooth field (levgp's generator, no outliers of its own) with gross errors of 2-4 in a
    `rate` share of the readings: (X, y, is_outlier, the clean problem)."""
    p = levgp.make_field_problem(sensors=n, outlier_rate=0.0, seed=seed, grid=10)
    rng = np.random.default_rng(seed)
    is_outlier = np.zeros(n, dtype=bool)
    is_outlier[rng.choice(n, int(round(rate * n)), replace=False)] = True
    y = p.outputs[:, 0].copy()
    y[is_outlier] += rng.choice([-1.0, 1.0], is_outlier.sum()) * rng.uniform(2, 4, is_outlier.sum())
    return p.inputs, y, is_outlier, p


def test_check_estimator():
    # scikit-learn's whole battery of estimator checks (cloning, pickling, dtypes, NaN and
    # sparse input refused, shapes, fitted-state checks, multi-output, idempotent fits, ...).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_estimator(LeveragedGPRegressor())


def test_pipeline_grid_search_and_cross_validation():
    X, y, _, _ = field(n=90)
    X = X * 100.0 + 5.0  # scales the scaler must undo
    pipeline = make_pipeline(StandardScaler(), LeveragedGPRegressor(kernel="se"))
    search = GridSearchCV(pipeline, {"leveragedgpregressor__lambda_": [1.0, 3.0, 10.0]},
                          cv=KFold(3, shuffle=True, random_state=0))
    search.fit(X, y)
    assert search.best_params_["leveragedgpregressor__lambda_"] in (1.0, 3.0, 10.0)
    assert np.isfinite(search.best_score_)
    scores = cross_val_score(pipeline, X, y, cv=KFold(3, shuffle=True, random_state=0))
    assert scores.shape == (3,) and np.all(np.isfinite(scores))
    # The robust fit beats the plain GP out of sample on data with 15 % outliers (R^2 on the
    # contaminated folds, so both are low; the ranking is what counts).
    plain = make_pipeline(StandardScaler(), LeveragedGPRegressor(kernel="se", method="none"))
    clean = field(n=90)[3]
    grid = clean.grid_inputs * 100.0 + 5.0
    truth = np.ravel(clean.grid_truth)
    robust_error = np.sqrt(np.mean((search.predict(grid) - truth) ** 2))
    plain_error = np.sqrt(np.mean((plain.fit(X, y).predict(grid) - truth) ** 2))
    assert robust_error < plain_error


def test_learned_attributes_and_predictions():
    X, y, is_outlier, _ = field()
    est = LeveragedGPRegressor().fit(X, y)
    assert est.n_features_in_ == 2 and est.n_outputs_ == 1
    assert est.leverage_.shape == (len(y),)
    np.testing.assert_array_equal(est.outlier_mask_, est.leverage_ < 0.5)
    recall = est.outlier_mask_[is_outlier].mean()
    precision = is_outlier[est.outlier_mask_].mean()
    assert recall > 0.8 and precision > 0.8, (recall, precision)
    assert isinstance(est.kernel_, levgp.Kernel)
    assert set(est.hyperparameters_) >= {"g2", "w2"}
    assert est.summary_["success"] and "Fit succeeded" in est.summary_["brief_report"]
    assert 0.0 < est.score(X[~is_outlier], y[~is_outlier]) <= 1.0
    mean, std = est.predict(X[:7], return_std=True)
    _, noisy_std = est.predict(X[:7], return_std=True, include_noise=True)
    _, cov = est.predict(X[:7], return_cov=True)
    assert mean.shape == (7,) and std.shape == (7,) and cov.shape == (7, 7)
    np.testing.assert_allclose(np.diag(cov), std ** 2, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(noisy_std ** 2, std ** 2 + est.kernel_.noise_variance, rtol=1e-12)
    np.testing.assert_allclose(cov, cov.T)
    assert np.linalg.eigvalsh(cov).min() > -1e-10
    with pytest.raises(ValueError):
        est.predict(X, return_std=True, return_cov=True)


def test_multi_output_groups_and_fixed_hyperparameters():
    X, y, _, _ = field(n=80)
    Y = np.column_stack([y, 2.0 * y + 1.0])
    est = LeveragedGPRegressor(kernel="se", hyperparameters={"g2": 1.0, "l2": 0.02, "w2": 0.01})
    est.fit(X, Y)
    assert est.predict(X).shape == (80, 2)
    # Fixed hyperparameters stay as given.
    assert est.hyperparameters_ == pytest.approx({"g2": 1.0, "l2": 0.02, "w2": 0.01}, rel=1e-14)
    groups = np.repeat(np.arange(20), 4).astype(str)  # labels of any type
    tied = LeveragedGPRegressor(kernel="se", method="proximal").fit(X, y, groups=groups)
    for g in range(20):
        assert np.all(tied.leverage_[4 * g:4 * g + 4] == tied.leverage_[4 * g])
    with pytest.raises(ValueError, match="unknown key"):
        LeveragedGPRegressor(kernel="se", hyperparameters={"radius": 1.0}).fit(X, y)
    with pytest.raises(ValueError, match="kernel must be"):
        LeveragedGPRegressor(kernel="rbf").fit(X, y)


def test_method_none_is_the_plain_gp():
    X, y, _, _ = field()
    plain = LeveragedGPRegressor(method="none").fit(X, y)
    assert np.all(plain.leverage_ == 1.0) and not plain.outlier_mask_.any()
    robust = LeveragedGPRegressor().fit(X, y)
    assert robust.outlier_mask_.any()
    # The outliers inflate the plain GP's noise: the same machinery, without the leverages.
    assert plain.kernel_.noise_variance > 3 * robust.kernel_.noise_variance


def test_pickle_and_clone_keep_predictions_bit_for_bit():
    X, y, _, _ = field(n=60)
    est = LeveragedGPRegressor(kernel="matern32").fit(X, y)
    restored = pickle.loads(pickle.dumps(est))
    np.testing.assert_array_equal(restored.predict(X), est.predict(X))
    np.testing.assert_array_equal(restored.leverage_, est.leverage_)
    assert restored.kernel_.log_hyperparameters.tolist() == est.kernel_.log_hyperparameters.tolist()
    clone = sklearn.base.clone(est)
    assert clone.get_params() == est.get_params() and not hasattr(clone, "model_")


def test_outlier_detector_face():
    from sklearn.metrics import roc_auc_score

    X, y, is_outlier, _ = field(n=150)
    detector = LeveragedGPOutlierDetector()
    labels = detector.fit_predict(X, y)
    assert set(np.unique(labels)) == {-1, 1}
    np.testing.assert_array_equal(labels == -1, detector.outlier_mask_)
    scores = detector.decision_function(X, y)
    # decision_function ranks the true outliers first, and its sign agrees with the fit's flags.
    assert roc_auc_score(is_outlier, -scores) > 0.95
    assert np.mean((scores < 0) == (labels == -1)) > 0.95
    np.testing.assert_array_equal(detector.predict(X, y), np.where(scores < 0, -1, 1))
    np.testing.assert_allclose(detector.score_samples(X, y) - detector.offset_, scores)
    assert detector.offset_ == -levgp.Options().flag_threshold
    with pytest.raises(ValueError, match="shape"):
        detector.decision_function(X, np.zeros(3))


# ---- against the command line, bit for bit ----------------------------------------------------


def cli_predictions(tmp_path, X, Y, fit_flags, groups=None):
    names = [f"x{k + 1}" for k in range(X.shape[1])]
    outputs = [f"y{k + 1}" for k in range(Y.shape[1])]
    columns, values = names + outputs, np.column_stack([X, Y])
    if groups is not None:
        columns, values = columns + ["demo"], np.column_stack([values, groups])
    data, test = str(tmp_path / "train.csv"), str(tmp_path / "test.csv")
    levgp.write_csv(data, columns, values)
    levgp.write_csv(test, names, X[::3] + 0.01)
    model, out = str(tmp_path / "model.json"), str(tmp_path / "pred.csv")
    report = str(tmp_path / "report.json")
    subprocess.run([CLI, "fit", "--data", data, "--inputs", ",".join(names), "--outputs",
                    ",".join(outputs), "--model", model, "--report", report, "--quiet",
                    *fit_flags], check=True)
    subprocess.run([CLI, "predict", "--model", model, "--data", test, "--out", out], check=True)
    header, predicted = levgp.read_csv(out)
    means = predicted[:, [header.index(f"{o}_mean") for o in outputs]]
    variances = predicted[:, header.index(f"{outputs[0]}_var")]
    with open(report) as stream:
        leverage = np.asarray(json.load(stream)["leverage"])
    return X[::3] + 0.01, means, variances, leverage


@needs_cli
@pytest.mark.parametrize("flags, params", [
    ([], {}),  # the defaults: kernel auto, hyperparameters by the robust start, binary search
    (["--method", "none"], {"method": "none"}),
    (["--kernel", "matern52", "--hyper", "g2=1.5,l2=0.03,w2=0.02", "--method", "proximal",
      "--regularizer", "l2", "--lambda", "2", "--seed", "7"],
     {"kernel": "matern52", "hyperparameters": {"g2": 1.5, "l2": 0.03, "w2": 0.02},
      "method": "proximal", "regularizer": "l2", "lambda_": 2.0, "random_state": 7}),
    (["--kernel", "se", "--hyper-start", "plain", "--ard", "--lambda", "4"],
     {"kernel": "se", "hyper_start": "plain", "ard": True, "lambda_": 4.0}),
    (["--solver", "vecchia", "--neighbours", "8"], {"solver": "vecchia", "neighbours": 8}),
], ids=["defaults", "method-none", "proximal-l2-fixed-hyper", "plain-start-ard", "vecchia"])
def test_estimator_equals_cli_bit_for_bit(tmp_path, flags, params):
    X, y, _, _ = field(n=90)
    Y = y[:, None]
    test_x, cli_mean, cli_var, cli_leverage = cli_predictions(tmp_path, X, Y, flags)
    est = LeveragedGPRegressor(**params).fit(X, y)
    mean, std = est.predict(test_x, return_std=True)
    np.testing.assert_array_equal(est.leverage_, cli_leverage)
    np.testing.assert_array_equal(mean, cli_mean[:, 0])
    np.testing.assert_array_equal(std, np.sqrt(cli_var))


@needs_cli
def test_estimator_equals_cli_with_groups_and_two_outputs(tmp_path):
    X, y, _, _ = field(n=80)
    Y = np.column_stack([y, np.cos(3 * X[:, 0])])
    groups = np.repeat(np.arange(20), 4)
    _, cli_mean, _, cli_leverage = cli_predictions(tmp_path, X, Y, ["--tie-leverage-by", "demo"],
                                                   groups=groups)
    est = LeveragedGPRegressor().fit(X, Y, groups=groups)
    np.testing.assert_array_equal(est.leverage_, cli_leverage)
    np.testing.assert_array_equal(est.predict(X[::3] + 0.01), cli_mean)


def test_docs_python_md(tmp_path, monkeypatch):
    """docs/python.md's Python blocks, run in order in one namespace, as a reader would."""
    source = os.environ.get("LEVGP_SOURCE_DIR",
                            os.path.join(os.path.dirname(__file__), "..", ".."))
    with open(os.path.join(source, "docs", "python.md")) as stream:
        text = stream.read()
    blocks = [block.split("```", 1)[0] for block in text.split("```python\n")[1:]]
    assert len(blocks) >= 5
    monkeypatch.chdir(tmp_path)
    namespace = {}
    for block in blocks:
        exec(compile(block, "docs/python.md", "exec"), namespace)  # noqa: S102
    assert namespace["gp"].outlier_mask_.sum() == 15
    assert os.path.exists(tmp_path / "fit.png")
