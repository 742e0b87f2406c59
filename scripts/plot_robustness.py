#!/usr/bin/python3
"""Plots of the contamination battery (levgp experiment robustness).

Usage: scripts/plot_robustness.py DIR OUTPNG_PREFIX

Reads DIR/summary.csv and writes
  OUTPNG_PREFIX_rmse_<type>.png  for each contamination type: RMSE (mean +- s.e.) against the rate,
                                 one line per method, one panel per data set; the clean cell
                                 (none, 0) is every type's point at rate 0;
  OUTPNG_PREFIX_detection.png    recall (solid) and precision (dashed) of "leverage < 0.5" against
                                 the rate, rows = types, columns = data sets (methods that flag).
Needs matplotlib only (no numpy); run it with Debian's /usr/bin/python3 (Agg backend, no display).
"""
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

DATASET_ORDER = ["synthetic", "meuse", "jura", "walker", "pm10"]
TYPE_ORDER = ["field", "spikes", "shift", "blobs"]
# Methods whose flags are not their own: the plain GP flags nothing, the clean-data GP is the oracle.
NO_DETECTION = {"LfD-GP", "LfD-Ref"}


def read_summary(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"{path}: no rows")
    for r in rows:
        for key, value in r.items():
            if key not in ("dataset", "type", "method"):
                r[key] = float(value) if value not in ("", "nan") else math.nan
    return rows


def ordered(values, order):
    present = list(dict.fromkeys(values))
    return [v for v in order if v in present] + [v for v in present if v not in order]


def series(rows, dataset, ctype, method, metric):
    """Points (rate, mean, se) of one method: the clean cell, then the type's rates."""
    points = []
    for r in rows:
        if r["dataset"] != dataset or r["method"] != method:
            continue
        if r["type"] == ctype or (r["type"] == "none" and r["rate"] == 0.0):
            points.append((r["rate"], r[metric + "_mean"], r[metric + "_se"]))
    return sorted(points)


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    directory, prefix = sys.argv[1], sys.argv[2]
    rows = read_summary(os.path.join(directory, "summary.csv"))
    datasets = ordered([r["dataset"] for r in rows], DATASET_ORDER)
    types = ordered([r["type"] for r in rows if r["type"] != "none"], TYPE_ORDER)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    colours = {m: plt.cm.tab10(i % 10) for i, m in enumerate(methods)}
    if not types:
        sys.exit("summary.csv has only the clean cell: nothing to plot against the rate")
    written = []

    for ctype in types:
        fig, axes = plt.subplots(1, len(datasets), figsize=(3.2 * len(datasets), 3.2), squeeze=False)
        for ax, dataset in zip(axes[0], datasets):
            for method in methods:
                pts = series(rows, dataset, ctype, method, "rmse")
                if not pts:
                    continue
                x = [100 * p[0] for p in pts]
                ax.errorbar(x, [p[1] for p in pts], yerr=[p[2] for p in pts], label=method,
                            color=colours[method], marker="o", ms=3, capsize=2,
                            ls="--" if method == "LfD-Ref" else "-")
            ax.set_title(dataset)
            ax.set_xlabel("contaminated (%)")
            ax.set_yscale("log")
            ax.grid(alpha=0.3, which="both")
        axes[0][0].set_ylabel("RMSE against the clean reference")
        axes[0][-1].legend(fontsize=7)
        fig.suptitle(f"contamination: {ctype}")
        fig.tight_layout()
        out = f"{prefix}_rmse_{ctype}.png"
        fig.savefig(out, dpi=110)
        plt.close(fig)
        written.append(out)

    flaggers = [m for m in methods if m not in NO_DETECTION]
    if flaggers:
        fig, axes = plt.subplots(len(types), len(datasets),
                                 figsize=(3.0 * len(datasets), 2.6 * len(types)), squeeze=False)
        for i, ctype in enumerate(types):
            for j, dataset in enumerate(datasets):
                ax = axes[i][j]
                for method in flaggers:
                    # Recall and precision at the clean cell are conventions (1, share of runs that
                    # flag nothing): only the contaminated rates are drawn.
                    pts = [p for p in series(rows, dataset, ctype, method, "recall") if p[0] > 0]
                    pre = [p for p in series(rows, dataset, ctype, method, "precision") if p[0] > 0]
                    if not pts:
                        continue
                    ax.plot([100 * p[0] for p in pts], [p[1] for p in pts], color=colours[method],
                            marker="o", ms=3, label=f"{method}")
                    ax.plot([100 * p[0] for p in pre], [p[1] for p in pre], color=colours[method],
                            marker="s", ms=3, ls="--")
                ax.set_ylim(-0.03, 1.03)
                ax.grid(alpha=0.3)
                if i == 0:
                    ax.set_title(dataset)
                if j == 0:
                    ax.set_ylabel(f"{ctype}\nrecall — / precision --")
                if i == len(types) - 1:
                    ax.set_xlabel("contaminated (%)")
        axes[0][-1].legend(fontsize=7)
        fig.tight_layout()
        out = f"{prefix}_detection.png"
        fig.savefig(out, dpi=100)
        plt.close(fig)
        written.append(out)
    for out in written:
        print("wrote", out)


if __name__ == "__main__":
    main()
