#!/usr/bin/python3
"""Issue 11's accuracy check of levgp's default fit at scale, tried as a user would (the CLI).

Field: a sample of an SE GP (g2 = 1, length scale L, random Fourier features), noise sd 0.05, N
uniform points on the unit square; RATE of the samples get a gross error (a spike of +-U(2, 5)).
RMSE of the predicted mean against the field on a 30 x 30 grid, for
  - levgp: `levgp fit` with every default, then `levgp predict --mean-only`;
  - levgp-clean: the same on the clean samples only (the issue's "same model on clean samples");
  - exact-true: the exact SE GP with the true hyperparameters on the clean samples (numpy, dense;
    n <= 20,000 only);
  - knn: scikit-learn's KNeighborsRegressor, k chosen by 5-fold CV from {5, 10, 20, 50};
  - local-gp: nearest-neighbour kriging with 50 neighbours and the true hyperparameters.
Prints one JSON object per line.

Usage: OMP_WAIT_POLICY=passive /usr/bin/python3 scripts/eval_full_scale.py N RATE SEED [L] [workdir]
"""
import json, os, subprocess, sys, time
import numpy as np
from scipy.spatial import cKDTree
from sklearn.model_selection import GridSearchCV
from sklearn.neighbors import KNeighborsRegressor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LEVGP = os.environ.get("LEVGP", os.path.join(ROOT, "build", "levgp"))


def field(rng, length, features=2000):
    W = rng.normal(0, 1 / length, (features, 2))
    B = rng.uniform(0, 2 * np.pi, features)
    return lambda X: np.sqrt(2.0 / features) * np.cos(X @ W.T + B).sum(1)


def write_csv(path, X, y=None):
    cols = [X[:, 0], X[:, 1]] + ([y] if y is not None else [])
    header = "x1,x2" + (",y" if y is not None else "")
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=header, comments="", fmt="%.17g")


def levgp_fit_predict(X, y, G, work, name, extra=()):
    data, model, report, out, grid = (os.path.join(work, name + s) for s in
                                      (".csv", ".json", "_report.json", "_pred.csv", "_grid.csv"))
    write_csv(data, X, y)
    write_csv(grid, G)
    t = time.time()
    subprocess.run([LEVGP, "fit", "--data", data, "--inputs", "x1,x2", "--outputs", "y",
                    "--model", model, "--report", report, "--quiet", *extra], check=True)
    fit_seconds = time.time() - t
    t = time.time()
    subprocess.run([LEVGP, "predict", "--model", model, "--data", grid, "--out", out,
                    "--mean-only"], check=True)
    predict_seconds = time.time() - t
    with open(report) as f:
        rep = json.load(f)
    mean = np.genfromtxt(out, delimiter=",", names=True)
    return mean["y_mean"], rep, fit_seconds, predict_seconds


def se(A, B, length, g2=1.0):
    d2 = ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)
    return g2 * np.exp(-0.5 * d2 / length ** 2)


def exact_gp(X, y, G, length, w2):
    K = se(X, X, length)
    K[np.diag_indices_from(K)] += w2
    alpha = np.linalg.solve(K, y)
    del K
    return se(G, X, length) @ alpha


def local_gp(X, y, G, length, w2, k=50):
    tree = cKDTree(X)
    _, idx = tree.query(G, k=k)
    P = X[idx]                                          # (q, k, 2): one 50 x 50 system per point
    K = np.exp(-0.5 * ((P[:, :, None] - P[:, None]) ** 2).sum(-1) / length ** 2) + w2 * np.eye(k)
    cross = np.exp(-0.5 * ((P - G[:, None]) ** 2).sum(-1) / length ** 2)
    return (cross * np.linalg.solve(K, y[idx][..., None])[..., 0]).sum(-1)


def knn(X, y, G):
    search = GridSearchCV(KNeighborsRegressor(), {"n_neighbors": [5, 10, 20, 50]}, cv=5,
                          scoring="neg_mean_squared_error")
    search.fit(X, y)
    return search.predict(G), search.best_params_["n_neighbors"]


def main():
    n, rate, seed = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
    length = float(sys.argv[4]) if len(sys.argv) > 4 else 0.1
    work = sys.argv[5] if len(sys.argv) > 5 else "/tmp/levgp_eval_full_scale"
    os.makedirs(work, exist_ok=True)
    rng = np.random.default_rng(seed)
    f = field(rng, length)
    X = rng.uniform(0, 1, (n, 2))
    y = f(X) + 0.05 * rng.normal(size=n)
    bad = rng.permutation(n)[: int(round(rate * n))]
    y[bad] += rng.choice([-1.0, 1.0], len(bad)) * rng.uniform(2.0, 5.0, len(bad))
    clean = np.setdiff1d(np.arange(n), bad)
    g = np.linspace(0.02, 0.98, 30)
    G = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    truth = f(G)
    rmse = lambda p: float(np.sqrt(np.mean((p - truth) ** 2)))
    tag = f"n{n}_r{rate}_s{seed}"
    row = {"n": n, "rate": rate, "seed": seed, "length": length}
    mean, rep, fs, ps = levgp_fit_predict(X, y, G, work, tag)
    flagged = np.array(rep["leverage"]) < 0.5
    truth_bad = np.zeros(n, bool)
    truth_bad[bad] = True
    row.update(levgp=rmse(mean), fit_seconds=fs, predict_seconds=ps, solver=rep.get("solver"),
               hyper=rep.get("hyper"), flagged=int(flagged.sum()),
               recall=float((flagged & truth_bad).sum() / max(1, truth_bad.sum())),
               precision=float((flagged & truth_bad).sum() / max(1, flagged.sum())))
    if rate > 0:
        mean, rep, fs, _ = levgp_fit_predict(X[clean], y[clean], G, work, tag + "_clean")
        row.update(levgp_clean=rmse(mean), clean_fit_seconds=fs)
    if n <= 20000:
        row["exact_true"] = rmse(exact_gp(X[clean], y[clean], G, length, 0.05 ** 2))
    p, k = knn(X, y, G)
    row.update(knn=rmse(p), knn_k=k)
    row["local_gp"] = rmse(local_gp(X, y, G, length, 0.05 ** 2))
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
