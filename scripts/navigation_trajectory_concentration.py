#!/usr/bin/python3
"""Prototype for issue 12 (docs/experiments.md): concentration on whole trajectories. Start from
all trajectories; each step fits an SE-ARD kernel (scikit-learn, 1,500 samples of the kept ones),
scores every kept trajectory by its leave-one-trajectory-out residual from the kept ones,
alpha_G^T (K^-1_GG)^-1 alpha_G summed over outputs, and every other trajectory by the Mahalanobis
norm of its residual under the kept ones' predictive, then keeps the half with the lowest scores.
Stops when the kept set repeats, or after 6 steps. Prints, for the final scores, the recall reachable at precision
0.9 and what chi-square thresholds (10 degrees of freedom) flag. Dense: about 4 minutes a step at
2,000 trajectories on 2 cores.

  PYTHONPATH=build/python OMP_WAIT_POLICY=passive scripts/navigation_trajectory_concentration.py \
      2000 11 0.2 other-map
"""
import sys
import time

import numpy as np
import scipy.linalg as sl
from scipy.stats import chi2
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

import levgp

trajectories, seed = int(sys.argv[1]), int(sys.argv[2])
rate, kinds = float(sys.argv[3]), sys.argv[4].split(",")
p = levgp.make_navigation_problem(trajectories=trajectories, outlier_rate=rate, seed=seed,
                                  outlier_kinds=kinds)
X = levgp.policy_features(p.states)
trajectory = np.array(p.trajectory)
Y = (p.actions - p.actions.mean(0)) / p.actions.std(0)
bad = np.bincount(trajectory, p.is_outlier) > 0
rng = np.random.default_rng(seed)


def fit_kernel(kept):
    rows = np.flatnonzero(kept[trajectory])
    rows = rng.choice(rows, min(1500, len(rows)), replace=False)
    start = ConstantKernel(1.0) * RBF(np.ones(4), (1e-3, 1e3)) + WhiteKernel(0.1, (1e-6, 10))
    return GaussianProcessRegressor(start).fit(X[rows], Y[rows]).kernel_


def scores(kept, kernel):
    rows = np.flatnonzero(kept[trajectory])
    noise = kernel.k2.noise_level
    K = kernel.k1(X[rows]) + noise * np.eye(len(rows))
    factor = sl.cho_factor(K)
    alpha = sl.cho_solve(factor, Y[rows])
    P = sl.cho_solve(factor, np.eye(len(rows)))
    where = {sample: k for k, sample in enumerate(rows)}
    result = np.zeros(trajectories)
    for t in range(trajectories):
        group = np.flatnonzero(trajectory == t)
        if kept[t]:
            g = [where[i] for i in group]
            result[t] = np.trace(alpha[g].T @ np.linalg.solve(P[np.ix_(g, g)], alpha[g]))
        else:
            cross = kernel.k1(X[group], X[rows])
            cov = (kernel.k1(X[group]) + noise * np.eye(len(group)) -
                   cross @ sl.cho_solve(factor, cross.T))
            residual = Y[group] - cross @ alpha
            result[t] = np.trace(residual.T @ np.linalg.solve(cov, residual))
    return result


kept = np.ones(trajectories, bool)
half = trajectories // 2
for step in range(6):
    started = time.time()
    kernel = fit_kernel(kept)
    score = scores(kept, kernel)
    new = np.zeros(trajectories, bool)
    new[np.argsort(score)[:half]] = True
    print(f"step {step}: w2 {kernel.k2.noise_level:.3f}, outliers kept {(kept & bad).sum()}, "
          f"changed {(new != kept).sum()}, {time.time() - started:.0f} s", flush=True)
    if (new == kept).all():
        break
    kept = new
for alpha in [1e-2, 1e-3, 1e-4]:
    flagged = score > chi2.ppf(1 - alpha, 10)
    print(f"chi-square 1 - {alpha}: {flagged.sum()} flagged, recall "
          f"{(flagged & bad).sum() / bad.sum():.3f}, precision "
          f"{(flagged & bad).sum() / max(flagged.sum(), 1):.3f}")
order = np.argsort(-score)
hits = np.cumsum(bad[order])
reached = hits / np.arange(1, trajectories + 1) >= 0.9
print(f"{rate:.0%} {','.join(kinds)}: recall at precision 0.9: "
      f"{(hits / bad.sum())[reached].max() if reached.any() else 0.0:.3f}")
