"""Tests of the levgp Python module against the C++ library as the command-line tool exposes it.

Run by ctest (test python_module) as
    LEVGP_CLI=<build>/levgp LEVGP_SOURCE_DIR=<source> PYTHONPATH=<build>/python \
        /usr/bin/python3 -m pytest tests/python
The C++ side of each comparison is the `levgp` CLI on the same CSV file: it links the same library
code, so values agree to the last bit where the computation is deterministic.
"""
import json
import os
import subprocess
import sys
import threading

import numpy as np
import pytest

import levgp

SOURCE_DIR = os.environ.get("LEVGP_SOURCE_DIR",
                            os.path.join(os.path.dirname(__file__), "..", ".."))
CLI = os.environ.get("LEVGP_CLI")

needs_cli = pytest.mark.skipif(not CLI or not os.path.exists(CLI), reason="LEVGP_CLI not set")


def run_cli(*args):
    """Runs the levgp tool; returns (exit code, stderr)."""
    proc = subprocess.run([CLI, *args], capture_output=True, text=True)
    return proc.returncode, proc.stderr


def cli_error(stderr):
    """The message of the tool's 'levgp: error: MESSAGE' line."""
    for line in stderr.splitlines():
        if line.startswith("levgp: error: "):
            return line[len("levgp: error: "):]
    raise AssertionError("no error line in: " + stderr)


@pytest.fixture(scope="module")
def field_csv(tmp_path_factory):
    """A field with outliers as a CSV file (x1, x2, y, is_outlier), read by both sides."""
    p = levgp.make_field_problem(sensors=200, outlier_rate=0.15, seed=5, grid=4)
    path = str(tmp_path_factory.mktemp("data") / "field.csv")
    levgp.write_csv(path, ["x1", "x2", "y", "is_outlier"],
                    np.column_stack([p.inputs, p.outputs, p.is_outlier.astype(float)]))
    return path


@pytest.fixture(scope="module")
def field(field_csv):
    columns, values = levgp.read_csv(field_csv)
    assert columns == ["x1", "x2", "y", "is_outlier"]
    return values[:, :2], values[:, 2:3], values[:, 3] > 0.5


def small_problem(seed=3, sensors=120):
    return levgp.make_field_problem(sensors=sensors, outlier_rate=0.15, seed=seed, grid=12)


# ---- module basics ---------------------------------------------------------------------------


def test_version():
    assert levgp.__version__ == levgp.version()
    expected = os.environ.get("LEVGP_EXPECTED_VERSION")
    if expected:
        assert levgp.__version__ == expected
    assert levgp.MODEL_FORMAT == "levgp-model" and levgp.MODEL_FORMAT_VERSION == 1


def test_kernel_factories_and_hyperparameters():
    k = levgp.Kernel.se(2.0, 0.04, 0.01)
    assert k.type == "se"
    assert k.hyperparameter_names == ["g2", "l2", "w2"]
    assert k.hyperparameters == pytest.approx({"g2": 2.0, "l2": 0.04, "w2": 0.01}, rel=1e-15)
    k.log_hyperparameters = np.log([1.0, 0.25, 0.1])
    assert k.signal_variance == pytest.approx(1.0) and k.noise_variance == pytest.approx(0.1)
    assert k.evaluate([0.0, 0.0], [0.0, 0.5]) == pytest.approx(np.exp(-0.5 * 0.25 / 0.25))
    w = levgp.Kernel.wendland(1.0, 0.3, 0.01, smoothness=2)
    assert w.type == "wendland" and w.smoothness == 2
    assert w.hyperparameter_names == ["g2", "radius", "w2"]
    assert w.evaluate([0.0, 0.0], [0.0, 0.31]) == 0.0
    assert "Kernel.se(" in repr(levgp.Kernel.se())
    m = levgp.Kernel.matern(1.5, 0.09, 0.01, nu=0.5)
    assert m.type == "matern" and m.name == "matern12" and m.smoothness == 0
    assert m.hyperparameter_names == ["g2", "l2", "w2"]
    assert m.evaluate([0.0, 0.0], [0.0, 0.6]) == pytest.approx(1.5 * np.exp(-2.0), rel=1e-14)
    assert "nu=0.5" in repr(m)
    line = np.array([[0.0], [1.0], [2.0]])
    assert levgp.Kernel.initial("matern52", line, np.ones((3, 1))).name == "matern52"
    with pytest.raises(ValueError, match="nu"):
        levgp.Kernel.matern(nu=1.0)
    with pytest.raises(ValueError, match="unknown kernel"):
        levgp.Kernel.initial("matern", np.zeros((2, 1)), np.ones((2, 1)))


# ---- values equal the C++ results ------------------------------------------------------------


@needs_cli
@pytest.mark.parametrize("kernel", ["se", "wendland", "matern32"])
def test_log_marginal_likelihood_equals_cli_evaluate(field, field_csv, tmp_path, kernel):
    inputs, outputs, _ = field
    if kernel == "se":
        k, spec = levgp.Kernel.se(1.0, 0.0144, 0.01), "g2=1,l2=0.0144,w2=0.01"
    elif kernel == "matern32":
        k, spec = levgp.Kernel.matern(1.0, 0.0144, 0.01, nu=1.5), "g2=1,l2=0.0144,w2=0.01"
    else:
        k, spec = levgp.Kernel.wendland(1.0, 0.3, 0.01), "g2=1,radius=0.3,w2=0.01"
    report = tmp_path / "r.json"
    code, err = run_cli("evaluate", "--data", field_csv, "--inputs", "x1,x2", "--outputs", "y",
                        "--kernel", kernel, "--hyper", spec, "--report", str(report))
    assert code == 0, err
    cpp = json.loads(report.read_text())
    ml = levgp.MarginalLikelihood(inputs, outputs, k)
    ev = ml.evaluate()
    assert ev.log_marginal_likelihood == cpp["log_marginal_likelihood"]
    # Gradients are OpenMP reductions whose summation order follows the thread schedule: equal to
    # rounding, not to the bit.
    np.testing.assert_allclose(ev.leverage_gradient, cpp["gradient"]["leverage"], rtol=1e-10,
                               atol=1e-10)
    names = k.hyperparameter_names
    np.testing.assert_allclose(ev.log_hyper_gradient,
                               [cpp["gradient"]["log_hyper"][n] for n in names], rtol=1e-10)
    assert ml.is_sparse == (cpp["solver"] == "cholmod")


def test_leverage_gradient_matches_finite_differences():
    p = small_problem(sensors=40)
    ml = levgp.MarginalLikelihood(p.inputs, p.outputs, levgp.Kernel.se(1.0, 0.0144, 0.01))
    g = np.full(40, 0.7)
    g[::3] = 0.4
    ev = ml.evaluate(g)
    h = 1e-6
    for i in (0, 5, 17):
        up, down = g.copy(), g.copy()
        up[i] += h
        down[i] -= h
        fd = (ml.evaluate(up, False, False).log_marginal_likelihood -
              ml.evaluate(down, False, False).log_marginal_likelihood) / (2 * h)
        assert ev.leverage_gradient[i] == pytest.approx(fd, rel=1e-5, abs=1e-6)


@needs_cli
def test_fit_and_predict_equal_cli(field, field_csv, tmp_path):
    inputs, outputs, _ = field
    model_path, pred_path = tmp_path / "m.json", tmp_path / "p.csv"
    code, err = run_cli("fit", "--data", field_csv, "--inputs", "x1,x2", "--outputs", "y",
                        "--model", str(model_path), "--quiet")
    assert code == 0, err
    # The CLI without --hyper: the data-driven initial kernel, hyperparameters fitted.
    gp = levgp.LeveragedGP(levgp.Kernel.initial("se", inputs, outputs), fit_hyperparameters=True)
    summary = gp.fit(inputs, outputs)
    assert summary.success
    cli_model, meta = levgp.load_model(str(model_path))
    assert meta["input_columns"] == ["x1", "x2"] and meta["output_columns"] == ["y"]
    # The hyperparameter fit follows the (OpenMP-reduced) gradients: equal to rounding.
    np.testing.assert_array_equal(gp.leverage, cli_model.leverage)
    for name, value in cli_model.kernel.hyperparameters.items():
        assert gp.kernel.hyperparameters[name] == pytest.approx(value, rel=1e-9)

    code, err = run_cli("predict", "--model", str(model_path), "--data", field_csv,
                        "--out", str(pred_path))
    assert code == 0, err
    columns, values = levgp.read_csv(str(pred_path))
    assert columns == ["y_mean", "y_var", "y_noisy_var"]
    mean, var, noisy = cli_model.predict(inputs)
    np.testing.assert_array_equal(values[:, 0], mean[:, 0])
    np.testing.assert_array_equal(values[:, 1], var[:, 0])
    np.testing.assert_array_equal(values[:, 2], noisy[:, 0])
    live_mean, live_var, _ = gp.predict(inputs)
    np.testing.assert_allclose(live_mean, mean, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(live_var, var, rtol=1e-6, atol=1e-9)


# ---- fit / predict / condition ------------------------------------------------------------------


def test_fit_flags_outliers_and_reconstructs():
    p = small_problem()
    gp = levgp.LeveragedGP(levgp.Kernel.se(1.0, 0.0144, 0.01))
    s = gp.fit(p.inputs, p.outputs)
    assert s.success and s.solver == "dense" and s.start == "residual"
    assert "Fit succeeded" in s.brief_report() and s.brief_report() in s.full_report()
    assert len(s.binary) >= 1 and s.binary[0].flagged == int(np.sum(gp.leverage < 0.5))
    recall, precision = levgp.detection_scores(gp.leverage, p.is_outlier, 0.5)
    assert recall > 0.5 and precision > 0.8
    mean, var, noisy = gp.predict(p.grid_inputs)
    assert mean.shape == (144, 1) and var.shape == (144, 1) and noisy.shape == (144, 1)
    np.testing.assert_allclose(noisy - var, gp.kernel.noise_variance, rtol=1e-12)
    plain = levgp.LeveragedGP(levgp.Kernel.se(1.0, 0.0144, 0.01))
    plain.condition(p.inputs, p.outputs, np.ones(len(p.inputs)))
    assert levgp.rmse(mean[:, 0], p.grid_truth) < levgp.rmse(plain.predict(p.grid_inputs)[0][:, 0],
                                                              p.grid_truth)


def test_options_reach_the_fit():
    p = small_problem(sensors=60)
    gp = levgp.LeveragedGP(levgp.Kernel.se(1.0, 0.0144, 0.01), regularizer="l2", lambda_=0.5,
                           start="jitter", seed=4, max_iterations=30)
    o = gp.options
    assert (o.method, o.regularizer, o.lambda_, o.start, o.seed) == ("proximal", "l2", 0.5,
                                                                     "jitter", 4)
    s = gp.fit(p.inputs, p.outputs)
    assert s.success and len(s.proximal) == 1 and s.proximal[0].iterations <= 30
    assert np.all((gp.leverage >= 0) & (gp.leverage <= 1))
    # Keyword arguments of fit update the options.
    s = gp.fit(p.inputs, p.outputs, method="proximal", regularizer="l1", lambda_=1.0)
    assert gp.options.regularizer == "l1" and s.success
    # Given start.
    start = np.ones(60)
    s = gp.fit(p.inputs, p.outputs, initial_leverage=start, start="given")
    assert s.start == "given"
    # Hyperparameters fitted.
    s = gp.fit(p.inputs, p.outputs, fit_hyperparameters=True, method="binary", start="residual")
    assert s.robust.steps >= 1 and s.robust.fits[0].iterations >= 1
    assert s.robust.samples == 60 and 0 <= s.robust.flagged < 60
    # The plain start alternates refits instead.
    s = gp.fit(p.inputs, p.outputs, robust_start=False)
    assert s.robust.steps == 0 and len(s.hyperparameters) >= 1


def test_linear_mean_follows_the_plane_far_from_the_data():
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 100, (200, 2))
    y = 5.0 + 0.2 * x[:, 0] - 0.1 * x[:, 1] + 0.1 * rng.normal(size=200)
    far = np.array([[400.0, 50.0]])  # the plane: 80
    means = {}
    for mean in ("constant", "linear"):
        gp = levgp.LeveragedGP(levgp.Kernel.se(1.0, 100.0, 0.01), mean=mean,
                               fit_hyperparameters=False)
        assert gp.options.mean == mean
        assert gp.fit(x, y).success
        means[mean] = gp.predict(far)[0][0, 0]
    assert abs(means["linear"] - 80.0) < 1.0
    assert abs(means["constant"] - 80.0) > 50.0
    with pytest.raises(ValueError, match="unknown mean"):
        levgp.LeveragedGP(levgp.Kernel.se(1.0, 100.0, 0.01), mean="quadratic")


def two_outputs_of_different_scales(n=80, seed=5, noise2=3.0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1.0, (n, 2))
    y = np.column_stack([np.sin(4.0 * x[:, 0]) + 0.1 * rng.normal(size=n),
                         30.0 * np.cos(3.0 * x[:, 1]) + 40.0 + noise2 * rng.normal(size=n)])
    return x, y


def test_two_outputs_predict_as_scikit_learns_normalize_y():
    """Oracle: with output_scale='standard' and all leverages 1, each output centred on its mean
    and scaled by its standard deviation, as GaussianProcessRegressor(normalize_y=True) with the
    same kernel (levgp's signal and noise variances in the first output's units, sklearn's in
    standardised ones)."""
    sk_gp = pytest.importorskip("sklearn.gaussian_process")
    kernels = pytest.importorskip("sklearn.gaussian_process.kernels")
    x, y = two_outputs_of_different_scales()
    test = np.random.default_rng(6).uniform(0.0, 1.0, (25, 2))
    g2, l2, w2 = 1.3, 0.09, 0.05  # standardised units
    sd = y.std(axis=0)
    kernel = (kernels.ConstantKernel(g2, constant_value_bounds="fixed")
              * kernels.RBF(np.sqrt(l2), length_scale_bounds="fixed")
              + kernels.WhiteKernel(w2, noise_level_bounds="fixed"))
    sk = sk_gp.GaussianProcessRegressor(kernel=kernel, alpha=0.0, optimizer=None,
                                        normalize_y=True).fit(x, y)
    sk_mean, sk_std = sk.predict(test, return_std=True)  # sk_std includes the WhiteKernel
    gp = levgp.LeveragedGP(levgp.Kernel.se(g2 * sd[0] ** 2, l2, w2 * sd[0] ** 2),
                           method="none", fit_hyperparameters=False, output_scale="standard")
    assert gp.fit(x, y).success
    np.testing.assert_allclose(gp.output_scale, sd / sd[0], rtol=1e-12)
    mean, _, noisy = gp.predict(test)
    np.testing.assert_allclose(mean, sk_mean, rtol=0, atol=1e-6 * np.abs(sk_mean).max())
    np.testing.assert_allclose(np.sqrt(noisy), sk_std, rtol=1e-6)
    # The same through the estimator's face: (n*, m) standard deviations.
    from levgp.sklearn import LeveragedGPRegressor
    est = LeveragedGPRegressor(kernel="se", method="none",
                               hyperparameters={"g2": 1.0, "l2": l2, "w2": 0.05})
    std = est.fit(x, y).predict(test, return_std=True)[1]
    assert std.shape == (25, 2)
    np.testing.assert_allclose(std[:, 1] / std[:, 0], est.model_.output_scale[1], rtol=1e-9)


def test_per_output_scales_give_each_output_its_own_noise():
    """The default (robust per-output scales) against one shared scale: on outputs of standard
    deviations about 0.7 and 24 whose noise is 2 % and 40 % of their variance, the shared model
    takes its noise from the larger output and smooths the first far too much (measured: RMSE
    0.035 against 0.102)."""
    x, y = two_outputs_of_different_scales(n=150, noise2=12.0)
    test = np.random.default_rng(7).uniform(0.0, 1.0, (400, 2))
    truth = np.sin(4.0 * test[:, 0])
    errors = {}
    for scale in ("robust", "shared"):
        gp = levgp.LeveragedGP(levgp.Kernel.se(1.0, 0.1, 0.1), method="none",
                               fit_hyperparameters=True, output_scale=scale)
        assert gp.fit(x, y).success
        errors[scale] = np.sqrt(np.mean((gp.predict(test)[0][:, 0] - truth) ** 2))
    assert errors["robust"] < 0.7 * errors["shared"], errors


def test_grouped_leverages():
    p = small_problem(sensors=60)
    groups = list(np.arange(60) // 6)
    gp = levgp.LeveragedGP(levgp.Kernel.se(1.0, 0.0144, 0.01))
    assert gp.options.method == "binary"  # the flip search ties groups
    gp.fit(p.inputs, p.outputs, groups=groups)
    g = gp.leverage.reshape(10, 6)
    np.testing.assert_array_equal(g, np.repeat(g[:, :1], 6, axis=1))
    assert set(np.unique(g)) <= {0.0, 1.0}
    # Until 24 December 2026 groups were an option; the message says where they go now.
    with pytest.raises(TypeError, match="pass it to fit"):
        levgp.LeveragedGP(levgp.Kernel.se(1.0, 0.0144, 0.01), groups=groups)
    with pytest.raises(ValueError, match="groups\\[0\\] is -1"):
        gp.fit(p.inputs, p.outputs, groups=[-1] + groups[1:])
    gp.fit(p.inputs, p.outputs, method="proximal", groups=groups)
    g = gp.leverage.reshape(10, 6)
    np.testing.assert_array_equal(g, np.repeat(g[:, :1], 6, axis=1))


def test_array_layouts_and_one_dimensional_outputs():
    p = small_problem(sensors=50)
    k = levgp.Kernel.se(1.0, 0.0144, 0.01)
    a, b, c = (levgp.LeveragedGP(k) for _ in range(3))
    a.fit(p.inputs, p.outputs)
    b.fit(np.ascontiguousarray(p.inputs), p.outputs[:, 0].copy())
    c.fit(np.asfortranarray(p.inputs).astype(np.float32).astype(np.float64), p.outputs)
    np.testing.assert_array_equal(a.leverage, b.leverage)
    np.testing.assert_array_equal(a.leverage, c.leverage)
    np.testing.assert_array_equal(a.predict(p.grid_inputs)[0], b.predict(p.grid_inputs)[0])


def test_predict_releases_the_gil():
    p = small_problem(sensors=80)
    gp = levgp.LeveragedGP(levgp.Kernel.se(1.0, 0.0144, 0.01))
    gp.fit(p.inputs, p.outputs)
    expected = gp.predict(p.grid_inputs)[0]
    results = [None] * 4

    def work(i):
        results[i] = gp.predict(p.grid_inputs)[0]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        np.testing.assert_array_equal(r, expected)


# ---- model files ----------------------------------------------------------------------------------


def test_save_load_bit_for_bit(tmp_path):
    p = small_problem()
    gp = levgp.LeveragedGP(levgp.Kernel.wendland(1.0, 0.35, 0.01), center_outputs=True)
    gp.fit(p.inputs, p.outputs)
    path = tmp_path / "model.json"
    gp.save(str(path), input_columns=["east", "north"], output_columns=["reading"],
            description="pytest")
    loaded, meta = levgp.load_model(str(path))
    assert meta == {"input_columns": ["east", "north"], "output_columns": ["reading"],
                    "description": "pytest"}
    for live, back in zip(gp.predict(p.grid_inputs), loaded.predict(p.grid_inputs)):
        np.testing.assert_array_equal(live, back)
    np.testing.assert_array_equal(gp.leverage, loaded.leverage)
    again = levgp.LeveragedGP.load(str(path))
    np.testing.assert_array_equal(again.predict(p.inputs)[0], gp.predict(p.inputs)[0])
    assert json.loads(path.read_text())["format_version"] == 1


@needs_cli
def test_model_file_errors_match_cli(tmp_path):
    p = small_problem(sensors=30)
    gp = levgp.LeveragedGP(levgp.Kernel.se(1.0, 0.0144, 0.01))
    gp.fit(p.inputs, p.outputs)
    good = tmp_path / "good.json"
    gp.save(str(good))
    text = good.read_text()
    doc = json.loads(text)
    doc["format_version"] = 2
    cases = {
        "truncated.json": text[: len(text) // 2],
        "version.json": json.dumps(doc),
        "corrupt.json": text.replace('"kernel"', '"kernel" 17', 1),
    }
    data = tmp_path / "t.csv"
    levgp.write_csv(str(data), ["x1", "x2"], p.inputs)
    for name, content in cases.items():
        path = tmp_path / name
        path.write_text(content)
        with pytest.raises(ValueError) as python_error:
            levgp.load_model(str(path))
        code, err = run_cli("predict", "--model", str(path), "--data", str(data),
                            "--out", str(tmp_path / "out.csv"))
        assert code == 2
        assert str(python_error.value) == cli_error(err)
    assert "format version 2 is not supported" in str(
        pytest.raises(ValueError, levgp.load_model, str(tmp_path / "version.json")).value)


# ---- errors arrive as exceptions with the library's message --------------------------------------


def test_bad_hyperparameter_message_is_the_library_message():
    # Kernel::IsValid's text, unchanged.
    with pytest.raises(ValueError, match="^signal variance g2 must be positive and finite$"):
        levgp.Kernel.se(-1.0, 0.0144, 0.01)
    k = levgp.Kernel.se()
    k.input_scales = [1.0, 2.0]
    with pytest.raises(ValueError) as error:
        k.validate(3)
    assert "scale" in str(error.value)


@needs_cli
def test_bad_csv_message_equals_cli(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("x1,x2,y\n0.1,0.2,0.3\n0.4,nan,0.5\n")
    with pytest.raises(ValueError) as python_error:
        levgp.read_csv(str(bad))
    code, err = run_cli("fit", "--data", str(bad), "--inputs", "x1,x2", "--outputs", "y",
                        "--model", str(tmp_path / "m.json"))
    assert code == 2
    assert str(python_error.value) == cli_error(err)
    assert ":3:2:" in str(python_error.value)


def test_input_errors_are_value_errors():
    p = small_problem(sensors=30)
    gp = levgp.LeveragedGP(levgp.Kernel.se(1.0, 0.0144, 0.01))
    with pytest.raises(ValueError, match="^30 input rows but 10 output rows$"):
        gp.fit(p.inputs, p.outputs[:10])
    with pytest.raises(ValueError, match="not fitted"):
        gp.predict(p.inputs)
    with pytest.raises(ValueError, match=r"^leverages must lie in \[-1, 1\]$"):
        gp.condition(p.inputs, p.outputs, np.full(30, 2.0))
    with pytest.raises(ValueError, match="^start_jitter must lie in"):
        levgp.Options(start_jitter=2.0).validate()
    with pytest.raises(ValueError, match="^start_jitter must lie in"):
        levgp.LeveragedGP(levgp.Kernel.se(), start_jitter=2.0).fit(p.inputs, p.outputs)
    with pytest.raises(ValueError, match="^method binary needs regularizer l1"):
        levgp.LeveragedGP(levgp.Kernel.se(), method="binary", regularizer="none")
    with pytest.raises(ValueError, match="^unknown regularizer 'l3'"):
        levgp.Options(regularizer="l3")
    with pytest.raises(TypeError, match="unknown option 'lambda'"):
        levgp.Options(**{"lambda": 1.0})
    gp.fit(p.inputs, p.outputs)
    with pytest.raises(ValueError, match="^test inputs have 3 columns"):
        gp.predict(np.zeros((4, 3)))
    inputs = p.inputs.copy()
    inputs[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        gp.fit(inputs, p.outputs)
    with pytest.raises(ValueError, match="need one leverage per sample"):
        levgp.MarginalLikelihood(p.inputs, p.outputs, levgp.Kernel.se()).evaluate(np.ones(3))


def test_numerical_failure_is_a_runtime_error():
    # Coincident inputs, no noise and a signal at the edge of double range: no jitter rescues K.
    x = np.zeros((20, 1))
    y = np.arange(20.0)[:, None]
    k = levgp.Kernel.se(1e308, 1.0, 1e-300)
    ml = levgp.MarginalLikelihood(x, y, k)
    with pytest.raises(RuntimeError) as error:
        ml.evaluate()
    assert "not positive definite" in str(error.value)
    gp = levgp.LeveragedGP(k)
    with pytest.raises(RuntimeError):
        gp.condition(x, y, np.ones(20))


# ---- experiments ------------------------------------------------------------------------------------


def test_field_problem_is_deterministic():
    a = levgp.make_field_problem(sensors=50, outlier_rate=0.2, seed=9, grid=8)
    b = levgp.make_field_problem(levgp.FieldOptions(sensors=50, outlier_rate=0.2, seed=9, grid=8))
    assert a.inputs.shape == (50, 2) and a.outputs.shape == (50, 1)
    assert a.grid_inputs.shape == (64, 2) and a.grid_truth.shape == (64,)
    assert a.is_outlier.dtype == bool and a.is_outlier.sum() == 10
    np.testing.assert_array_equal(a.outputs, b.outputs)
    np.testing.assert_array_equal(a.grid_truth, b.grid_truth)
    with pytest.raises(TypeError):
        levgp.make_field_problem(sensor=3)


# ---- the notebook-style example ------------------------------------------------------------------


def test_quickstart_writes_png(tmp_path):
    script = os.path.join(SOURCE_DIR, "examples", "python", "quickstart.py")
    proc = subprocess.run([sys.executable, script, "--out", str(tmp_path / "quickstart.png")],
                          capture_output=True, text=True, env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    png = (tmp_path / "quickstart.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10000
    assert "flagged" in proc.stdout


def test_field_experiment_equals_the_cli(tmp_path):
    rows = levgp.run_field_experiment(runs=2, outlier_rates=[0.0, 0.2], sensors=60,
                                      methods=["LfD-GP", "RLfD-bin"], seed=3, threads=1)
    code, stderr = run_cli("experiment", "field", "--runs", "2", "--outlier-rates", "0,0.2",
                           "--n", "60", "--methods", "LfD-GP,RLfD-bin", "--seed", "3",
                           "--threads", "1", "--out", str(tmp_path), "--quiet")
    assert code == 0, stderr
    lines = (tmp_path / "summary.csv").read_text().splitlines()
    header = lines[0].split(",")
    cli_rows = [dict(zip(header, line.split(","))) for line in lines[1:]]
    assert len(rows) == len(cli_rows) == 4
    for row, cli_row in zip(rows, cli_rows):
        assert row["method"] == cli_row["method"]
        assert row["rmse"] == float(cli_row["rmse_mean"])  # same code, same seeds: bit for bit
        assert row["recall"] == float(cli_row["recall_mean"])


def test_learners_by_name():
    assert "RLfD-bin" in levgp.learner_names() and "LfD-Trim" in levgp.learner_names()
    problem = levgp.make_field_problem(sensors=80, outlier_rate=0.1, seed=4, grid=6)
    learner = levgp.make_learner("LfD-Trim")
    learner.fit(problem.inputs, problem.outputs)
    mean = learner.predict(problem.grid_inputs)
    assert mean.shape == (36, 1) and np.all(np.isfinite(mean))
    assert learner.leverage.shape == (80,)
    with pytest.raises(ValueError, match="unknown"):
        levgp.make_learner("LfD-Magic")


# ---- the navigation experiment ---------------------------------------------------------------


def test_navigation_problem_is_deterministic_and_has_its_kinds():
    a = levgp.make_navigation_problem(trajectories=20, outlier_rate=0.3, seed=7,
                                      outlier_kinds=["novice", "adversary"])
    b = levgp.make_navigation_problem(levgp.NavigationOptions(
        trajectories=20, outlier_rate=0.3, seed=7, outlier_kinds=["novice", "adversary"]))
    assert a.states.shape == (100, 3) and a.actions.shape == (100, 2)
    assert a.starts.shape == (100, 3) and a.reward.shape == (101, 101)
    assert a.is_outlier.dtype == bool and a.is_outlier.sum() == 30  # 6 whole trajectories
    assert sorted(set(a.trajectory)) == list(range(20))
    np.testing.assert_array_equal(a.actions, b.actions)
    assert levgp.NavigationOptions(outlier_kinds=["adversary"]).outlier_kinds == ["adversary"]
    features = levgp.policy_features(a.states)
    np.testing.assert_allclose(features[:, 2] ** 2 + features[:, 3] ** 2, 1.0)
    with pytest.raises(ValueError, match="unknown outlier kind 'expert'"):
        levgp.make_navigation_problem(outlier_kinds=["expert"])
    with pytest.raises(TypeError):
        levgp.make_navigation_problem(trajectory=3)


def test_navigation_return_of_the_expert_and_of_python_policies():
    p = levgp.make_navigation_problem(trajectories=10, outlier_rate=0.0, seed=3)
    expert, paths = levgp.navigation_return(p, return_paths=True)
    assert len(paths) == 100 and paths[0].shape == (11, 3)
    np.testing.assert_array_equal(paths[0][0], p.starts[0])
    # Standing still (v clipped up to its smallest value, no turn) earns less than planning.
    still = levgp.navigation_return(p, lambda s: np.zeros((len(s), 2)))
    assert still < expert
    with pytest.raises(ValueError, match="n x 2"):
        levgp.navigation_return(p, lambda s: np.zeros((len(s), 3)))
    with pytest.raises(ValueError, match="the policy raised"):
        levgp.navigation_return(p, lambda s: 1 / 0)


def test_navigation_experiment_equals_the_cli(tmp_path):
    rows = levgp.run_navigation_experiment(runs=2, outlier_rates=[0.0, 0.2], trajectories=20,
                                           methods=["LfD-GP", "LfD-kNN"],
                                           outlier_kinds=["adversary"], seed=3, threads=1)
    code, stderr = run_cli("experiment", "navigation", "--runs", "2", "--outlier-rates", "0,0.2",
                           "--trajectories", "20", "--methods", "LfD-GP,LfD-kNN", "--seed", "3",
                           "--outlier-kinds", "adversary", "--threads", "1", "--out",
                           str(tmp_path), "--quiet")
    assert code == 0, stderr
    lines = (tmp_path / "summary.csv").read_text().splitlines()
    header = lines[0].split(",")
    cli_rows = [dict(zip(header, line.split(","))) for line in lines[1:]]
    assert len(rows) == len(cli_rows) == 6  # two methods and the expert, two rates
    for row, cli_row in zip(rows, cli_rows):
        assert row["method"] == cli_row["method"]
        assert row["expected_reward"] == float(cli_row["expected_reward_mean"])
        if row["method"] != "Expert":
            assert row["trajectory_recall"] == float(cli_row["trajectory_recall_mean"])
