"""A picture of a leveraged-GP fit (matplotlib), for levgp.plot_fit and `levgp fit --plot`.

Kinds, chosen from the data unless asked for:
- "1d" (one input): the predictive mean, a band of two latent standard deviations, and the
  samples coloured by their leverage (flagged samples, leverage < 0.5, drawn as crosses);
- "2d" (two inputs): the predicted field, the samples as dots and the flagged ones marked;
- "trajectories" (groups given): each demonstration as a path through the first two inputs,
  coloured by its leverage (flagged demonstrations dashed);
- "parity" (any other input dimension): predicted against observed, coloured by leverage.

Only matplotlib's object API is used (Figure and the Agg canvas, never pyplot), so that drawing
changes no global state of the caller's matplotlib. The PNG is written to a temporary file in the
target directory and renamed: an interrupted or failed plot never leaves a half-written file.

As a program (what `levgp fit --plot` runs):
    python3 -m levgp.plotting MODEL.json OUT.png [--data CSV --groups COLUMN] [--kind KIND]
    python3 -m levgp.plotting --check        (exit 0 when numpy, matplotlib and levgp import)
"""
import argparse
import os
import sys
import tempfile

import numpy as np

KINDS = ("auto", "1d", "2d", "trajectories", "parity")
# Below this leverage a sample counts as flagged, as everywhere in levgp (outlier_mask_).
_FLAG = 0.5


def _model_data(model):
    """(binding model, training inputs, training outputs, leverages) of a fitted model."""
    from . import _levgp

    if isinstance(model, _levgp.LeveragedGP):
        gp = model
    elif hasattr(model, "model_"):  # levgp.sklearn estimators
        gp = model.model_
    else:
        raise TypeError("plot_fit needs a fitted levgp.LeveragedGP or levgp.sklearn estimator, "
                        f"got {type(model).__name__}")
    if not gp.is_conditioned:
        raise ValueError("plot_fit needs a fitted model (call fit first)")
    return gp, gp.inputs, gp.outputs, gp.leverage


def _group_ids(groups, n):
    groups = np.asarray(groups).ravel()
    if groups.shape[0] != n:
        raise ValueError(f"groups has {groups.shape[0]} entries for {n} samples")
    _, ids = np.unique(groups, return_inverse=True)
    return ids


def plot_fit(model, X=None, y=None, path=None, groups=None, kind="auto", output=0, title=None,
             grid=200, dpi=120):
    """Draws the fit of `model` to the PNG file `path` and returns path.

    model: a fitted levgp.LeveragedGP, LeveragedGPRegressor or LeveragedGPOutlierDetector.
    X, y: the samples to draw with their leverages; None (default): the model's training data.
    When given they must be the training samples (the leverages are per training sample).
    groups: one label per sample (demonstrations): draws the "trajectories" kind.
    kind: "auto" (from the data, see the module doc), "1d", "2d", "trajectories" or "parity".
    output: which output column to draw for multi-output models.
    grid: prediction points per axis (1d: along the axis; 2d: grid x grid).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if path is None:
        raise ValueError("plot_fit needs a path for the PNG file")
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    gp, train_x, train_y, leverage = _model_data(model)
    if X is not None or y is not None:
        if X is None or y is None:
            raise ValueError("give both X and y, or neither (the training data)")
        X = np.asarray(X, dtype=float).reshape(len(leverage), -1)
        y = np.asarray(y, dtype=float).reshape(len(leverage), -1)
    else:
        X, y = train_x, train_y
    if not 0 <= output < y.shape[1]:
        raise ValueError(f"output {output} out of range: the model has {y.shape[1]} outputs")
    d = X.shape[1]
    if kind == "auto":
        kind = ("trajectories" if groups is not None and d >= 2 else
                "1d" if d == 1 else "2d" if d == 2 else "parity")
    if kind == "1d" and d != 1:
        raise ValueError(f"kind '1d' needs one input column, the model has {d}")
    if kind in ("2d", "trajectories") and d < 2:
        raise ValueError(f"kind '{kind}' needs two input columns, the model has {d}")
    if kind == "trajectories" and groups is None:
        raise ValueError("kind 'trajectories' needs groups (one demonstration id per sample)")

    figure = Figure(figsize=(7.0, 5.0), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    flagged = leverage < _FLAG
    target = y[:, output]
    leverage_colours = {"cmap": "RdYlGn", "vmin": 0.0, "vmax": 1.0}
    if kind == "1d":
        lo, hi = X[:, 0].min(), X[:, 0].max()
        pad = 0.05 * (hi - lo if hi > lo else 1.0)
        line = np.linspace(lo - pad, hi + pad, grid)[:, None]
        mean, variance, _ = gp.predict(line)
        std = np.sqrt(variance[:, output])
        axes.fill_between(line[:, 0], mean[:, output] - 2 * std, mean[:, output] + 2 * std,
                          color="tab:blue", alpha=0.2, label="mean ± 2 sd (latent)")
        axes.plot(line[:, 0], mean[:, output], color="tab:blue", lw=2, label="predictive mean")
        points = axes.scatter(X[~flagged, 0], target[~flagged], c=leverage[~flagged], s=22,
                              edgecolors="black", linewidths=0.4, label="samples",
                              **leverage_colours)
        axes.scatter(X[flagged, 0], target[flagged], c=leverage[flagged], marker="X", s=70,
                     edgecolors="black", linewidths=0.6,
                     label=f"flagged ({int(flagged.sum())})", **leverage_colours)
        figure.colorbar(points, ax=axes, label="leverage")
        axes.set_xlabel("x")
        axes.set_ylabel("y" if y.shape[1] == 1 else f"y{output + 1}")
        axes.legend(loc="best", fontsize="small")
    elif kind == "2d":
        (x0, x1), (y0, y1) = ((X[:, k].min(), X[:, k].max()) for k in (0, 1))
        gx, gy = np.meshgrid(np.linspace(x0, x1, grid), np.linspace(y0, y1, grid))
        points = np.column_stack([gx.ravel(), gy.ravel()])
        if d > 2:  # the other inputs at their median: a slice of the field
            rest = np.tile(np.median(X[:, 2:], axis=0), (points.shape[0], 1))
            points = np.column_stack([points, rest])
        field = gp.predict(points)[0][:, output].reshape(gx.shape)
        image = axes.pcolormesh(gx, gy, field, cmap="viridis", shading="auto")
        figure.colorbar(image, ax=axes, label="predicted mean")
        axes.scatter(X[~flagged, 0], X[~flagged, 1], s=10, c="white", edgecolors="black",
                     linewidths=0.4, label="samples")
        axes.scatter(X[flagged, 0], X[flagged, 1], s=60, c="red", marker="X", edgecolors="black",
                     linewidths=0.6, label=f"flagged ({int(flagged.sum())})")
        axes.set_xlabel("x1")
        axes.set_ylabel("x2")
        axes.set_aspect("equal", adjustable="box")
        # Below the field, where it hides no sample.
        axes.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize="small")
    elif kind == "trajectories":
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        ids = _group_ids(groups, X.shape[0])
        colours = ScalarMappable(norm=Normalize(0.0, 1.0), cmap="RdYlGn")
        flagged_groups = 0
        for group in np.unique(ids):
            rows = np.flatnonzero(ids == group)
            g = float(leverage[rows].mean())
            bad = g < _FLAG
            flagged_groups += bad
            axes.plot(X[rows, 0], X[rows, 1], color=colours.to_rgba(g), lw=1.0 if bad else 1.4,
                      ls="--" if bad else "-", alpha=0.9, zorder=3 if bad else 2)
            axes.plot(X[rows[0], 0], X[rows[0], 1], "o", ms=3, color=colours.to_rgba(g))
        figure.colorbar(colours, ax=axes, label="leverage of the demonstration")
        axes.set_xlabel("x1")
        axes.set_ylabel("x2")
        axes.set_aspect("equal", adjustable="datalim")
        axes.plot([], [], "k-", label="demonstration (dot: start)")
        axes.plot([], [], "k--", label=f"flagged ({flagged_groups} of {len(np.unique(ids))})")
        axes.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize="small")
    else:  # parity
        predicted = gp.predict(X)[0][:, output]
        points = axes.scatter(target, predicted, c=leverage, s=18, edgecolors="black",
                              linewidths=0.3, **leverage_colours)
        lo, hi = min(target.min(), predicted.min()), max(target.max(), predicted.max())
        axes.plot([lo, hi], [lo, hi], color="grey", lw=1, ls=":")
        figure.colorbar(points, ax=axes, label="leverage")
        axes.set_xlabel("observed")
        axes.set_ylabel("predicted (at the training inputs)")
    axes.set_title(title if title is not None else
                   f"levgp fit: {gp.kernel.name} kernel, {int(flagged.sum())} of "
                   f"{len(leverage)} samples flagged")
    _save_atomically(figure, path, dpi)
    return path


def _save_atomically(figure, path, dpi):
    directory = os.path.dirname(os.path.abspath(path))
    handle, temporary = tempfile.mkstemp(prefix=".levgp-plot-", suffix=".png", dir=directory)
    try:
        with os.fdopen(handle, "wb") as stream:
            figure.savefig(stream, format="png", dpi=dpi)
        # mkstemp makes the file private (0600); the picture gets the permissions of any new file.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python3 -m levgp.plotting",
                                     description="Draws a levgp model file's fit to a PNG.")
    parser.add_argument("model", nargs="?", help="model JSON file (levgp fit --model)")
    parser.add_argument("out", nargs="?", help="PNG file to write")
    parser.add_argument("--data", help="the CSV the model was fitted on (for --groups)")
    parser.add_argument("--groups", help="column of --data with one demonstration id per row")
    parser.add_argument("--kind", default="auto", choices=KINDS)
    parser.add_argument("--check", action="store_true",
                        help="only check that numpy, matplotlib and levgp import")
    args = parser.parse_args(argv)
    try:
        import matplotlib  # noqa: F401
        from . import _levgp
    except ImportError as error:
        print(f"levgp plot: error: cannot import {error.name or error} ({error}); the plot needs "
              "numpy and matplotlib (Debian: apt-get install python3-matplotlib)",
              file=sys.stderr)
        return 3
    if args.check:
        return 0
    if not args.model or not args.out:
        parser.error("MODEL and OUT are required")
    if (args.data is None) != (args.groups is None):
        parser.error("--data and --groups go together")
    try:
        model, _ = _levgp.load_model(args.model)
        groups = None
        if args.groups:
            columns, values = _levgp.read_csv(args.data)
            if args.groups not in columns:
                raise ValueError(f"--groups: no column '{args.groups}' in {args.data}")
            groups = values[:, columns.index(args.groups)]
        plot_fit(model, path=args.out, groups=groups, kind=args.kind)
    except (ValueError, TypeError, OSError) as error:
        print(f"levgp plot: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
