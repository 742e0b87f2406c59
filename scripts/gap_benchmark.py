#!/usr/bin/python3
"""Gap-filling benchmark on 2-D fields: pixels hidden under "clouds", as satellite images lose them.

A field is split into observed cells (train) and hidden cells (test). The hidden cells are
contiguous "clouds" (random rotated rectangles and ellipses, 8 to 40 grid cells across, added until
about 25 % of the grid is covered) plus a random 5 % of the remaining cells hidden one by one. A
method is scored on the hidden cells, on the cloud cells and on the single random cells separately:
filling a cloud's interior is extrapolation over up to ~20 cells, filling a single cell is
interpolation between its neighbours.

Subcommands (run with Debian's /usr/bin/python3, which has numpy, scipy, scikit-learn, matplotlib):

  make       build a benchmark directory DIR
             gap_benchmark.py make --field walker|two-scale|smooth|rough --out DIR [--seed S] [--n N]
               walker: Walker Lake's exhaustive 260 x 300 grid (datasets/walker_exhaustive.csv),
                 variable V as given (0 .. ~1600), x, y in grid units 1..260, 1..300;
               smooth / rough / two-scale: N points (default 20,000) at distinct nodes of a
                 256 x 256 grid of cell centres on [0, 100]^2 (metres), the field an exact draw of a
                 zero-mean GP on that grid (circulant embedding, FFT), plus N(0, 0.1^2) noise; the
                 kernel and its hyperparameters are written to DIR/truth.json.
             Writes DIR/train.csv (x,y,v observed), DIR/test.csv (x,y,v hidden: the cloud cells
             first, then the random cells), DIR/blocks_test.csv, DIR/random_test.csv (the two parts
             of test.csv), DIR/meta.json (counts, grid, seed) and DIR/mask.png.
  baselines  kNN regression and local kriging, train.csv -> test.csv
             gap_benchmark.py baselines --dir DIR [--neighbours 50] [--kriging ordinary|simple]
             Writes DIR/pred_knn.csv (v_mean) and DIR/pred_localkrig.csv (v_mean,v_var,v_noisy_var),
             the layout of `levgp predict`, and DIR/baselines.json (chosen k, fitted hyperparameters).
  score      gap_benchmark.py score --dir DIR --pred P.csv [--name NAME] [--json OUT.json]
             RMSE, MAE, CRPS of N(mean, noisy variance), 95 % interval coverage and mean width, for
             all / blocks / random test cells. P.csv has one row per row of test.csv, in the same
             order; its columns are found by name: the mean `v_mean` (levgp predict's name) or `v`,
             the variance `v_noisy_var` (without it only RMSE and MAE are reported). Columns x, y,
             if present, must equal test.csv's.
  plot       gap_benchmark.py plot --dir DIR --pred P.csv --out F.png
             truth, mask, gap-filled field and |error| maps (images for the Walker grid, scatter
             plots for the synthetic points).

Example with levgp:
  S=scripts/gap_benchmark.py; D=/tmp/gap/walker
  /usr/bin/python3 $S make --field walker --out $D
  /usr/bin/python3 $S baselines --dir $D
  build/levgp fit --data $D/train.csv --inputs x,y --outputs v --model $D/model.json
  build/levgp predict --model $D/model.json --data $D/test.csv --out $D/pred_levgp.csv
  for p in knn localkrig levgp; do
    /usr/bin/python3 $S score --dir $D --pred $D/pred_$p.csv --name $p --json $D/scores.json
  done

Everything is seeded (default seed 1): the same command writes the same files.
Exit status: 0 success, 2 bad usage or input (missing file, mismatched rows; the message says which).
"""
import argparse
import csv
import json
import math
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "2")  # 2 cores: before numpy loads its BLAS

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WALKER_CSV = os.path.join(ROOT, "datasets", "walker_exhaustive.csv")

DEFAULT_SEED = 1
CLOUD_FRACTION = 0.25       # cloud cover: blobs are added until at least this fraction is hidden
RANDOM_FRACTION = 0.05      # then this fraction of the remaining cells is hidden one by one
CLOUD_SIZE = (8.0, 40.0)    # a blob's extent across, in grid cells
SYNTH_GRID = 256            # synthetic fields: 256 x 256 cell centres on [0, SYNTH_SIDE]^2
SYNTH_SIDE = 100.0
SYNTH_NOISE_SD = 0.1
Z95 = 1.959963984540054     # the 97.5 % quantile of N(0, 1)

# Synthetic fields: sums of stationary kernels sigma2 * rho(r / length_scale).
FIELDS = {
    "smooth": [{"family": "se", "signal_variance": 1.0, "length_scale": 10.0}],
    "rough": [{"family": "matern12", "signal_variance": 1.0, "length_scale": 15.0}],
    "two-scale": [{"family": "matern32", "signal_variance": 1.0, "length_scale": 30.0},
                  {"family": "matern32", "signal_variance": 0.3, "length_scale": 3.0}],
}
KERNEL_FORMULAS = {
    "se": "sigma2 * exp(-r^2 / (2 l^2))",
    "matern12": "sigma2 * exp(-r / l)",
    "matern32": "sigma2 * (1 + sqrt(3) r / l) * exp(-sqrt(3) r / l)",
}


class InputError(Exception):
    """Bad usage or input: reported on stderr, exit status 2."""


# ----------------------------------------------------------------------------------------------
# Files

def read_csv(path):
    """A numeric CSV with a header row as {column name: float array}; quotes around names dropped."""
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file")
    with open(path, newline="") as f:
        header = next(csv.reader(f), None)
    if not header:
        raise InputError(f"{path}: empty file (a header row is expected)")
    names = [h.strip().strip('"').strip() for h in header]
    try:
        values = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as e:
        raise InputError(f"{path}: not a numeric CSV: {e}") from None
    if values.size == 0:
        values = np.empty((0, len(names)))
    if values.shape[1] != len(names):
        raise InputError(f"{path}: {len(names)} names in the header, {values.shape[1]} values a row")
    return {name: values[:, i] for i, name in enumerate(names)}


def require(table, path, *columns):
    missing = [c for c in columns if c not in table]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (has {', '.join(table)})")


def write_csv(path, columns, fmt="%.10g"):
    """Write {name: array} as a CSV (through a temporary file, renamed: never half-written)."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    tmp = path + ".tmp"
    np.savetxt(tmp, data, delimiter=",", header=",".join(names), comments="", fmt=fmt)
    os.replace(tmp, path)


def write_json(path, obj):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)


def load_split(directory):
    """train, test, blocks and random tables of a benchmark directory, and its meta.json (or {})."""
    if not os.path.isdir(directory):
        raise InputError(f"{directory}: no such directory (make it with `make --out {directory}`)")
    tables = {}
    for part in ("train", "test", "blocks_test", "random_test"):
        path = os.path.join(directory, part + ".csv")
        tables[part] = read_csv(path)
        require(tables[part], path, "x", "y", "v")
    test, blocks, rand = tables["test"], tables["blocks_test"], tables["random_test"]
    nb, nr = len(blocks["v"]), len(rand["v"])
    if nb + nr != len(test["v"]):
        raise InputError(f"{directory}: test.csv has {len(test['v'])} rows, blocks_test.csv {nb} and"
                         f" random_test.csv {nr}: they should add up")
    for key in ("x", "y", "v"):
        if not (np.array_equal(test[key][:nb], blocks[key]) and
                np.array_equal(test[key][nb:], rand[key])):
            raise InputError(f"{directory}: test.csv is not blocks_test.csv followed by"
                             f" random_test.csv (column {key})")
    meta_path = os.path.join(directory, "meta.json")
    meta = json.load(open(meta_path)) if os.path.isfile(meta_path) else {}
    return tables, meta


# ----------------------------------------------------------------------------------------------
# Masks

def streams(seed):
    """Independent generators of one seed for the field, the points, the noise and the mask: for a
    seed, every synthetic field has the same points and clouds (and Walker the same clouds)."""
    names = ("field", "points", "noise", "mask")
    return {k: np.random.default_rng(s) for k, s in zip(names, np.random.SeedSequence(seed).spawn(4))}

def cloud_mask(shape, rng, fraction=CLOUD_FRACTION, size=CLOUD_SIZE):
    """Boolean mask of `shape` (nx, ny): rotated rectangles and ellipses, each 8-40 cells across
    (log-uniform extents, aspect up to 2.5), added until at least `fraction` of the cells is covered."""
    nx, ny = shape
    gx, gy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    mask = np.zeros(shape, dtype=bool)
    blobs = 0
    while mask.mean() < fraction:
        cx, cy = rng.uniform(0, nx), rng.uniform(0, ny)
        a = math.exp(rng.uniform(math.log(size[0]), math.log(size[1])))   # extent along u
        b = float(np.clip(a / rng.uniform(1.0, 2.5), size[0], size[1]))    # extent along w
        theta = rng.uniform(0, math.pi)
        u = (gx - cx) * math.cos(theta) + (gy - cy) * math.sin(theta)
        w = -(gx - cx) * math.sin(theta) + (gy - cy) * math.cos(theta)
        if rng.random() < 0.5:
            blob = (np.abs(u) <= a / 2) & (np.abs(w) <= b / 2)
        else:
            blob = (u / (a / 2)) ** 2 + (w / (b / 2)) ** 2 <= 1
        mask |= blob
        blobs += 1
    return mask, blobs


def random_singles(observed, rng, fraction=RANDOM_FRACTION):
    """Indices (into a flat array) of round(fraction * count) of the True entries of `observed`."""
    candidates = np.flatnonzero(observed)
    count = int(round(fraction * len(candidates)))
    return np.sort(rng.choice(candidates, size=count, replace=False))


# ----------------------------------------------------------------------------------------------
# Synthetic fields

def kernel_profile(family, r):
    """rho(r) of a unit-variance kernel at scaled distances r = distance / length_scale."""
    if family == "se":
        return np.exp(-0.5 * r * r)
    if family == "matern12":
        return np.exp(-r)
    if family == "matern32":
        s = math.sqrt(3.0) * r
        return (1 + s) * np.exp(-s)
    raise ValueError(family)


def covariance(components, distance):
    return sum(c["signal_variance"] * kernel_profile(c["family"], distance / c["length_scale"])
               for c in components)


def simulate_grid(components, n, spacing, rng):
    """An exact draw of a zero-mean stationary GP on an n x n grid by circulant embedding.

    The covariance is evaluated on an m x m torus (m = 2n, doubled until the embedding's FFT
    eigenvalues are non-negative up to 1e-10 of the largest); the draw is the real part of
    FFT(sqrt(eigenvalues / m^2) * complex white noise), cut to n x n. Returns the field and
    the embedding's size and smallest/largest eigenvalue ratio."""
    m = 2 * n
    while True:
        lag = np.minimum(np.arange(m), m - np.arange(m)) * spacing
        distance = np.hypot(lag[:, None], lag[None, :])
        eig = np.fft.fft2(covariance(components, distance)).real
        ratio = eig.min() / eig.max()
        if ratio >= -1e-10 or m >= 16 * n:
            break
        m *= 2
    if ratio < -1e-6:
        raise RuntimeError(f"circulant embedding not non-negative (min/max {ratio:.3g} at m={m})")
    noise = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
    draw = np.fft.fft2(np.sqrt(np.maximum(eig, 0) / (m * m)) * noise)
    return draw.real[:n, :n], m, float(ratio)


# ----------------------------------------------------------------------------------------------
# make

def split_tables(x, y, v, hidden_block, hidden_random):
    """train / test / blocks / random tables from point arrays and two disjoint boolean masks."""
    train = ~(hidden_block | hidden_random)
    part = lambda sel: {"x": x[sel], "y": y[sel], "v": v[sel]}
    blocks, rand = part(hidden_block), part(hidden_random)
    test = {k: np.concatenate([blocks[k], rand[k]]) for k in ("x", "y", "v")}
    return {"train": part(train), "test": test, "blocks_test": blocks, "random_test": rand}


def make_walker(seed):
    table = read_csv(WALKER_CSV)
    require(table, WALKER_CSV, "X", "Y", "V")
    ix, iy = table["X"].astype(int), table["Y"].astype(int)
    nx, ny = ix.max(), iy.max()
    grid = np.full((nx, ny), np.nan)
    grid[ix - 1, iy - 1] = table["V"]
    if len(table["V"]) != nx * ny or np.isnan(grid).any() or ix.min() != 1 or iy.min() != 1:
        raise InputError(f"{WALKER_CSV}: not a full grid X=1..{nx}, Y=1..{ny} with one row a cell")
    rng = streams(seed)["mask"]
    clouds, blobs = cloud_mask((nx, ny), rng)
    singles = np.zeros(nx * ny, dtype=bool)
    singles[random_singles(~clouds.ravel(), rng)] = True
    singles = singles.reshape(nx, ny)
    gx, gy = np.meshgrid(np.arange(1, nx + 1), np.arange(1, ny + 1), indexing="ij")
    tables = split_tables(gx.ravel().astype(float), gy.ravel().astype(float), grid.ravel(),
                          clouds.ravel(), singles.ravel())
    meta = {"field": "walker", "source": "datasets/walker_exhaustive.csv, variable V, x = X, y = Y",
            "layout": "grid", "grid": [int(nx), int(ny)], "x0": 1.0, "y0": 1.0, "spacing": 1.0,
            "cloud_blobs": blobs}
    return tables, meta, grid, clouds, singles


def make_synthetic(field, n, seed):
    cells = SYNTH_GRID * SYNTH_GRID
    if not 1 <= n <= cells:
        raise InputError(f"--n must be in 1..{cells} (distinct nodes of the {SYNTH_GRID}^2 grid)")
    spacing = SYNTH_SIDE / SYNTH_GRID
    components = FIELDS[field]
    rng = streams(seed)
    latent, m, ratio = simulate_grid(components, SYNTH_GRID, spacing, rng["field"])
    nodes = np.sort(rng["points"].choice(cells, size=n, replace=False))
    ix, iy = np.unravel_index(nodes, (SYNTH_GRID, SYNTH_GRID))
    x, y = (ix + 0.5) * spacing, (iy + 0.5) * spacing      # exact in binary and in 7 decimals
    v = latent[ix, iy] + SYNTH_NOISE_SD * rng["noise"].standard_normal(n)
    clouds, blobs = cloud_mask((SYNTH_GRID, SYNTH_GRID), rng["mask"])
    in_cloud = clouds[ix, iy]
    singles = np.zeros(n, dtype=bool)
    singles[random_singles(~in_cloud, rng["mask"])] = True
    tables = split_tables(x, y, v, in_cloud, singles)
    truth = {
        "field": field,
        "kernel": " + ".join(c["family"] for c in components),
        "components": [dict(c, formula=KERNEL_FORMULAS[c["family"]], l2=c["length_scale"] ** 2)
                       for c in components],
        "signal_variance": sum(c["signal_variance"] for c in components),
        "noise_sd": SYNTH_NOISE_SD, "noise_variance": round(SYNTH_NOISE_SD ** 2, 12),
        "mean": 0.0,
        "units": "x, y and length scales in metres; r is the Euclidean distance",
        "levgp_hyper": ({"kernel": components[0]["family"], "g2": components[0]["signal_variance"],
                         "l2": components[0]["length_scale"] ** 2, "w2": round(SYNTH_NOISE_SD ** 2, 12)}
                        if len(components) == 1 else None),
        "inputs": f"{n} distinct nodes, uniform without replacement, of the {SYNTH_GRID} x"
                  f" {SYNTH_GRID} cell centres ((i + 0.5) * {spacing} m, i = 0..{SYNTH_GRID - 1})"
                  f" of [0, {SYNTH_SIDE:g}]^2",
        "simulation": f"exact circulant embedding on a {m} x {m} torus (FFT), smallest/largest"
                      f" eigenvalue {ratio:.3g} (any negative clipped to 0); v = f + N(0, noise_sd^2)"
                      f" independently at every point, train and test",
    }
    meta = {"field": field, "layout": "points", "grid": [SYNTH_GRID, SYNTH_GRID],
            "x0": 0.5 * spacing, "y0": 0.5 * spacing, "spacing": spacing, "cloud_blobs": blobs}
    return tables, meta, truth, latent, clouds


def plot_mask(title, image, extent, clouds, points=None):
    """DIR/mask.png: the field with the clouds over it (and, for points, observed/hidden points)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    panels = 1 if points is None else 2
    fig, axes = plt.subplots(1, panels, figsize=(6.2 * panels, 5.4), squeeze=False)
    ax = axes[0, 0]
    vmin, vmax = np.percentile(image, [1, 99])
    im = ax.imshow(image.T, origin="lower", extent=extent, cmap="viridis", vmin=vmin, vmax=vmax)
    fig.colorbar(im, ax=ax, shrink=0.85)
    ax.imshow(np.where(clouds.T, 1.0, np.nan), origin="lower", extent=extent, cmap="Greys",
              vmin=0, vmax=1.5, alpha=0.75)
    if points is None:
        ax.set_title(f"{title}: clouds (grey), single hidden cells (red)")
    else:
        ax.set_title(f"{title}: latent field on the grid, clouds (grey)")
    if points is not None:
        ax = axes[0, 1]
        train, blocks, rand = points
        ax.scatter(train["x"], train["y"], c=train["v"], s=1.5, cmap="viridis", vmin=vmin,
                   vmax=vmax, linewidths=0)
        ax.scatter(blocks["x"], blocks["y"], c="0.75", s=1.5, linewidths=0)
        ax.scatter(rand["x"], rand["y"], c="red", s=3, linewidths=0)
        ax.set_title("points: observed (colour), cloud (grey), single hidden (red)")
        ax.set_aspect("equal")
        ax.set_xlim(extent[:2])
        ax.set_ylim(extent[2:])
    return fig, axes


def cmd_make(args):
    if args.field == "walker":
        if args.n is not None:
            raise InputError("--n applies to the synthetic fields only (walker uses all 78,000 cells)")
        tables, meta, grid, clouds, singles = make_walker(args.seed)
        fmt = {"x": "%d", "y": "%d", "v": "%.10g"}
    else:
        n = 20000 if args.n is None else args.n
        tables, meta, truth, latent, clouds = make_synthetic(args.field, n, args.seed)
        fmt = {"x": "%.7f", "y": "%.7f", "v": "%.10g"}
    os.makedirs(args.out, exist_ok=True)
    if args.field != "walker":
        write_json(os.path.join(args.out, "truth.json"), truth)
    for part, table in tables.items():
        write_csv(os.path.join(args.out, part + ".csv"), table, fmt=[fmt[k] for k in table])
    counts = {part: int(len(t["v"])) for part, t in tables.items()}
    total = counts["train"] + counts["test"]
    meta.update(seed=args.seed, counts=counts, hidden_fraction=counts["test"] / total,
                cloud_fraction_of_points=counts["blocks_test"] / total,
                cloud_fraction_of_grid=float(clouds.mean()),
                test_order="blocks_test rows, then random_test rows")
    write_json(os.path.join(args.out, "meta.json"), meta)

    import matplotlib.pyplot as plt
    if args.field == "walker":
        nx, ny = meta["grid"]
        fig, axes = plot_mask("Walker Lake V", grid, (0.5, nx + 0.5, 0.5, ny + 0.5), clouds)
        sx, sy = np.nonzero(singles)
        axes[0, 0].scatter(sx + 1, sy + 1, c="red", s=0.6, linewidths=0)
    else:
        fig, axes = plot_mask(args.field, latent, (0, SYNTH_SIDE, 0, SYNTH_SIDE), clouds,
                              (tables["train"], tables["blocks_test"], tables["random_test"]))
    fig.suptitle(f"{args.field}: {counts['train']} observed, {counts['blocks_test']} under clouds,"
                 f" {counts['random_test']} single hidden (seed {args.seed})")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "mask.png"), dpi=110)
    plt.close(fig)
    print(f"{args.out}: train {counts['train']}, test {counts['test']} (blocks"
          f" {counts['blocks_test']}, random {counts['random_test']}), hidden"
          f" {100 * meta['hidden_fraction']:.1f} %, {meta['cloud_blobs']} cloud blobs")


# ----------------------------------------------------------------------------------------------
# baselines

def knn_baseline(X, y, Xs, seed):
    """KNeighborsRegressor (distance weights), k from {5, 10, 20, 40} by 5-fold CV on RMSE."""
    from sklearn.model_selection import GridSearchCV, KFold
    from sklearn.neighbors import KNeighborsRegressor
    search = GridSearchCV(KNeighborsRegressor(weights="distance"),
                          {"n_neighbors": [5, 10, 20, 40]},
                          cv=KFold(5, shuffle=True, random_state=seed),
                          scoring="neg_root_mean_squared_error", n_jobs=1)
    search.fit(X, y)
    return search.predict(Xs), search.best_params_["n_neighbors"], -search.best_score_


def fit_exponential_hyper(X, y, size, seed):
    """Signal variance, length scale and noise variance of an exponential kernel (sklearn's
    ConstantKernel * Matern(nu=0.5) + WhiteKernel, maximum likelihood) on a random subsample
    of `size` points, y centred and scaled by the subsample's mean and sd (rescaled back)."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(y), size=min(size, len(y)), replace=False)
    Xs, ys = X[pick], y[pick]
    mu, sd = ys.mean(), ys.std()
    span = float(np.ptp(X, axis=0).max())
    kernel = (ConstantKernel(1.0, (1e-3, 1e2)) *
              Matern(length_scale=span / 10, length_scale_bounds=(span * 1e-3, span * 10), nu=0.5)
              + WhiteKernel(0.1, (1e-6, 1e1)))
    gp = GaussianProcessRegressor(kernel, normalize_y=False, n_restarts_optimizer=0,
                                  random_state=seed).fit(Xs, (ys - mu) / sd)
    k = gp.kernel_
    return {"signal_variance": float(k.k1.k1.constant_value * sd * sd),
            "length_scale": float(k.k1.k2.length_scale),
            "noise_variance": float(k.k2.noise_level * sd * sd),
            "subsample": int(len(pick)), "sklearn_kernel": str(k)}


def local_kriging(X, y, Xs, hyper, neighbours, kind, batch=2048):
    """Kriging of each test point from its `neighbours` nearest training points with the
    exponential kernel of `hyper`; kind "ordinary" (unknown constant mean per neighbourhood, the
    kriging system bordered by ones) or "simple" (the training mean). Returns the mean, the latent
    variance and the noisy variance (latent + noise variance)."""
    from scipy.spatial import cKDTree
    g2, ell, w2 = hyper["signal_variance"], hyper["length_scale"], hyper["noise_variance"]
    cov = lambda d: g2 * np.exp(-d / ell)
    k = min(neighbours, len(y))
    _, idx = cKDTree(X).query(Xs, k=k)
    idx = idx.reshape(len(Xs), k)
    global_mean = y.mean()
    mean, var = np.empty(len(Xs)), np.empty(len(Xs))
    for b0 in range(0, len(Xs), batch):
        nb = idx[b0:b0 + batch]
        P, Y = X[nb], y[nb]                                     # (b, k, 2), (b, k)
        K = cov(np.sqrt(((P[:, :, None] - P[:, None]) ** 2).sum(-1))) + w2 * np.eye(k)
        c = cov(np.sqrt(((P - Xs[b0:b0 + batch, None]) ** 2).sum(-1)))      # (b, k)
        if kind == "ordinary":
            B = len(nb)
            A = np.ones((B, k + 1, k + 1))
            A[:, :k, :k] = K
            A[:, k, k] = 0.0
            rhs = np.concatenate([c, np.ones((B, 1))], axis=1)[..., None]
            sol = np.linalg.solve(A, rhs)[..., 0]
            w, lagrange = sol[:, :k], sol[:, k]
            mean[b0:b0 + batch] = (w * Y).sum(-1)
            var[b0:b0 + batch] = g2 - (w * c).sum(-1) - lagrange
        else:
            sol = np.linalg.solve(K, np.stack([Y - global_mean, c], axis=-1))  # (b, k, 2)
            mean[b0:b0 + batch] = global_mean + (c * sol[..., 0]).sum(-1)
            var[b0:b0 + batch] = g2 - (c * sol[..., 1]).sum(-1)
    var = np.maximum(var, 0.0)
    return mean, var, var + w2


def cmd_baselines(args):
    tables, _ = load_split(args.dir)
    train, test = tables["train"], tables["test"]
    X = np.column_stack([train["x"], train["y"]])
    Xs = np.column_stack([test["x"], test["y"]])
    y = train["v"]
    if len(y) < 50:
        raise InputError(f"{args.dir}/train.csv: {len(y)} rows, too few for the baselines")
    report = {}

    t = time.time()
    pred, best_k, cv_rmse = knn_baseline(X, y, Xs, args.seed)
    write_csv(os.path.join(args.dir, "pred_knn.csv"), {"v_mean": pred})
    report["knn"] = {"k": int(best_k), "cv_rmse": float(cv_rmse), "seconds": time.time() - t}
    print(f"knn: k = {best_k} (5-fold CV RMSE {cv_rmse:.4g}), {time.time() - t:.1f} s")

    t = time.time()
    hyper = fit_exponential_hyper(X, y, args.subsample, args.seed)
    t_fit = time.time() - t
    mean, var, noisy = local_kriging(X, y, Xs, hyper, args.neighbours, args.kriging)
    write_csv(os.path.join(args.dir, "pred_localkrig.csv"),
              {"v_mean": mean, "v_var": var, "v_noisy_var": noisy})
    report["localkrig"] = dict(hyper, kriging=args.kriging, neighbours=args.neighbours,
                               hyper_seconds=t_fit, seconds=time.time() - t)
    print(f"localkrig ({args.kriging}, {args.neighbours} neighbours): signal variance"
          f" {hyper['signal_variance']:.4g}, length scale {hyper['length_scale']:.4g}, noise variance"
          f" {hyper['noise_variance']:.4g} (fit {t_fit:.1f} s on {hyper['subsample']} points),"
          f" {time.time() - t:.1f} s in all")
    write_json(os.path.join(args.dir, "baselines.json"), report)


# ----------------------------------------------------------------------------------------------
# score

def read_prediction(path, test, name="v"):
    """Mean and noisy variance (None if absent) of a prediction CSV, checked against test.csv."""
    pred = read_csv(path)
    n_pred, n_test = len(next(iter(pred.values()))), len(test["v"])
    if n_pred != n_test:
        raise InputError(f"{path}: {n_pred} rows, test.csv {n_test}: one prediction a test row,"
                         f" in the same order, is expected")
    for key in ("x", "y"):
        if key in pred and not np.allclose(pred[key], test[key], rtol=0, atol=1e-6):
            raise InputError(f"{path}: column {key} differs from test.csv's: rows out of order?")
    if f"{name}_mean" in pred:
        mean_col = f"{name}_mean"
    elif name in pred:
        mean_col = name
    else:
        means = [c for c in pred if c.endswith("_mean")]
        if len(means) != 1:
            raise InputError(f"{path}: no mean column ({name}_mean or {name}; has {', '.join(pred)})")
        mean_col, name = means[0], means[0][:-len("_mean")]
    noisy = pred.get(f"{name}_noisy_var")
    if noisy is not None and (np.any(noisy < 0) or not np.all(np.isfinite(noisy))):
        raise InputError(f"{path}: {name}_noisy_var has negative or non-finite values")
    if noisy is None and f"{name}_var" in pred:
        print(f"note: {path} has {name}_var but no {name}_noisy_var: probabilistic scores need the"
              f" noisy variance, so only RMSE and MAE are reported", file=sys.stderr)
    return pred[mean_col], noisy


def gaussian_crps(y, mu, sd):
    """CRPS of N(mu, sd^2) at y (closed form of Gneiting & Raftery 2007)."""
    from scipy.stats import norm
    sd = np.maximum(sd, 1e-300)
    z = (y - mu) / sd
    return sd * (z * (2 * norm.cdf(z) - 1) + 2 * norm.pdf(z) - 1 / math.sqrt(math.pi))


def metrics(y, mu, noisy_var):
    err = mu - y
    out = {"n": int(len(y)), "rmse": float(np.sqrt(np.mean(err ** 2))),
           "mae": float(np.mean(np.abs(err)))}
    if noisy_var is None:
        out.update(crps=None, coverage95=None, width95=None)
    else:
        sd = np.sqrt(noisy_var)
        out.update(crps=float(np.mean(gaussian_crps(y, mu, sd))),
                   coverage95=float(np.mean(np.abs(err) <= Z95 * sd)),
                   width95=float(np.mean(2 * Z95 * sd)))
    return out


def cmd_score(args):
    tables, _ = load_split(args.dir)
    test = tables["test"]
    mean, noisy = read_prediction(args.pred, test, args.output)
    nb = len(tables["blocks_test"]["v"])
    parts = {"all": slice(None), "blocks": slice(0, nb), "random": slice(nb, None)}
    name = args.name or os.path.splitext(os.path.basename(args.pred))[0]
    result = {part: metrics(test["v"][s], mean[s], None if noisy is None else noisy[s])
              for part, s in parts.items()}
    fmt = lambda v, spec: "-" if v is None else format(v, spec)
    print(f"{name} on {args.dir}")
    print(f"{'cells':<8}{'n':>7}{'RMSE':>11}{'MAE':>11}{'CRPS':>11}{'cover95':>9}{'width95':>11}")
    for part, r in result.items():
        print(f"{part:<8}{r['n']:>7}{fmt(r['rmse'], '.4g'):>11}{fmt(r['mae'], '.4g'):>11}"
              f"{fmt(r['crps'], '.4g'):>11}{fmt(r['coverage95'], '.3f'):>9}"
              f"{fmt(r['width95'], '.4g'):>11}")
    if args.json:
        scores = {}
        if os.path.isfile(args.json):
            try:
                scores = json.load(open(args.json))
            except json.JSONDecodeError as e:
                raise InputError(f"{args.json}: not JSON ({e}); not overwritten") from None
            if not isinstance(scores, dict):
                raise InputError(f"{args.json}: not a JSON object keyed by name; not overwritten")
        scores[name] = dict(result, pred=os.path.abspath(args.pred), dir=os.path.abspath(args.dir))
        write_json(args.json, scores)


# ----------------------------------------------------------------------------------------------
# plot

def cmd_plot(args):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    tables, meta = load_split(args.dir)
    train, test = tables["train"], tables["test"]
    mean, _ = read_prediction(args.pred, test, args.output)
    nb = len(tables["blocks_test"]["v"])
    x = np.concatenate([train["x"], test["x"]])
    y = np.concatenate([train["y"], test["y"]])
    truth = np.concatenate([train["v"], test["v"]])
    filled = np.concatenate([train["v"], mean])                # observed cells keep their values
    status = np.concatenate([np.zeros(len(train["v"])), np.ones(nb), 2 * np.ones(len(mean) - nb)])
    error = np.concatenate([np.full(len(train["v"]), np.nan), np.abs(mean - test["v"])])
    vmin, vmax = np.percentile(truth, [1, 99])
    emax = np.nanpercentile(error, 99)
    status_cmap = matplotlib.colors.ListedColormap(["#4c72b0", "0.8", "#d62728"])
    panels = [("truth", truth, "viridis", vmin, vmax),
              ("mask: observed (blue), cloud (grey), single (red)", status, status_cmap, -0.5, 2.5),
              ("gap-filled: observed + prediction", filled, "viridis", vmin, vmax),
              ("|prediction - truth| on hidden cells", error, "magma", 0, emax)]
    fig, axes = plt.subplots(2, 2, figsize=(11, 10))
    grid = meta.get("layout") == "grid"
    for ax, (title, values, cmap, lo, hi) in zip(axes.ravel(), panels):
        if grid:
            nx, ny = meta["grid"]
            ix = np.rint((x - meta["x0"]) / meta["spacing"]).astype(int)
            iy = np.rint((y - meta["y0"]) / meta["spacing"]).astype(int)
            image = np.full((nx, ny), np.nan)
            image[ix, iy] = values
            h = meta["spacing"] / 2
            im = ax.imshow(image.T, origin="lower", cmap=cmap, vmin=lo, vmax=hi,
                           extent=(x.min() - h, x.max() + h, y.min() - h, y.max() + h),
                           interpolation="nearest")
        else:
            keep = ~np.isnan(values)
            im = ax.scatter(x[keep], y[keep], c=values[keep], s=2, cmap=cmap, vmin=lo, vmax=hi,
                            linewidths=0)
            ax.set_aspect("equal")
        if "mask" not in title:
            fig.colorbar(im, ax=ax, shrink=0.8)
        ax.set_title(title, fontsize=10)
    name = os.path.splitext(os.path.basename(args.pred))[0]
    rmse = float(np.sqrt(np.mean((mean - test["v"]) ** 2)))
    fig.suptitle(f"{meta.get('field', args.dir)}: {name}, RMSE {rmse:.4g} on {len(mean)} hidden cells")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    plt.close(fig)
    print(f"wrote {args.out}")


# ----------------------------------------------------------------------------------------------

def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog="The module docstring (the top of this file) describes the"
                                            " files and has an example with levgp.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("make", help="build a benchmark directory")
    p.add_argument("--field", required=True, choices=["walker", "two-scale", "smooth", "rough"])
    p.add_argument("--out", required=True, help="directory to write")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="default %(default)s")
    p.add_argument("--n", type=int, default=None,
                   help="synthetic fields: number of points (default 20000)")
    p = sub.add_parser("baselines", help="kNN and local kriging predictions of test.csv")
    p.add_argument("--dir", required=True)
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="CV folds, subsample; default 1")
    p.add_argument("--neighbours", type=int, default=50, help="local kriging; default 50")
    p.add_argument("--subsample", type=int, default=2000,
                   help="training points for the hyperparameters; default 2000")
    p.add_argument("--kriging", choices=["ordinary", "simple"], default="ordinary",
                   help="ordinary: constant mean estimated per neighbourhood (default); simple:"
                        " the training mean")
    for name, help_ in (("score", "score a prediction CSV"), ("plot", "maps of a prediction")):
        p = sub.add_parser(name, help=help_)
        p.add_argument("--dir", required=True)
        p.add_argument("--pred", required=True, help="prediction CSV, one row per test.csv row")
        p.add_argument("--output", default="v", help="output name in the prediction's columns")
        if name == "score":
            p.add_argument("--name", help="row name (default: the prediction file's stem)")
            p.add_argument("--json", help="JSON file to add the scores to (a dict keyed by name)")
        else:
            p.add_argument("--out", required=True, help="PNG to write")
    return parser.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    commands = {"make": cmd_make, "baselines": cmd_baselines, "score": cmd_score, "plot": cmd_plot}
    try:
        commands[args.command](args)
    except InputError as e:
        print(f"gap_benchmark.py {args.command}: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
