#!/usr/bin/python3
"""How well can outlier trajectories be told apart at all? An upper bound for docs/experiments.md.

An oracle GP (scikit-learn, SE with ARD, hyperparameters from 2,000 clean samples) is conditioned
on one half of the INLIER trajectories and scores the other half; then the halves swap. Each
outlier trajectory is scored by one of the two folds (drawn at random), so that every trajectory
is scored once, by a model that never saw it, and the precision is over all trajectories, as the
robust fit must score them. A trajectory's score is the sum over its samples and outputs of
squared standardised residuals (noisy predictive). Prints the recall reachable at precision 0.9
and 0.8 per trajectory, the AUC, and the per-sample recall at precision 0.9.

(An earlier version scored only half of the inliers against all outliers, averaged over both
folds: fewer clean trajectories to mistake and less noisy outlier scores made its bound
optimistic, 0.93 against 0.89 for 20 % other-map.)

  PYTHONPATH=build/python OMP_WAIT_POLICY=passive scripts/navigation_separability.py \\
      2000 11 0.2 other-map
"""
import sys

import numpy as np
from scipy import stats
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

import levgp


def recall_at(scores, is_bad, precision):
    order = np.argsort(-scores)
    hits = np.cumsum(is_bad[order])
    reached = hits / np.arange(1, len(order) + 1) >= precision
    return (hits / is_bad.sum())[reached].max() if reached.any() else 0.0


trajectories, seed = int(sys.argv[1]), int(sys.argv[2])
rate, kinds = float(sys.argv[3]), sys.argv[4].split(",")
p = levgp.make_navigation_problem(trajectories=trajectories, outlier_rate=rate, seed=seed,
                                  outlier_kinds=kinds)
X = levgp.policy_features(p.states)
bad = np.asarray(p.is_outlier)
trajectory = np.asarray(p.trajectory)
Y = (p.actions - p.actions.mean(0)) / p.actions.std(0)
rng = np.random.default_rng(0)
inlier_ids = np.unique(trajectory[~bad])
rng.shuffle(inlier_ids)
halves = [inlier_ids[: len(inlier_ids) // 2], inlier_ids[len(inlier_ids) // 2:]]
outlier_ids = np.unique(trajectory[bad])
outlier_fold = rng.integers(0, 2, len(outlier_ids))
rows = rng.choice(np.flatnonzero(~bad), min(2000, (~bad).sum()), replace=False)
start = ConstantKernel(1.0) * RBF(np.ones(4), (1e-3, 1e3)) + WhiteKernel(0.1, (1e-6, 10))
fitted = GaussianProcessRegressor(start).fit(X[rows], Y[rows]).kernel_
sample_score = np.zeros(len(X))
for fold in range(2):
    train = np.isin(trajectory, halves[fold])
    test = np.isin(trajectory, halves[1 - fold]) | np.isin(trajectory,
                                                            outlier_ids[outlier_fold == fold])
    gp = GaussianProcessRegressor(fitted, optimizer=None).fit(X[train], Y[train])
    mean, sd = gp.predict(X[test], return_std=True)
    sd = sd if sd.ndim == 2 else sd[:, None]
    sample_score[test] = (((Y[test] - mean) / sd) ** 2).sum(1)

score = np.bincount(trajectory, sample_score, minlength=trajectories)
bad_trajectory = np.bincount(trajectory, bad, minlength=trajectories) > 0
auc = (stats.mannwhitneyu(score[bad_trajectory], score[~bad_trajectory]).statistic
       / bad_trajectory.sum() / (~bad_trajectory).sum())
print(f"{trajectories} trajectories, seed {seed}, {rate:.0%} {','.join(kinds)}: trajectory recall "
      f"{recall_at(score, bad_trajectory, 0.9):.3f} at precision 0.9, "
      f"{recall_at(score, bad_trajectory, 0.8):.3f} at 0.8, AUC {auc:.3f}; sample recall "
      f"{recall_at(sample_score, bad, 0.9):.3f} at precision 0.9 (kernel {fitted})")
