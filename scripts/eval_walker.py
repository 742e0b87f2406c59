#!/usr/bin/python3
"""Issue 11's real large field: Walker Lake's exhaustive 260 x 300 grid (78,000 nodes,
../shared/datasets/walker_exhaustive.csv). Train on a seeded random 10 % of the nodes, predict
the other 90 %; RMSE of the prediction for
  - levgp: `levgp fit` with every default (the full-scale model above 5,000 samples), then
    `levgp predict --mean-only`;
  - knn: scikit-learn's KNeighborsRegressor, k by 5-fold CV from {5, 10, 20, 50};
  - local-gp: nearest-neighbour kriging with 50 neighbours, levgp's fitted kernel (SE or the
    Matern kernel --kernel auto chose) and the training mean (what a user of local kriging would
    fit; not robust).
Prints one JSON object per split.

Usage: OMP_WAIT_POLICY=passive /usr/bin/python3 scripts/eval_walker.py VARIABLE SEED [SEED ...]
"""
import json, os, subprocess, sys, time
import numpy as np
from scipy.spatial import cKDTree
from sklearn.model_selection import GridSearchCV
from sklearn.neighbors import KNeighborsRegressor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LEVGP = os.environ.get("LEVGP", os.path.join(ROOT, "build", "levgp"))
DATA = os.path.join(ROOT, "..", "shared", "datasets", "walker_exhaustive.csv")


def profile(name, d2, l2):
    """The radial profile of levgp's kernel `name` at squared distances d2 (r = sqrt(d2 / l2))."""
    if name == "se":
        return np.exp(-0.5 * d2 / l2)
    r = np.sqrt(d2 / l2)
    if name == "matern12":
        return np.exp(-r)
    if name == "matern32":
        return (1 + np.sqrt(3) * r) * np.exp(-np.sqrt(3) * r)
    return (1 + np.sqrt(5) * r + 5 * r * r / 3) * np.exp(-np.sqrt(5) * r)


def main():
    variable = sys.argv[1]
    table = np.genfromtxt(DATA, delimiter=",", names=True)
    X = np.column_stack([table["X"], table["Y"]])
    y = table[variable]
    work = "/tmp/levgp_eval_walker"
    os.makedirs(work, exist_ok=True)
    for seed in map(int, sys.argv[2:]):
        rng = np.random.default_rng(seed)
        order = rng.permutation(len(y))
        train, test = order[: len(y) // 10], order[len(y) // 10:]
        data, grid, model, report, out = (os.path.join(work, f"{variable}_{seed}{s}") for s in
                                          ("_train.csv", "_test.csv", ".json", "_report.json", "_p.csv"))
        np.savetxt(data, np.column_stack([X[train], y[train]]), delimiter=",", header="x,y,v",
                   comments="", fmt="%.17g")
        np.savetxt(grid, X[test], delimiter=",", header="x,y", comments="", fmt="%.17g")
        t = time.time()
        subprocess.run([LEVGP, "fit", "--data", data, "--inputs", "x,y", "--outputs", "v", "--model",
                        model, "--report", report, "--quiet"], check=True)
        fit_seconds = time.time() - t
        t = time.time()
        subprocess.run([LEVGP, "predict", "--model", model, "--data", grid, "--out", out,
                        "--mean-only"], check=True)
        predict_seconds = time.time() - t
        pred = np.genfromtxt(out, delimiter=",", names=True)["v_mean"]
        with open(report) as f:
            rep = json.load(f)
        rmse = lambda p: float(np.sqrt(np.mean((p - y[test]) ** 2)))
        row = {"variable": variable, "seed": seed, "train": len(train), "test": len(test),
               "levgp": rmse(pred), "fit_seconds": fit_seconds, "predict_seconds": predict_seconds,
               "solver": rep["solver"], "kernel": rep["kernel"], "hyper": rep["hyper"],
               "kernel_likelihoods": rep.get("kernel_likelihoods", {}),
               "flagged": int((np.array(rep["leverage"]) < 0.5).sum())}
        search = GridSearchCV(KNeighborsRegressor(), {"n_neighbors": [5, 10, 20, 50]}, cv=5,
                              scoring="neg_mean_squared_error").fit(X[train], y[train])
        row.update(knn=rmse(search.predict(X[test])), knn_k=search.best_params_["n_neighbors"])
        h = rep["hyper"]
        g2, l2, w2 = h["g2"], h["l2"], h["w2"]
        mean = y[train].mean()
        tree = cKDTree(X[train])
        _, idx = tree.query(X[test], k=50)
        local = np.empty(len(test))
        for begin in range(0, len(test), 4096):  # batches of 50 x 50 systems
            nb = idx[begin:begin + 4096]
            P = X[train][nb]                                   # (b, 50, 2)
            K = g2 * profile(rep["kernel"], ((P[:, :, None] - P[:, None]) ** 2).sum(-1), l2)
            K += w2 * np.eye(50)
            k = g2 * profile(rep["kernel"], ((P - X[test][begin:begin + 4096, None]) ** 2).sum(-1), l2)
            weights = np.linalg.solve(K, (y[train][nb] - mean)[..., None])[..., 0]
            local[begin:begin + 4096] = mean + (k * weights).sum(-1)
        row["local_gp"] = rmse(local)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
