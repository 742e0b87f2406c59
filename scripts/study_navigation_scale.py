#!/usr/bin/python3
"""Study for docs/experiments.md (navigation at 2,000 trajectories): the oracle's policy on clean
demonstrations with ONE kernel, fitted by scikit-learn on a 2,000-sample subsample (SE, ARD), then
conditioned on all samples by the exact dense GP, the full-scale model with several inducing-point
and taper sizes, and the Wendland kernel on CHOLMOD with the same ARD scales at several radii.
Prints each one's expected return against the expert's.

  PYTHONPATH=build/python OMP_WAIT_POLICY=passive scripts/study_navigation_scale.py 2000 11
"""
import sys
import time

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

import levgp

trajectories, seed = int(sys.argv[1]), int(sys.argv[2])
problem = levgp.make_navigation_problem(trajectories=trajectories, outlier_rate=0.0, seed=seed)
X = levgp.policy_features(problem.states)
offset, scale = problem.actions.mean(0), problem.actions.std(0)
Y = (problem.actions - offset) / scale
expert = levgp.navigation_return(problem)
rows = np.random.default_rng(seed).choice(len(X), min(2000, len(X)), replace=False)
start = ConstantKernel(1.0) * RBF(np.ones(4), (1e-3, 1e3)) + WhiteKernel(0.1, (1e-6, 10))
fitted = GaussianProcessRegressor(start).fit(X[rows], Y[rows]).kernel_
g2 = fitted.k1.k1.constant_value
scales = list(fitted.k1.k2.length_scale)
w2 = fitted.k2.noise_level
print(f"kernel fitted on the subsample: {fitted}; expert {expert:.3f}", flush=True)


def report(name, kernel, **options):
    started = time.time()
    gp = levgp.LeveragedGP(kernel, levgp.Options(fit_hyperparameters=False, threads=2, **options))
    gp.condition(X, Y, np.ones(len(X)))
    value = levgp.navigation_return(
        problem, lambda s: gp.predict(levgp.policy_features(s))[0] * scale + offset)
    print(f"{name:36s} {value:.3f} ({value / expert:.0%} of the expert) "
          f"{time.time() - started:.1f} s", flush=True)


se = levgp.Kernel.se(g2, 1.0, w2)
se.input_scales = scales
report("exact (dense)", se, solver="dense")
for m, taper in [(400, 50), (400, 200), (1000, 50), (1000, 200), (400, 500)]:
    report(f"full-scale m={m} taper={taper}", se, solver="full-scale", inducing_points=m,
           taper_neighbours=taper)
for radius in [2.0, 3.0, 4.0]:
    wendland = levgp.Kernel.wendland(g2, radius, w2, 1)
    wendland.input_scales = scales
    report(f"wendland radius {radius} (ARD units)", wendland, solver="cholmod")
