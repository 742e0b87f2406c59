#!/usr/bin/python3
"""Clean false alarms and the cost against the plain GP, before and after issue 33's changes.

Usage: /usr/bin/python3 scripts/plot_flag_calibration.py BEFORE.csv AFTER.csv OUT.png
Each CSV is a concatenation of `levgp experiment robustness` summary.csv files with a leading
column n (docs/results/robustness_issue33_*_summary.csv). Plots, per data set and n, the share of
clean samples flagged on clean data and the default's RMSE over the plain GP's, and the spikes'
recall at every rate.
"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def load(path):
    rows = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            if r["method"] != "RLfD-bin":
                continue
            rows[(f"{r['dataset']} n={r['n']}", r["type"], float(r["rate"]))] = r
    return rows


def main(before_path, after_path, out):
    before, after = load(before_path), load(after_path)
    sets = sorted({k[0] for k in after if k[1] == "none"})
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5), layout="constrained")
    width = 0.38
    x = range(len(sets))
    for axis, column, scale, title, target in (
            (axes[0], "false_alarm_mean", 100.0, "clean samples flagged on clean data (%)", 1.0),
            (axes[1], "ratio_plain_mean", 1.0, "RMSE over the plain GP's, clean data", 1.02)):
        for shift, rows, label in ((-width / 2, before, "before (3.89, steps' kernel)"),
                                   (width / 2, after, "after (4.81, inliers' refit)")):
            values = [scale * float(rows[(s, "none", 0.0)][column]) for s in sets]
            axis.bar([i + shift for i in x], values, width, label=label)
        axis.axhline(target, color="k", ls="--", lw=1, label="target")
        axis.set_xticks(list(x), sets, rotation=30, ha="right")
        axis.set_title(title)
        if column == "ratio_plain_mean":
            axis.set_ylim(0.85, 1.1)
        axis.legend(fontsize=8)
    rates = [0.01, 0.05, 0.1, 0.2, 0.3]
    for s in sets:
        recall = [float(after[(s, "spikes", r)]["recall_mean"]) for r in rates if (s, "spikes", r) in after]
        axes[2].plot(rates[:len(recall)], recall, marker="o", label=s)
    axes[2].axhline(0.95, color="k", ls="--", lw=1)
    axes[2].set_ylim(0.9, 1.01)
    axes[2].set_xlabel("spike rate")
    axes[2].set_title("spikes' recall, after")
    axes[2].legend(fontsize=8)
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main(*sys.argv[1:4])
