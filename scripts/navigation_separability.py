#!/usr/bin/python3
"""How well can outlier trajectories be told apart at all? An upper bound for docs/experiments.md:
an oracle GP (scikit-learn, SE with ARD, hyperparameters from 2,000 samples) is fitted on half of
the INLIER trajectories; the other half and every outlier trajectory are scored by the sum over
their samples and outputs of squared standardised residuals (noisy predictive). Prints the recall
reachable at precision 0.9 and 0.8 per trajectory, and per sample at precision 0.9.

  PYTHONPATH=build/python OMP_WAIT_POLICY=passive scripts/navigation_separability.py \
      2000 11 0.2 other-map
"""
import sys

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

import levgp

trajectories, seed = int(sys.argv[1]), int(sys.argv[2])
rate, kinds = float(sys.argv[3]), sys.argv[4].split(",")
p = levgp.make_navigation_problem(trajectories=trajectories, outlier_rate=rate, seed=seed,
                                  outlier_kinds=kinds)
X = levgp.policy_features(p.states)
bad = p.is_outlier
trajectory = np.array(p.trajectory)
Y = (p.actions - p.actions[~bad].mean(0)) / p.actions[~bad].std(0)
rng = np.random.default_rng(0)
inlier_ids = np.unique(trajectory[~bad])
rng.shuffle(inlier_ids)
train = np.isin(trajectory, inlier_ids[: len(inlier_ids) // 2])
rows = rng.choice(np.flatnonzero(train), min(2000, train.sum()), replace=False)
start = ConstantKernel(1.0) * RBF(np.ones(4), (1e-3, 1e3)) + WhiteKernel(0.1, (1e-6, 10))
fitted = GaussianProcessRegressor(start).fit(X[rows], Y[rows]).kernel_
gp = GaussianProcessRegressor(fitted, optimizer=None).fit(X[train], Y[train])
test = ~train
mean, sd = gp.predict(X[test], return_std=True)
sd = sd if sd.ndim == 2 else sd[:, None]
z2 = (((Y[test] - mean) / sd) ** 2).sum(1)


def recall_at(scores, is_bad, precision):
    order = np.argsort(-scores)
    hits = np.cumsum(is_bad[order])
    reached = hits / np.arange(1, len(order) + 1) >= precision
    return (hits / is_bad.sum())[reached].max() if reached.any() else 0.0


ids = np.unique(trajectory[test])
per_trajectory = np.bincount(trajectory[test], z2, minlength=trajectories)[ids]
bad_trajectory = np.bincount(trajectory[test], bad[test], minlength=trajectories)[ids] > 0
print(f"{trajectories} trajectories, seed {seed}, {rate:.0%} {','.join(kinds)}: trajectory recall "
      f"{recall_at(per_trajectory, bad_trajectory, 0.9):.3f} at precision 0.9, "
      f"{recall_at(per_trajectory, bad_trajectory, 0.8):.3f} at 0.8; sample recall "
      f"{recall_at(z2, bad[test], 0.9):.3f} at precision 0.9 (kernel {fitted})")
