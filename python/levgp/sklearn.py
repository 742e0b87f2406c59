"""scikit-learn estimators over the levgp binding.

- LeveragedGPRegressor: a robust GP regressor (fit / predict(return_std, return_cov) / score) that
  drops into Pipeline, GridSearchCV and cross_val_score, and passes check_estimator.
- LeveragedGPOutlierDetector: the same fit seen as an outlier detector with scikit-learn's
  conventions (fit_predict gives +1 inlier / -1 outlier, decision_function < 0 for outliers).

Both fit exactly what `levgp fit` fits with the same settings (same starting kernel, same options;
a test checks that the predictions agree bit for bit), so that results move between the command
line and Python.
"""
import copy
import os
import tempfile

import numpy as np
from sklearn.base import BaseEstimator, OutlierMixin, RegressorMixin
from sklearn.utils.validation import check_is_fitted

from . import _levgp

__all__ = ["LeveragedGPRegressor", "LeveragedGPOutlierDetector"]

_KERNELS = ("auto", "se", "matern12", "matern32", "matern52", "wendland")
# Short names of --hyper (and of Kernel.hyperparameters) and the Kernel property each sets.
_HYPER_PROPERTIES = {"g2": "signal_variance", "l2": "length_scale2", "radius": "support_radius",
                     "w2": "noise_variance"}


def _threads(n_jobs):
    # scikit-learn's n_jobs: None or -1 mean "all cores", which is the library's 0 (OpenMP's
    # default); other negative values are not meaningful for one OpenMP region.
    if n_jobs is None or n_jobs == -1:
        return 0
    if not isinstance(n_jobs, (int, np.integer)) or n_jobs < 1:
        raise ValueError(f"n_jobs must be None, -1 or a positive integer, got {n_jobs!r}")
    return int(n_jobs)


def _seed(random_state):
    # The library takes a 64-bit seed. None is the command line's default seed (1), so that an
    # estimator without random_state fits what `levgp fit` fits; a RandomState draws one.
    if random_state is None:
        return 1
    if isinstance(random_state, (int, np.integer)):
        if random_state < 0:
            raise ValueError(f"random_state must be non-negative, got {random_state}")
        return int(random_state)
    if isinstance(random_state, np.random.RandomState):
        return int(random_state.randint(0, 2**31 - 1))
    raise ValueError(f"random_state must be None, an int or a RandomState, got {random_state!r}")


def _summary_dict(summary):
    """What the fit did, as plain Python values (picklable, printable)."""
    return {
        "success": summary.success,
        "message": summary.message,
        "solver": summary.solver,
        "start": summary.start,
        "alternations": summary.alternations,
        "final_objective": summary.final_objective,
        "final_log_marginal_likelihood": summary.final_log_marginal_likelihood,
        "sparsity": summary.sparsity,
        "jitter": summary.jitter,
        "seconds": summary.seconds,
        "robust_scores": np.asarray(summary.robust.scores, dtype=float),
        "brief_report": summary.brief_report(),
        "full_report": summary.full_report(),
    }


class _LeveragedGPBase(BaseEstimator):
    """Parameters and fit shared by the regressor and the detector (see LeveragedGPRegressor)."""

    def __init__(self, kernel="auto", hyperparameters=None, fit_hyperparameters=False,
                 lambda_=None, method=None, regularizer="l1", hyper_start="robust",
                 modulation="smooth", solver="auto", ard=False, flag_threshold=None,
                 random_state=None, n_jobs=None, neighbours=None):
        self.kernel = kernel
        self.hyperparameters = hyperparameters
        self.fit_hyperparameters = fit_hyperparameters
        self.lambda_ = lambda_
        self.method = method
        self.regularizer = regularizer
        self.hyper_start = hyper_start
        self.modulation = modulation
        self.solver = solver
        self.ard = ard
        self.flag_threshold = flag_threshold
        self.random_state = random_state
        self.n_jobs = n_jobs
        self.neighbours = neighbours

    # `lambda_` ends in an underscore like a fitted attribute (it is the binding's and the command
    # line's name for the regulariser weight), so "fitted" is said explicitly.
    def __sklearn_is_fitted__(self):
        return hasattr(self, "model_")

    def _more_tags(self):
        return {"multioutput": True, "requires_y": True}

    # ---- the fit, exactly as `levgp fit` builds it (src/cli/fit.cc) -------------------------

    def _start_kernel(self, X, Y):
        """The starting kernel and whether the robust start should compare Matern candidates."""
        hyper = dict(self.hyperparameters) if self.hyperparameters is not None else {}
        choose = False
        if isinstance(self.kernel, _levgp.Kernel):
            kernel = copy.deepcopy(self.kernel)  # never the caller's object
        elif isinstance(self.kernel, str) and self.kernel in _KERNELS:
            name = self.kernel
            if name == "auto":
                # As --kernel auto: the compact kernel when a radius is given or CHOLMOD is
                # asked for, else SE with the Matern kernels as the robust start's candidates.
                compact = "radius" in hyper or self.solver == "cholmod"
                name, choose = ("wendland", False) if compact else ("se", True)
            kernel = _levgp.Kernel.initial(name, X, Y)
        else:
            raise ValueError(f"kernel must be one of {', '.join(_KERNELS)} or a levgp.Kernel, "
                             f"got {self.kernel!r}")
        if self.ard and not kernel.input_scales:
            kernel.input_scales = [1.0] * X.shape[1]
        if "smoothness" in hyper:
            if kernel.type != "wendland":
                raise ValueError("hyperparameters: 'smoothness' is for the wendland kernel only")
            kernel = _levgp.Kernel.wendland(kernel.signal_variance, kernel.support_radius,
                                            kernel.noise_variance, int(hyper["smoothness"]))
        scales = list(kernel.input_scales)
        for key, value in hyper.items():
            if key == "smoothness":
                continue
            value = float(value)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"hyperparameters: {key} must be positive and finite, got {value}")
            if key.startswith("scale") and key[5:].isdigit() and 1 <= int(key[5:]) <= len(scales):
                scales[int(key[5:]) - 1] = value
            elif key in _HYPER_PROPERTIES and (key == "radius") == (kernel.type == "wendland"):
                setattr(kernel, _HYPER_PROPERTIES[key], value)
            else:
                raise ValueError(f"hyperparameters: unknown key {key!r} for the {kernel.name} "
                                 f"kernel (expected {', '.join(kernel.hyperparameter_names)})")
        kernel.input_scales = scales
        kernel.validate(X.shape[1])
        return kernel, choose

    def _options(self, choose_kernel):
        options = {"modulation": self.modulation, "solver": self.solver,
                   "regularizer": self.regularizer, "seed": _seed(self.random_state),
                   "threads": _threads(self.n_jobs)}
        if self.method is not None:
            options["method"] = self.method
        if self.lambda_ is not None:
            options["lambda_"] = float(self.lambda_)
        if self.hyper_start not in ("robust", "plain"):
            raise ValueError(f"hyper_start must be 'robust' or 'plain', got {self.hyper_start!r}")
        # As the command line: without given hyperparameters nobody tuned the kernel, so fit it.
        fit_hyper = bool(self.fit_hyperparameters) or self.hyperparameters is None
        options["fit_hyperparameters"] = fit_hyper
        options["robust_start"] = self.hyper_start == "robust"
        if choose_kernel and fit_hyper:
            options["kernel_candidates"] = ["matern12", "matern32", "matern52"]
        if self.flag_threshold is not None:
            options["flag_threshold"] = float(self.flag_threshold)
        if self.neighbours is not None:
            options["neighbours"] = int(self.neighbours)
        return _levgp.Options(**options)

    def _fit(self, X, y, groups):
        X, y = self._validate_data(X, y, multi_output=True, y_numeric=True, dtype=np.float64,
                                   ensure_min_samples=2)
        Y = y.reshape(-1, 1) if y.ndim == 1 else y
        if groups is not None:
            groups = np.asarray(groups).ravel()
            if groups.shape[0] != X.shape[0]:
                raise ValueError(f"groups has {groups.shape[0]} entries for {X.shape[0]} samples")
            # Group labels of any type become ids 0, 1, ... in order of first appearance, as
            # --tie-leverage-by numbers a column's values.
            _, first, inverse = np.unique(groups, return_index=True, return_inverse=True)
            order = np.argsort(np.argsort(first))
            groups = [int(order[i]) for i in inverse]
        kernel, choose = self._start_kernel(X, Y)
        model = _levgp.LeveragedGP(kernel, self._options(choose))
        summary = model.fit(X, Y, groups=groups)
        self.model_ = model
        self.kernel_ = model.kernel
        self.hyperparameters_ = dict(model.kernel.hyperparameters)
        self.leverage_ = model.leverage
        self.outlier_mask_ = self.leverage_ < 0.5
        self.summary_ = _summary_dict(summary)
        self.n_outputs_ = Y.shape[1]
        self._y_1d = y.ndim == 1
        return self

    def _check_X(self, X):
        check_is_fitted(self)
        return self._validate_data(X, reset=False, dtype=np.float64)

    # ---- pickling: the binding's model is saved as its model file (predictions bit for bit) ----

    def __getstate__(self):
        state = super().__getstate__() if hasattr(super(), "__getstate__") else self.__dict__
        state = dict(state)
        if "model_" in state:
            with tempfile.TemporaryDirectory() as directory:
                path = os.path.join(directory, "model.json")
                state["model_"].save(path)
                with open(path) as stream:
                    state["model_"] = stream.read()
        return state

    def __setstate__(self, state):
        state = dict(state)
        if isinstance(state.get("model_"), str):
            with tempfile.TemporaryDirectory() as directory:
                path = os.path.join(directory, "model.json")
                with open(path, "w") as stream:
                    stream.write(state["model_"])
                state["model_"] = _levgp.LeveragedGP.load(path)
        if hasattr(super(), "__setstate__"):
            super().__setstate__(state)
        else:
            self.__dict__.update(state)


class LeveragedGPRegressor(RegressorMixin, _LeveragedGPBase):
    """Robust Gaussian-process regression with leverages (levgp), as a scikit-learn regressor.

    Every training sample gets a leverage in [0, 1]; outliers end with leverage 0 and no longer
    pull the fit. The defaults are those of `levgp fit`: the kernel chosen and fitted by the robust
    start (SE or Matern), binary leverages by the flip search with the l1 objective.

    Parameters
    ----------
    kernel : {"auto", "se", "matern12", "matern32", "matern52", "wendland"} or levgp.Kernel
        The base kernel ("auto": SE, or a Matern kernel if the robust start finds it likelier;
        the compact Wendland kernel with solver="cholmod"). A levgp.Kernel is used as given
        (its hyperparameters are the start, fitted unless hyperparameters is a dict and
        fit_hyperparameters is False).
    hyperparameters : dict or None, default None
        Kernel hyperparameters by short name, as `levgp fit --hyper`: {"g2", "l2", "w2"} (SE,
        Matern), {"g2", "radius", "w2", "smoothness"} (Wendland), "scale1".. with ard. Keys not
        given keep the data-driven start. None: all fitted from the data-driven start.
    fit_hyperparameters : bool, default False
        With a hyperparameters dict: fit them too, starting there (`--fit-hyper`). Without one
        they are always fitted.
    lambda_ : float or None, default None
        Regulariser weight: the log-likelihood gain a sample must bring to be kept (`--lambda`).
        None: the method's library default. Larger values flag fewer samples.
    method : {None, "binary", "proximal", "none"}, default None
        Leverage optimiser: the binary flip search, the paper's proximal PLM over [0, 1], or
        "none" for the plain GP (leverages fixed at 1, the same hyperparameter fit). None: binary
        for regularizer "l1", proximal otherwise.
    regularizer : {"l1", "l2", "none"}, default "l1"
    hyper_start : {"robust", "plain"}, default "robust"
        Fitted hyperparameters from the robust start (trimmed maximum likelihood, outliers
        cannot move them) or by maximum likelihood on all samples (`--hyper-start`).
    modulation : {"smooth", "linear"}, default "smooth"
    solver : {"auto", "dense", "cholmod", "full-scale", "vecchia"}, default "auto"
        "vecchia": the nearest-neighbour likelihood and kriging (`--solver vecchia`).
    ard : bool, default False
        One length scale per input column, fitted.
    flag_threshold : float or None, default None
        Robust standard deviations beyond which the robust start flags a sample (None: the
        library's 4.81, a Student-t clean law at a false-alarm rate of 1e-3).
    random_state : int, RandomState or None, default None
        Seed of the fit's random choices (`--seed`; None is the command line's default, 1).
    neighbours : int or None, default None
        solver "vecchia": earlier samples each sample is conditioned on (`--neighbours`; None:
        the library's 15).
    n_jobs : int or None, default None
        OpenMP threads (None or -1: all cores).

    Attributes
    ----------
    model_ : levgp.LeveragedGP
        The fitted model of the binding (save it with model_.save(path); `levgp predict` reads it).
    leverage_ : ndarray (n_samples,)
    outlier_mask_ : ndarray of bool (n_samples,)
        leverage_ < 0.5: the samples the fit flagged.
    kernel_ : levgp.Kernel
        The fitted kernel; hyperparameters_ is its {short name: value} dict.
    summary_ : dict
        What the fit did (message, solver, objective, log marginal likelihood, sparsity, the
        robust start's per-sample scores, brief_report and full_report).
    n_features_in_, n_outputs_ : int
    """

    def fit(self, X, y, groups=None):
        """Fits on X (n, d) and y (n,) or (n, m). groups: one label per sample; samples with
        equal labels (one demonstration) share one leverage. Returns self."""
        return self._fit(X, y, groups)

    def predict(self, X, return_std=False, return_cov=False, include_noise=False):
        """Predictive mean at X; with return_std also the standard deviation, with return_cov
        the joint covariance (n*, n*).

        The uncertainty is that of the latent function (as GaussianProcessRegressor without a
        WhiteKernel); include_noise=True adds the noise variance, the uncertainty of a new
        observation. Several outputs have one correlation and each its own scale: the standard
        deviation is (n*, m) and the covariance (n*, n*, m), as GaussianProcessRegressor's."""
        if return_std and return_cov:
            raise ValueError("at most one of return_std and return_cov can be requested")
        X = self._check_X(X)
        mean, variance, noisy_variance = self.model_.predict(X)
        if self._y_1d:
            mean = mean[:, 0]
        if return_std:
            std = np.sqrt(noisy_variance if include_noise else variance)
            return mean, std[:, 0] if self._y_1d else std
        if return_cov:
            covariance = self.model_.predict_covariance(X)
            if include_noise:
                covariance = covariance + self.kernel_.noise_variance * np.eye(X.shape[0])
            if self._y_1d:
                return mean, covariance
            scale2 = np.asarray(self.model_.output_scale) ** 2
            return mean, covariance[:, :, None] * scale2[None, None, :]
        return mean


class LeveragedGPOutlierDetector(OutlierMixin, _LeveragedGPBase):
    """The leveraged GP as an outlier detector with scikit-learn's conventions.

    Outliers of a regression are outliers of y given X, so every method takes y too. fit_predict
    returns the fit's own flags (+1 inlier, -1 outlier: leverage_ >= 0.5). decision_function and
    score_samples rank samples, new ones too, by their standardised residual from the fitted
    model's prediction, z = sqrt(mean over outputs of (y - mean)^2 / (variance + noise)):
    score_samples = -z, decision_function = score_samples - offset_ (negative for outliers) with
    offset_ = -flag_threshold (4.81 by default, the robust start's own threshold), and
    predict(X, y) is its sign. Parameters and attributes as LeveragedGPRegressor.
    """

    def fit(self, X, y, groups=None):
        self._fit(X, y, groups)
        threshold = self.flag_threshold
        if threshold is None:
            threshold = _levgp.Options().flag_threshold
        self.offset_ = -float(threshold)
        return self

    def fit_predict(self, X, y, groups=None):
        """+1 (inlier) or -1 (outlier) per training sample: the fit's flags."""
        self.fit(X, y, groups)
        return np.where(self.outlier_mask_, -1, 1)

    def score_samples(self, X, y):
        """-z, the negative standardised residual of y at X (lower is more abnormal)."""
        X = self._check_X(X)
        y = np.asarray(y, dtype=np.float64)
        Y = y.reshape(-1, 1) if y.ndim == 1 else y
        if Y.shape != (X.shape[0], self.n_outputs_):
            raise ValueError(f"y has shape {y.shape}, expected ({X.shape[0]}, {self.n_outputs_})"
                             " or (n,) for one output")
        mean, _, noisy_variance = self.model_.predict(X)
        z2 = ((Y - mean) ** 2 / noisy_variance).mean(axis=1)
        return -np.sqrt(z2)

    def decision_function(self, X, y):
        """score_samples - offset_: negative for outliers, positive for inliers."""
        return self.score_samples(X, y) - self.offset_

    def predict(self, X, y):
        """+1 / -1 per sample by the sign of decision_function (new samples too)."""
        return np.where(self.decision_function(X, y) < 0, -1, 1)
