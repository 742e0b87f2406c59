#!/usr/bin/python3
"""Accuracy of levgp's nearest-neighbour (Vecchia) solver against the exact GP on synthetic 2-D fields.

Fields (scripts/gap_benchmark.py make, seed 1, n = 20,000 points: 14,209 train, 5,791 test = cloud
gaps + 5 % random cells): smooth (SE, l = 10), rough (Matern 1/2, l = 15), two-scale (Matern 3/2
l = 30 var 1 + Matern 3/2 l = 3 var 0.3); all with g2 = 1 (two-scale: 1.3) and noise sd 0.1
(w2 = 0.01). Kernel conventions agree: gap_benchmark's sigma2 rho(r / l) with l = sqrt(l2) is
levgp's g2 exp(-0.5 r^2 / l2), g2 exp(-r / sqrt(l2)), g2 (1 + sqrt3 r / sqrt(l2)) exp(-sqrt3 r / sqrt(l2)).

Measurements (every score on the test cells: all / blocks / random; RMSE, CRPS and 95 % coverage of
N(mean, noisy variance), the scoring of gap_benchmark.py score):
  (a) true hyperparameters: the exact GP (dense Cholesky, numpy/scipy) against levgp vecchia
      (--hyper ... --method none: no fitting) and, for comparison, levgp full-scale with the same
      hyperparameters. two-scale: the exact GP with the true sum kernel only (levgp has no sum kernel).
  (b) fitted hyperparameters: the exact GP with its own maximum-likelihood g2, l2, w2 (all training
      points, the true kernel family; two-scale: a single Matern 3/2) against levgp vecchia's
      default robust fit (true family, and --kernel auto), vecchia's plain fit (--method none),
      levgp's default (no --solver, no --kernel: the full-scale model above 5,000 samples) and
      full-scale with the true family. two-scale also shows the exact GP with the true sum kernel.
  (c) contamination: 10,000 of the smooth field's training points (seeded subset), 10 % of them
      (seeded) given the value of an independent smooth field at the same grid node (the same SE
      GP drawn again by gap_benchmark.simulate_grid from another seed on the same 256 x 256 grid,
      plus its own N(0, 0.1^2) noise). levgp vecchia's default robust fit on the contaminated
      samples against the exact GP with the true hyperparameters on the clean 10,000 samples,
      both scored on the smooth field's (clean) test.csv; recall / precision of leverage-0 flags.

Centring: levgp centres the outputs at their median (the element at n // 2 after sorting) and
uses a zero-mean GP on the rest. The exact GPs here do the same ("median-centred", the reference
of every ratio, so that only the approximation differs); the zero-mean exact GP of (a) (the true
model: the fields have mean 0) is reported as well.

Exact ML fit: K = g2 (R(l2) + tau I), w2 = tau g2, g2 profiled out analytically
(g2 = y' A^-1 y / n); L-BFGS-B in (log l2, log tau) with the analytic gradient (Cholesky + inverse,
tr(A^-1 dA) blockwise). Stage 1 on a seeded 2,000-point subsample from a generic start
(l2 = (span / 20)^2, tau = 0.1); stage 2 on all training points from stage 1's optimum, capped
at --ml-max-evals evaluations (each ~1-2 min at n = 14,209 on one thread).

Usage:
  OPENBLAS_NUM_THREADS=1 /usr/bin/python3 scripts/synthetic_accuracy.py \
      [--out DIR (default /tmp/synth)] [--levgp /tmp/snap/levgp] [--fields smooth,rough,two-scale]
      [--parts a,b,c] [--reuse] [--out-json F] [--out-md F]
--reuse keeps exact-GP results cached in DIR/cache (the expensive part); levgp runs always rerun.
Every random choice is seeded; levgp runs with OMP_NUM_THREADS=1 OMP_WAIT_POLICY=passive.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy loads its BLAS: one thread (the machine is shared)

import numpy as np
import scipy.linalg as sla
import scipy.optimize as sopt
from scipy.spatial.distance import cdist

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import gap_benchmark as gb  # noqa: E402  (its setdefault of the thread variables is a no-op now)

GAP_BENCHMARK = os.path.join(HERE, "gap_benchmark.py")
DEFAULT_LEVGP = "/tmp/snap/levgp"
DEFAULT_OUT = "/tmp/synth"
N_POINTS = 20000
DATA_SEED = 1
ML_SUBSAMPLE, ML_SUBSAMPLE_SEED = 2000, 11
CONTAM_N, CONTAM_FRACTION = 10000, 0.10
CONTAM_SUBSET_SEED, CONTAM_PICK_SEED, CONTAM_FIELD_SEED = 21, 22, 23
BLOCK = 1024  # rows per block of the blockwise kernel / gradient loops

FAMILY = {"smooth": "se", "rough": "matern12", "two-scale": "matern32"}  # levgp --kernel for (b)
TARGETS = {"a": 1.03, "b": 1.05, "c": 1.5}


# ----------------------------------------------------------------------------------------------
# Data

def make_field(field, out, n=N_POINTS, seed=DATA_SEED):
    """DIR = out/field from gap_benchmark.py make (rebuilt unless its meta.json matches)."""
    directory = os.path.join(out, field)
    meta_path = os.path.join(directory, "meta.json")
    if os.path.isfile(meta_path):
        meta = json.load(open(meta_path))
        if meta.get("seed") == seed and sum(meta["counts"][k] for k in ("train", "test")) == n:
            return directory
    subprocess.run([sys.executable, GAP_BENCHMARK, "make", "--field", field, "--out", directory,
                    "--n", str(n), "--seed", str(seed)], check=True)
    return directory


def load_field(directory):
    tables, meta = gb.load_split(directory)
    truth = json.load(open(os.path.join(directory, "truth.json")))
    xy = lambda t: np.column_stack([t["x"], t["y"]])
    data = {"dir": directory, "X": xy(tables["train"]), "y": tables["train"]["v"],
            "Xs": xy(tables["test"]), "ys": tables["test"]["v"],
            "n_blocks": len(tables["blocks_test"]["v"]), "meta": meta, "truth": truth}
    data["fs"] = latent_at_test(data)
    return data


def latent_at_test(data):
    """The noise-free field f at the test points: gap_benchmark's simulation redone (same seed)."""
    meta = data["meta"]
    n = sum(meta["counts"][k] for k in ("train", "test"))
    tables, _, _, latent, _ = gb.make_synthetic(meta["field"], n, meta["seed"])
    if not np.allclose(tables["test"]["v"], data["ys"], atol=1e-8):
        raise RuntimeError(f"{data['dir']}: test.csv differs from gap_benchmark's simulation")
    ix = np.rint(data["Xs"] / meta["spacing"] - 0.5).astype(int)
    return latent[ix[:, 0], ix[:, 1]]


def levgp_offset(y):
    """levgp's output centre: the element at n // 2 of the sorted outputs (nth_element)."""
    return float(np.sort(y)[len(y) // 2])


def write_xyv(path, X, v):
    gb.write_csv(path, {"x": X[:, 0], "y": X[:, 1], "v": v},
                 fmt=["%.7f", "%.7f", "%.10g"])


# ----------------------------------------------------------------------------------------------
# Scores

def score(data, mean, noisy_var):
    """gap_benchmark's metrics on all / blocks / random test cells."""
    nb = data["n_blocks"]
    parts = {"all": slice(None), "blocks": slice(0, nb), "random": slice(nb, None)}
    out = {p: gb.metrics(data["ys"][s], mean[s], noisy_var[s]) for p, s in parts.items()}
    for p, s in parts.items():       # error of the mean against the noise-free field
        out[p]["rmse_latent"] = float(np.sqrt(np.mean((mean[s] - data["fs"][s]) ** 2)))
    return out


# ----------------------------------------------------------------------------------------------
# Exact GP (dense, one BLAS thread)

def unit_kernel(family, d, l2):
    """rho of a unit-variance kernel at distances d (levgp's conventions)."""
    return gb.kernel_profile(family, d / math.sqrt(l2))


def unit_kernel_dlogl2(family, d, l2):
    """d rho / d log l2 at distances d."""
    s = d / math.sqrt(l2)
    if family == "se":
        return np.exp(-0.5 * s * s) * (0.5 * s * s)
    if family == "matern12":
        return np.exp(-s) * (0.5 * s)
    if family == "matern32":
        return 1.5 * s * s * np.exp(-math.sqrt(3.0) * s)
    raise ValueError(family)


def distances(X):
    """Pairwise distance matrix in Fortran order (symmetric: the transpose of cdist's C array)."""
    return cdist(X, X).T


def fill_blockwise(out, D, fn):
    """out[:, j] = fn(D[:, j]) by column blocks (contiguous in Fortran order): no n x n temporaries."""
    for j0 in range(0, D.shape[1], BLOCK):
        out[:, j0:j0 + BLOCK] = fn(D[:, j0:j0 + BLOCK])
    return out


def cholesky_inplace(A):
    """Lower Cholesky factor of A in place (LAPACK dpotrf; the upper triangle is left as is)."""
    c, info = sla.lapack.dpotrf(A, lower=1, clean=0, overwrite_a=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"dpotrf failed (info {info})")
    assert np.shares_memory(c, A)
    return c


def exact_gp(D, y, Xs, X, components, w2):
    """The exact GP with kernel sum(components) + w2 I on (X, y), predicting Xs.

    Returns {"zero-mean": (mean, var), "median-centred": (mean, var)} (var latent; the noisy
    variance is var + w2), the log marginal likelihood of each centring and the seconds."""
    t0 = time.perf_counter()
    n = len(y)
    K = fill_blockwise(np.empty(D.shape, order="F"), D, lambda d: gb.covariance(components, d))
    K[np.diag_indices(n)] += w2
    L = cholesky_inplace(K)
    logdet = 2.0 * np.log(np.diag(L)).sum()
    sol = sla.cho_solve((L, True), np.column_stack([y, np.ones(n)]), check_finite=False)
    alpha, a1 = sol[:, 0], sol[:, 1]
    Ks = gb.covariance(components, cdist(Xs, X))                    # (m, n)
    mean0, mean1 = Ks @ alpha, Ks @ a1
    V = sla.solve_triangular(L, Ks.T, lower=True, check_finite=False, overwrite_b=True)
    var = np.maximum(sum(c["signal_variance"] for c in components) - (V * V).sum(0), 0.0)
    del V, Ks, L, K
    c = levgp_offset(y)
    lml = lambda quad: -0.5 * quad - 0.5 * logdet - 0.5 * n * math.log(2 * math.pi)
    out = {"zero-mean": {"mean": mean0, "var": var, "lml": lml(y @ alpha)},
           "median-centred": {"mean": mean0 + c * (1 - mean1), "var": var,
                              "lml": lml(y @ alpha - 2 * c * alpha.sum() + c * c * a1.sum()),
                              "offset": c}}
    return out, time.perf_counter() - t0


def profiled_lml(theta, D, y, family, A=None):
    """Profiled log marginal likelihood of y under g2 (R(l2) + tau I) at theta = (log l2, log tau),
    g2 at its optimum y' A^-1 y / n, and its gradient in theta. A: workspace of D's shape."""
    l2, tau = math.exp(theta[0]), math.exp(theta[1])
    n = len(y)
    A = np.empty(D.shape, order="F") if A is None else A
    fill_blockwise(A, D, lambda d: unit_kernel(family, d, l2))
    A[np.diag_indices(n)] += tau
    L = cholesky_inplace(A)
    logdet = 2.0 * np.log(np.diag(L)).sum()
    beta = sla.cho_solve((L, True), y, check_finite=False)
    q = float(y @ beta)
    f = -0.5 * n * math.log(q / n) - 0.5 * logdet - 0.5 * n * (1 + math.log(2 * math.pi))
    inv, info = sla.lapack.dpotri(L, lower=1, overwrite_c=1)           # lower triangle of A^-1
    if info != 0:
        raise np.linalg.LinAlgError(f"dpotri failed (info {info})")
    g_tau = tau * (0.5 * n * float(beta @ beta) / q - 0.5 * np.diag(inv).sum())
    quad, trace = 0.0, 0.0
    for i0 in range(0, n, BLOCK):
        i1 = min(n, i0 + BLOCK)
        dR = unit_kernel_dlogl2(family, D[i0:i1], l2)                  # rows i0:i1, all columns
        quad += float(beta[i0:i1] @ (dR @ beta))
        prod = inv[i0:i1, :i1] * dR[:, :i1]                            # lower triangle valid
        trace += 2.0 * np.tril(prod, k=i0).sum() - np.diagonal(prod, offset=i0).sum()
    g_l2 = 0.5 * n * quad / q - 0.5 * trace
    return f, np.array([g_l2, g_tau]), q / n


def check_gradient(seed=0, n=300):
    """Finite-difference check of profiled_lml's gradient for each family (printed)."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 100, (n, 2))
    D = distances(X)
    y = rng.standard_normal(n)
    for family in ("se", "matern12", "matern32"):
        theta = np.array([math.log(150.0), math.log(0.05)])
        f, g, _ = profiled_lml(theta, D, y, family)
        h = 1e-5
        fd = [(profiled_lml(theta + h * e, D, y, family)[0] -
               profiled_lml(theta - h * e, D, y, family)[0]) / (2 * h) for e in np.eye(2)]
        print(f"gradient check {family}: analytic {g}, finite differences {np.array(fd)}")


def fit_exact_ml(D, X, y, family, max_evals, log=print):
    """Maximum-likelihood g2, l2, w2 of the exact GP (family kernel + noise) on all of (X, y).

    Stage 1: a seeded 2,000-point subsample from l2 = (span / 20)^2, tau = 0.1; stage 2: all
    points from stage 1's optimum, at most max_evals evaluations of the likelihood and gradient."""
    bounds = [(math.log(1e-2), math.log(1e6)), (math.log(1e-5), math.log(10.0))]
    span = float(np.ptp(X, axis=0).max())
    theta0 = np.array([math.log((span / 20) ** 2), math.log(0.1)])
    result = {"family": family, "start": {"l2": (span / 20) ** 2, "tau": 0.1}}

    rng = np.random.default_rng(ML_SUBSAMPLE_SEED)
    sub = np.sort(rng.choice(len(y), size=min(ML_SUBSAMPLE, len(y)), replace=False))
    Dsub = np.asfortranarray(D[np.ix_(sub, sub)])
    t = time.perf_counter()
    fun = lambda th: tuple(-v for v in profiled_lml(th, Dsub, y[sub], family)[:2])
    r1 = sopt.minimize(fun, theta0, jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"maxfun": 200, "ftol": 1e-12, "gtol": 1e-6})
    g2 = profiled_lml(r1.x, Dsub, y[sub], family)[2]
    result["stage1"] = {"n": int(len(sub)), "evals": int(r1.nfev), "seconds": time.perf_counter() - t,
                        "hyper": hyper_of(r1.x, g2), "message": str(r1.message)}
    log(f"  ML stage 1 ({len(sub)} points): {fmt_hyper(result['stage1']['hyper'])},"
        f" {r1.nfev} evaluations, {result['stage1']['seconds']:.1f} s")

    A = np.empty(D.shape, order="F")
    history = []

    def fun_full(th):
        t_eval = time.perf_counter()
        f, g, g2_ = profiled_lml(th, D, y, family, A)
        history.append({"hyper": hyper_of(th, g2_), "lml": f, "grad": g.tolist(),
                        "seconds": time.perf_counter() - t_eval})
        log(f"  ML eval {len(history)}: {fmt_hyper(history[-1]['hyper'])} LML {f:.4f}"
            f" grad {g[0]:+.3g} {g[1]:+.3g} ({history[-1]['seconds']:.0f} s)")
        return -f, -g

    t = time.perf_counter()
    r2 = sopt.minimize(fun_full, r1.x, jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"maxfun": max_evals, "maxiter": max_evals, "ftol": 1e-10,
                                "gtol": 0.05})
    best = min(history, key=lambda h: -h["lml"])
    result["stage2"] = {"n": int(len(y)), "evals": len(history), "seconds": time.perf_counter() - t,
                        "message": str(r2.message), "converged": bool(r2.success),
                        "max_evals": max_evals, "lml": best["lml"], "grad": best["grad"],
                        "history": history}
    result["hyper"] = best["hyper"]
    return result


def hyper_of(theta, g2):
    l2, tau = math.exp(theta[0]), math.exp(theta[1])
    return {"g2": float(g2), "l2": l2, "w2": float(tau * g2)}


def fmt_hyper(h):
    return f"g2={h['g2']:.4g} l2={h['l2']:.4g} w2={h['w2']:.4g}"


def components_of(family, hyper):
    return [{"family": family, "signal_variance": hyper["g2"], "length_scale": math.sqrt(hyper["l2"])}]


# ----------------------------------------------------------------------------------------------
# levgp

def run_levgp(levgp, name, train_csv, test_csv, workdir, extra, log=print):
    """levgp fit (+ extra options) then predict test_csv; returns timings, report fields, flags."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="passive")
    model, report = os.path.join(workdir, name + ".model.json"), os.path.join(workdir, name + ".report.json")
    pred, logfile = os.path.join(workdir, name + ".pred.csv"), os.path.join(workdir, name + ".log")
    fit_cmd = [levgp, "fit", "--data", train_csv, "--inputs", "x,y", "--outputs", "v",
               "--model", model, "--report", report] + extra
    pred_cmd = [levgp, "predict", "--model", model, "--data", test_csv, "--out", pred]
    with open(logfile, "w") as f:
        f.write(" ".join(fit_cmd) + "\n")
        f.flush()
        t = time.perf_counter()
        subprocess.run(fit_cmd, check=True, stdout=f, stderr=subprocess.STDOUT, env=env)
        fit_s = time.perf_counter() - t
        f.write(" ".join(pred_cmd) + "\n")
        f.flush()
        t = time.perf_counter()
        subprocess.run(pred_cmd, check=True, stdout=f, stderr=subprocess.STDOUT, env=env)
        pred_s = time.perf_counter() - t
    rep = json.load(open(report))
    lev = np.asarray(json.load(open(model))["training"]["leverage"], dtype=float)
    p = gb.read_csv(pred)
    out = {"command": " ".join(["levgp"] + fit_cmd[1:]), "fit_seconds": fit_s, "predict_seconds": pred_s,
           "kernel": rep.get("kernel"), "solver": rep.get("solver"), "method": rep.get("method"),
           "hyper": rep.get("hyper"), "lml": rep.get("log_marginal_likelihood"),
           "kernel_likelihoods": rep.get("kernel_likelihoods"),
           "flagged": int(np.sum(lev == 0)), "leverage_not_one": int(np.sum(lev != 1)),
           "_leverage": lev, "_mean": p["v_mean"], "_noisy_var": p["v_noisy_var"]}
    log(f"  {name}: kernel {out['kernel']} solver {out['solver']} {fmt_hyper(out['hyper'])},"
        f" {out['flagged']} flagged, fit {fit_s:.1f} s, predict {pred_s:.1f} s")
    return out


def hyper_arg(h):
    return f"g2={h['g2']:.12g},l2={h['l2']:.12g},w2={h['w2']:.12g}"


# ----------------------------------------------------------------------------------------------
# Cache of the exact GP's results (the expensive part)

def cache_path(out, key):
    return os.path.join(out, "cache", key + ".npz")


def cached(args, key, compute):
    """compute() -> (dict of arrays / JSON-able, ...) stored as DIR/cache/key.npz; reused with --reuse."""
    path = cache_path(args.out, key)
    if args.reuse and os.path.isfile(path):
        z = np.load(path, allow_pickle=False)
        obj = json.loads(str(z["json"]))
        for k in z.files:
            if k != "json":
                obj[k] = z[k]
        obj["reused_cache"] = path
        return obj
    obj = compute()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    arrays = {k: v for k, v in obj.items() if isinstance(v, np.ndarray)}
    meta = {k: v for k, v in obj.items() if not isinstance(v, np.ndarray)}
    np.savez(path, json=json.dumps(meta), **arrays)
    return obj


def exact_row(data, pred, w2, name, seconds, extra=None):
    row = {"name": name, "scores": score(data, pred["mean"], pred["var"] + w2), "seconds": seconds,
           "lml": pred["lml"]}
    row.update(extra or {})
    return row


def exact_true(args, data, key, log):
    """The exact GP with the true kernel on data; both centrings, cached."""
    truth = data["truth"]

    def compute():
        log(f"  exact GP, true kernel ({truth['kernel']}), n = {len(data['y'])} ...")
        D = distances(data["X"])
        preds, secs = exact_gp(D, data["y"], data["Xs"], data["X"], truth["components"],
                               truth["noise_variance"])
        del D
        obj = {"seconds": secs}
        for c, p in preds.items():
            obj[c + "__mean"], obj[c + "__var"] = p["mean"], p["var"]
            obj[c + "__lml"] = p["lml"]
        return obj

    obj = cached(args, key, compute)
    w2 = truth["noise_variance"]
    rows = {}
    for c in ("median-centred", "zero-mean"):
        p = {"mean": obj[c + "__mean"], "var": obj[c + "__var"], "lml": obj[c + "__lml"]}
        rows[c] = exact_row(data, p, w2, f"exact, true {truth['kernel']}, {c}", obj["seconds"],
                            {"hyper": "true", "reused_cache": obj.get("reused_cache")})
    log(f"  exact true: RMSE {rows['median-centred']['scores']['all']['rmse']:.5f} (median-centred),"
        f" {rows['zero-mean']['scores']['all']['rmse']:.5f} (zero-mean), {obj['seconds']:.0f} s")
    return rows


def exact_ml(args, data, field, log):
    """The exact GP with its own ML hyperparameters (family FAMILY[field]), median-centred; cached."""
    family = FAMILY[field]

    def compute():
        log(f"  exact ML fit ({family}), n = {len(data['y'])} ...")
        D = distances(data["X"])
        c = levgp_offset(data["y"])
        t = time.perf_counter()
        fit = fit_exact_ml(D, data["X"], data["y"] - c, family, args.ml_max_evals, log)
        fit_s = time.perf_counter() - t
        preds, secs = exact_gp(D, data["y"], data["Xs"], data["X"], components_of(family, fit["hyper"]),
                               fit["hyper"]["w2"])
        del D
        p = preds["median-centred"]
        return {"fit": fit, "fit_seconds": fit_s, "predict_seconds": secs, "lml": p["lml"],
                "mean": p["mean"], "var": p["var"]}

    obj = cached(args, f"{field}_exact_ml", compute)
    fit = obj["fit"]
    row = exact_row(data, obj, fit["hyper"]["w2"], f"exact, own ML {family}",
                    obj["fit_seconds"] + obj["predict_seconds"],
                    {"hyper": fit["hyper"], "fit_seconds": obj["fit_seconds"],
                     "predict_seconds": obj["predict_seconds"], "ml_evals_full": fit["stage2"]["evals"],
                     "ml_converged": fit["stage2"]["converged"], "ml_message": fit["stage2"]["message"],
                     "ml_stage1": fit["stage1"], "ml_grad_at_best": fit["stage2"]["grad"],
                     "reused_cache": obj.get("reused_cache")})
    log(f"  exact ML: {fmt_hyper(fit['hyper'])}, RMSE {row['scores']['all']['rmse']:.5f},"
        f" {fit['stage2']['evals']} full evaluations ({fit['stage2']['message']}),"
        f" fit {obj['fit_seconds']:.0f} s")
    return row


def levgp_row(data, run, name, extra=None):
    row = {"name": name, "scores": score(data, run["_mean"], run["_noisy_var"])}
    row.update({k: v for k, v in run.items() if not k.startswith("_")})
    row.update(extra or {})
    return row


# ----------------------------------------------------------------------------------------------
# Parts

def part_a(args, field, data, log):
    """True hyperparameters: exact vs vecchia (and full-scale)."""
    rows = exact_true(args, data, f"{field}_exact_true", log)
    ref = rows["median-centred"]
    out = {"reference": ref["name"], "rows": [ref, rows["zero-mean"]]}
    hyper = data["truth"]["levgp_hyper"]
    if hyper is None:
        out["note"] = "levgp has no sum kernel: no levgp run with the true kernel"
    else:
        work = os.path.join(args.out, field, "runs")
        os.makedirs(work, exist_ok=True)
        train, test = os.path.join(data["dir"], "train.csv"), os.path.join(data["dir"], "test.csv")
        for solver in ("vecchia", "full-scale"):
            run = run_levgp(args.levgp, f"a_{solver}_true", train, test, work,
                            ["--solver", solver, "--kernel", hyper["kernel"], "--hyper", hyper_arg(hyper),
                             "--method", "none"], log)
            out["rows"].append(levgp_row(data, run, f"levgp {solver}, true hyper, --method none"))
        for k in args.sweep:
            run = run_levgp(args.levgp, f"a_vecchia_true_pn{k}", train, test, work,
                            ["--solver", "vecchia", "--kernel", hyper["kernel"], "--hyper", hyper_arg(hyper),
                             "--method", "none", "--prediction-neighbours", str(k)], log)
            out["rows"].append(levgp_row(data, run, f"levgp vecchia, true hyper, --prediction-neighbours {k}"
                                                    " (diagnostic)"))
        # The vecchia likelihood at the true hyperparameters against the exact one (predictions
        # do not depend on --neighbours: only the likelihood does).
        lml = {"exact (median-centred)": ref["lml"], "30 (default)": out["rows"][2]["lml"]}
        seconds = {"30 (default)": out["rows"][2]["fit_seconds"]}
        for k in args.lml_neighbours:
            run = run_levgp(args.levgp, f"a_vecchia_true_nb{k}", train, test, work,
                            ["--solver", "vecchia", "--kernel", hyper["kernel"], "--hyper", hyper_arg(hyper),
                             "--method", "none", "--neighbours", str(k)], log)
            lml[str(k)], seconds[str(k)] = run["lml"], run["fit_seconds"]
        out["vecchia_lml_by_neighbours"] = {"lml": lml, "fit_seconds": seconds}
    add_ratios(out["rows"], ref, "a" if hyper is not None else None,
               primary={"levgp vecchia, true hyper, --method none"})
    return out


def part_b(args, field, data, log):
    """Fitted hyperparameters: exact own-ML vs vecchia's fits and the full-scale default."""
    ref = exact_ml(args, data, field, log)
    out = {"reference": ref["name"], "rows": [ref]}
    if data["truth"]["levgp_hyper"] is None:       # two-scale: the true sum kernel for context
        out["rows"].append(exact_true(args, data, f"{field}_exact_true", log)["median-centred"])
    family = FAMILY[field]
    work = os.path.join(args.out, field, "runs")
    os.makedirs(work, exist_ok=True)
    train, test = os.path.join(data["dir"], "train.csv"), os.path.join(data["dir"], "test.csv")
    runs = [("b_vecchia_fit", f"levgp vecchia, --kernel {family}, default robust fit",
             ["--solver", "vecchia", "--kernel", family]),
            ("b_vecchia_auto", "levgp vecchia, --kernel auto, default robust fit",
             ["--solver", "vecchia", "--kernel", "auto"]),
            ("b_vecchia_plain", f"levgp vecchia, --kernel {family}, --method none (plain ML)",
             ["--solver", "vecchia", "--kernel", family, "--method", "none"]),
            ("b_default", "levgp default (no --solver, no --kernel)", []),
            ("b_fullscale_fit", f"levgp full-scale, --kernel {family}, default robust fit",
             ["--solver", "full-scale", "--kernel", family])]
    runs += [(f"b_vecchia_fit_pn{k}", f"levgp vecchia, --kernel {family}, default robust fit,"
              f" --prediction-neighbours {k} (diagnostic)",
              ["--solver", "vecchia", "--kernel", family, "--prediction-neighbours", str(k)])
             for k in args.sweep]
    for key, name, extra in runs:
        run = run_levgp(args.levgp, key, train, test, work, extra, log)
        out["rows"].append(levgp_row(data, run, name))
    add_ratios(out["rows"], ref, "b", primary={runs[0][1], runs[1][1]})
    return out


def add_ratios(rows, ref, target_key, primary=frozenset()):
    """RMSE and CRPS ratios to the reference row; target flags on the rows named in primary."""
    for row in rows:
        for part in ("all", "blocks", "random"):
            s, r = row["scores"][part], ref["scores"][part]
            s["rmse_ratio"] = s["rmse"] / r["rmse"]
            s["crps_ratio"] = s["crps"] / r["crps"] if s["crps"] is not None else None
            s["rmse_latent_ratio"] = s["rmse_latent"] / r["rmse_latent"]
        if target_key and row["name"] in primary:
            row["target"] = TARGETS[target_key]
            row["meets_target"] = bool(row["scores"]["all"]["rmse_ratio"] <= TARGETS[target_key])


def contaminated_data(args, smooth, log):
    """(c)'s files: a seeded 10,000-point subset of smooth's train.csv, 10 % of it replaced by an
    independent smooth field (+ its own noise) at the same grid nodes."""
    work = os.path.join(args.out, "contaminated")
    os.makedirs(work, exist_ok=True)
    X, y = smooth["X"], smooth["y"]
    subset = np.sort(np.random.default_rng(CONTAM_SUBSET_SEED).choice(len(y), CONTAM_N, replace=False))
    Xc, yc = X[subset], y[subset].copy()
    n_bad = int(round(CONTAM_FRACTION * CONTAM_N))
    bad = np.sort(np.random.default_rng(CONTAM_PICK_SEED).choice(CONTAM_N, n_bad, replace=False))
    spacing = gb.SYNTH_SIDE / gb.SYNTH_GRID
    streams = gb.streams(CONTAM_FIELD_SEED)                # gap_benchmark's own generators, seed 23
    other, _, _ = gb.simulate_grid(gb.FIELDS["smooth"], gb.SYNTH_GRID, spacing, streams["field"])
    ix = np.rint(Xc[bad] / spacing - 0.5).astype(int)
    assert np.allclose((ix + 0.5) * spacing, Xc[bad], atol=1e-6), "points off the grid"
    replacement = other[ix[:, 0], ix[:, 1]] + gb.SYNTH_NOISE_SD * streams["noise"].standard_normal(n_bad)
    diff = replacement - yc[bad]
    y_bad = yc.copy()
    y_bad[bad] = replacement
    clean_csv, bad_csv = os.path.join(work, "train_clean.csv"), os.path.join(work, "train_contaminated.csv")
    write_xyv(clean_csv, Xc, yc)
    write_xyv(bad_csv, Xc, y_bad)
    info = {"n": CONTAM_N, "contaminated": n_bad, "subset_seed": CONTAM_SUBSET_SEED,
            "pick_seed": CONTAM_PICK_SEED, "other_field_seed": CONTAM_FIELD_SEED,
            "abs_change_quantiles": dict(zip(["10%", "50%", "90%"],
                                             np.percentile(np.abs(diff), [10, 50, 90]).tolist())),
            "abs_change_over_0.3": int(np.sum(np.abs(diff) > 0.3)),
            "abs_change_over_0.5": int(np.sum(np.abs(diff) > 0.5)),
            "clean_csv": clean_csv, "contaminated_csv": bad_csv,
            "test_csv": os.path.join(smooth["dir"], "test.csv")}
    log(f"  contaminated: {n_bad} of {CONTAM_N} samples, |change| median"
        f" {info['abs_change_quantiles']['50%']:.3f}, {info['abs_change_over_0.5']} above 0.5")
    clean = dict(smooth, X=Xc, y=yc)
    dirty = dict(smooth, X=Xc, y=y_bad)
    return info, clean, dirty, bad, diff, work


def flag_stats(lev, bad, diff):
    flagged = lev == 0
    is_bad = np.zeros(len(lev), dtype=bool)
    is_bad[bad] = True
    tp = int(np.sum(flagged & is_bad))
    big = np.zeros(len(lev), dtype=bool)
    big[bad[np.abs(diff) > 0.5]] = True
    return {"flagged": int(flagged.sum()), "contaminated_flagged": tp,
            "recall": tp / int(is_bad.sum()), "precision": tp / int(flagged.sum()) if flagged.any() else None,
            "recall_change_over_0.5": (int(np.sum(flagged & big)) / int(big.sum())) if big.any() else None,
            "clean_flagged": int(np.sum(flagged & ~is_bad))}


def part_c(args, smooth, log):
    info, clean, dirty, bad, diff, work = contaminated_data(args, smooth, log)
    rows = exact_true(args, clean, "contaminated_exact_true_clean", log)
    ref = rows["median-centred"]
    ref["name"] = "exact, true se, clean 10,000 samples, median-centred"
    rows["zero-mean"]["name"] = "exact, true se, clean 10,000 samples, zero-mean"
    dirty_exact = exact_true(args, dirty, "contaminated_exact_true_dirty", log)["median-centred"]
    dirty_exact["name"] = "exact, true se, contaminated samples (no robustness)"
    out = {"reference": ref["name"], "data": info, "rows": [ref, rows["zero-mean"], dirty_exact]}
    test = info["test_csv"]
    runs = [("c_vecchia_robust", "levgp vecchia, --kernel se, default robust fit, contaminated",
             info["contaminated_csv"], ["--solver", "vecchia", "--kernel", "se"]),
            ("c_vecchia_auto", "levgp vecchia, --kernel auto, default robust fit, contaminated",
             info["contaminated_csv"], ["--solver", "vecchia", "--kernel", "auto"]),
            ("c_vecchia_plain", "levgp vecchia, --kernel se, --method none (plain ML), contaminated",
             info["contaminated_csv"], ["--solver", "vecchia", "--kernel", "se", "--method", "none"]),
            ("c_default", "levgp default (full-scale), contaminated", info["contaminated_csv"], []),
            ("c_vecchia_robust_clean", "levgp vecchia, --kernel se, default robust fit, clean",
             info["clean_csv"], ["--solver", "vecchia", "--kernel", "se"])]
    for key, name, train, extra in runs:
        run = run_levgp(args.levgp, key, train, test, work, extra, log)
        row = levgp_row(smooth, run, name)
        if "contaminated" in name:
            row["flags"] = flag_stats(run["_leverage"], bad, diff)
        else:
            row["flags"] = {"flagged": run["flagged"]}
        out["rows"].append(row)
    add_ratios(out["rows"], ref, "c", primary={runs[0][1]})
    return out


# ----------------------------------------------------------------------------------------------
# Output

def fmt(v, spec):
    return "-" if v is None else format(v, spec)


def markdown(results):
    lines = ["# Accuracy of levgp's vecchia solver against the exact GP (synthetic 2-D fields)", "",
             f"levgp: `{results['levgp']}`; data: `gap_benchmark.py make --n {N_POINTS} --seed"
             f" {DATA_SEED}` (14,209 train, 5,791 test: {5043} cloud cells + 748 random cells)."
             " Scores on the test cells (all); ratio = RMSE / the reference's RMSE (CRPS ratio"
             " likewise); blk / rnd = RMSE on cloud / random cells. Exact GPs are median-centred"
             " like levgp unless marked zero-mean. Times: wall seconds on one thread (fit + predict).",
             ""]
    titles = {"a": "(a) true hyperparameters (target: vecchia RMSE ratio <= 1.03)",
              "b": "(b) fitted hyperparameters, reference = exact GP with its own ML fit"
                   " (target: vecchia ratio <= 1.05)",
              "c": "(c) smooth field, 10,000 samples, 10 % from an independent smooth field;"
                   " reference = exact GP, true hyperparameters, clean samples (target: ratio <= 1.5)"}
    head = ("| field | model | hyper (g2, l2, w2) | RMSE | ratio | CRPS | CRPS ratio | cover95 |"
            " RMSE blk / rnd | latent RMSE (ratio) | flagged | seconds |")
    sep = "|" + "---|" * 12
    for part in ("a", "b", "c"):
        sections = [(f, results["fields"][f][part]) for f in results["fields"] if part in results["fields"][f]]
        if part == "c" and "c" in results:
            sections = [("smooth-contam", results["c"])]
        if not sections:
            continue
        lines += [f"## {titles[part]}", "", head, sep]
        for field, sec in sections:
            for row in sec["rows"]:
                s = row["scores"]["all"]
                h = row.get("hyper")
                hs = "true" if h in ("true", None) else f"{h['g2']:.3g}, {h['l2']:.4g}, {h['w2']:.3g}"
                if "kernel" in row and row.get("solver"):
                    hs = f"{row['kernel']}: {hs}"
                secs = (f"{row['fit_seconds']:.1f} + {row['predict_seconds']:.1f}"
                        if "predict_seconds" in row and "solver" in row
                        else f"{row.get('seconds', 0):.0f}")
                flags = row.get("flags", {}).get("flagged", row.get("flagged", ""))
                mark = ""
                if "meets_target" in row:
                    mark = " (met)" if row["meets_target"] else " (MISSED)"
                lines.append(f"| {field} | {row['name']} | {hs} | {s['rmse']:.5f} |"
                             f" {s['rmse_ratio']:.3f}{mark} | {s['crps']:.5f} | {fmt(s['crps_ratio'], '.3f')} |"
                             f" {s['coverage95']:.3f} | {row['scores']['blocks']['rmse']:.4f} /"
                             f" {row['scores']['random']['rmse']:.4f} |"
                             f" {s['rmse_latent']:.4f} ({s['rmse_latent_ratio']:.2f}) | {flags} | {secs} |")
            if sec.get("note"):
                lines.append(f"| {field} | ({sec['note']}) | | | | | | | | | | |")
        lines.append("")
        if part == "a":
            for field, sec in sections:
                v = sec.get("vecchia_lml_by_neighbours")
                if v:
                    lines.append(f"- {field}: log marginal likelihood at the true hyperparameters,"
                                 " exact and vecchia by --neighbours (fit seconds): " +
                                 ", ".join(f"{k}: {x:.1f}" + (f" ({v['fit_seconds'][k]:.1f} s)"
                                                              if k in v["fit_seconds"] else "")
                                           for k, x in v["lml"].items()) + ".")
            lines.append("")
        if part == "b":
            for field, sec in sections:
                ml = sec["rows"][0]
                lines.append(f"- {field}: exact ML fit {ml['ml_evals_full']} evaluations on all"
                             f" {N_POINTS - 5791} points ({ml['ml_message']}; gradient at the best"
                             f" point {ml['ml_grad_at_best'][0]:+.2g}, {ml['ml_grad_at_best'][1]:+.2g}"
                             f" in log l2, log tau), {ml['fit_seconds']:.0f} s; stage 1 on"
                             f" {ml['ml_stage1']['n']} points {ml['ml_stage1']['seconds']:.0f} s.")
            lines.append("")
        if part == "c":
            d = results["c"]["data"]
            lines.append(f"- Data: {d['contaminated']} of {d['n']} samples replaced; |change| quantiles"
                         f" 10/50/90 % = {d['abs_change_quantiles']['10%']:.3f} /"
                         f" {d['abs_change_quantiles']['50%']:.3f} / {d['abs_change_quantiles']['90%']:.3f};"
                         f" {d['abs_change_over_0.5']} changed by more than 0.5 (5 noise sd).")
            for row in results["c"]["rows"]:
                f = row.get("flags")
                if f and "recall" in f:
                    lines.append(f"- {row['name']}: {f['flagged']} flagged (leverage 0),"
                                 f" {f['contaminated_flagged']} of {d['contaminated']} contaminated:"
                                 f" recall {f['recall']:.3f}, precision {fmt(f['precision'], '.3f')},"
                                 f" recall among |change| > 0.5 {fmt(f['recall_change_over_0.5'], '.3f')}.")
            lines.append("")
    return "\n".join(lines)


def to_jsonable(obj):
    if isinstance(obj, dict):
        return {k: to_jsonable(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--out", default=DEFAULT_OUT, help="output directory (default %(default)s)")
    p.add_argument("--levgp", default=DEFAULT_LEVGP, help="levgp binary (default %(default)s)")
    p.add_argument("--fields", default="smooth,rough,two-scale")
    p.add_argument("--parts", default="a,b,c", help="a, b, c (comma separated)")
    p.add_argument("--ml-max-evals", type=int, default=25,
                   help="cap on full-data likelihood evaluations of the exact ML fit (default 25)")
    p.add_argument("--sweep", default="120,250",
                   type=lambda v: [int(k) for k in v.split(",") if k],
                   help="diagnostic rows: vecchia with these --prediction-neighbours (default %(default)s;"
                        " levgp's default is 60); empty for none")
    p.add_argument("--lml-neighbours", default="60,120,240",
                   type=lambda v: [int(k) for k in v.split(",") if k],
                   help="(a): vecchia log likelihood at the true hyperparameters with these --neighbours"
                        " (default %(default)s; levgp's default is 30)")
    p.add_argument("--reuse", action="store_true", help="reuse exact-GP results cached in OUT/cache")
    p.add_argument("--out-json", default=None, help="default OUT/synthetic_accuracy.json")
    p.add_argument("--out-md", default=None, help="default OUT/synthetic_accuracy.md")
    p.add_argument("--check-gradient", action="store_true", help="check the ML gradient and exit")
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    if args.check_gradient:
        check_gradient()
        return 0
    os.makedirs(args.out, exist_ok=True)
    out_json = args.out_json or os.path.join(args.out, "synthetic_accuracy.json")
    out_md = args.out_md or os.path.join(args.out, "synthetic_accuracy.md")
    parts = set(args.parts.split(","))
    log = lambda msg: print(msg, flush=True)
    results = {"levgp": args.levgp, "n_points": N_POINTS, "data_seed": DATA_SEED, "fields": {},
               "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    if os.path.isfile(out_json):                 # keep the parts not rerun now
        old = json.load(open(out_json))
        results["fields"] = old.get("fields", {})
        if "c" in old:
            results["c"] = old["c"]

    def save():
        with open(out_json, "w") as f:
            json.dump(to_jsonable(results), f, indent=1)
        with open(out_md, "w") as f:
            f.write(markdown(results) + "\n")

    data = {}
    for field in args.fields.split(","):
        data[field] = load_field(make_field(field, args.out))
        for part, fn in (("a", part_a), ("b", part_b)):
            if part in parts:
                log(f"{field} ({part})")
                results["fields"].setdefault(field, {})[part] = fn(args, field, data[field], log)
                save()
    if "c" in parts:
        log("contaminated smooth field (c)")
        smooth = data.get("smooth") or load_field(make_field("smooth", args.out))
        results["c"] = part_c(args, smooth, log)
        save()
    print(markdown(results))
    print(f"wrote {out_json} and {out_md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
