#!/usr/bin/python3
"""Plots of `levgp experiment` results (Debian's /usr/bin/python3 with numpy and matplotlib).

  scripts/plot_experiments.py field DIR [--title T]       Fig. 5-like curves, Fig. 4-like panels
  scripts/plot_experiments.py navigation DIR [--title T]  Fig. 6-like curves, Fig. 7-like map
  scripts/plot_experiments.py table DIR --metric M        Markdown table of M (mean +- s.e.)

PNGs are written into DIR.
"""
import argparse
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STYLE = {
    "RLfD-bin": ("tab:red", "o", "-"),
    "RLfD-l1": ("tab:orange", "s", "-"),
    "RLfD-l2": ("tab:brown", "^", "--"),
    "RLfD-No": ("tab:pink", "v", "--"),
    "LfD-GP": ("tab:blue", "x", ":"),
    "LfD-kNN": ("tab:gray", "+", ":"),
    "LfD-RGP": ("tab:purple", "d", "-."),
    "LfD-Trim": ("tab:olive", "*", "-."),
    "RRP": ("tab:cyan", "p", "-."),
    "LfD-Ref": ("black", ".", "-"),
    "Expert": ("tab:green", "", "--"),
}


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def number(text):
    try:
        return float(text)
    except ValueError:
        return math.nan


def curves(summary, metrics, labels, out, title):
    rows = read_rows(summary)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6))
    for ax, metric, label in zip(np.atleast_1d(axes), metrics, labels):
        for m in methods:
            mine = [r for r in rows if r["method"] == m]
            x = np.array([100 * number(r["outlier_rate"]) for r in mine])
            y = np.array([number(r[metric + "_mean"]) for r in mine])
            e = np.array([number(r[metric + "_se"]) for r in mine])
            if np.all(np.isnan(y)):
                continue
            color, marker, line = STYLE.get(m, (None, "o", "-"))
            ax.errorbar(x, y, yerr=e, label=m, color=color, marker=marker, linestyle=line,
                        capsize=2, markersize=4, linewidth=1.2)
        ax.set_xlabel("outlier rate (%)")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=7, ncol=2)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    print("wrote", out)


def grid_image(x1, x2, values):
    """(image, extent) when the points form a full regular grid, else None."""
    u1, u2 = np.unique(x1), np.unique(x2)
    if len(u1) * len(u2) != len(values):
        return None
    i1 = np.searchsorted(u1, x1)
    i2 = np.searchsorted(u2, x2)
    image = np.full((len(u2), len(u1)), np.nan)
    image[i2, i1] = values
    return image, (u1[0], u1[-1], u2[0], u2[-1])


def field_panels(directory, rate, title):
    fields = os.path.join(directory, "fields_rate%d.csv" % rate)
    sensors = os.path.join(directory, "sensors_rate%d.csv" % rate)
    if not (os.path.exists(fields) and os.path.exists(sensors)):
        return
    f = np.genfromtxt(fields, delimiter=",", names=True, deletechars="")
    s = np.genfromtxt(sensors, delimiter=",", names=True, deletechars="")
    names = [n for n in f.dtype.names if n not in ("x1", "x2")]
    panels = ["truth"] + [n for n in names if n != "truth"]
    cols = min(4, len(panels))
    rows = int(math.ceil(len(panels) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.0 * rows), squeeze=False)
    lo, hi = np.nanpercentile(f["truth"], [1, 99])
    outlier = s["is_outlier"] > 0.5
    for k, name in enumerate(panels):
        ax = axes[k // cols][k % cols]
        values = f[name]
        image = grid_image(f["x1"], f["x2"], values)
        if image is not None:
            ax.imshow(image[0], origin="lower", extent=image[1], vmin=lo, vmax=hi, cmap="viridis")
        else:
            ax.scatter(f["x1"], f["x2"], c=values, s=12, vmin=lo, vmax=hi, cmap="viridis")
        rmse = math.sqrt(np.nanmean((values - f["truth"]) ** 2))
        label = "reference" if name == "truth" else "%s (RMSE %.3f)" % (name, rmse)
        ax.set_title(label, fontsize=8)
        lev = "leverage_" + name
        if name == "truth":
            ax.scatter(s["x1"][~outlier], s["x2"][~outlier], s=4, c="white", marker="o")
            ax.scatter(s["x1"][outlier], s["x2"][outlier], s=10, c="red", marker="x")
        elif lev in s.dtype.names:
            flagged = s[lev] < 0.5
            ax.scatter(s["x1"][flagged], s["x2"][flagged], s=10, c="red", marker="x", linewidths=0.8)
        ax.set_xticks([])
        ax.set_yticks([])
    for k in range(len(panels), rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle((title + ": " if title else "") +
                 "run 0, %d%% outliers (red x: true outliers / flagged, leverage < 0.5)" % rate,
                 fontsize=9)
    fig.tight_layout()
    out = os.path.join(directory, "field_panels_rate%d.png" % rate)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    print("wrote", out)


def navigation_map(directory, title):
    path_map = os.path.join(directory, "navigation_map.csv")
    path_traj = os.path.join(directory, "navigation_trajectories.csv")
    if not (os.path.exists(path_map) and os.path.exists(path_traj)):
        print("no map in", directory, "(a summary copied alone): curves only")
        return
    if not (os.path.exists(path_map) and os.path.exists(path_traj)):
        return
    m = np.genfromtxt(path_map, delimiter=",", names=True)
    image, extent = grid_image(m["x1"], m["x2"], m["reward"])
    rows = read_rows(path_traj)
    methods = [x for x in dict.fromkeys(r["method"] for r in rows) if x != "demo"]
    panels = ["demo"] + methods
    cols = min(4, len(panels))
    nrows = int(math.ceil(len(panels) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 3.1 * nrows), squeeze=False)
    for k, name in enumerate(panels):
        ax = axes[k // cols][k % cols]
        ax.imshow(image, origin="lower", extent=extent, cmap="Greys_r", alpha=0.9)
        mine = [r for r in rows if r["method"] == name]
        for t in dict.fromkeys(r["trajectory"] for r in mine):
            pts = [r for r in mine if r["trajectory"] == t]
            xs = [float(r["x"]) for r in pts]
            ys = [float(r["y"]) for r in pts]
            bad = name == "demo" and pts[0]["is_outlier"] == "1"
            color = "red" if bad else STYLE.get(name, ("tab:blue",))[0]
            if name == "demo" and not bad:
                color = "tab:green"
            ax.plot(xs, ys, color=color, linewidth=1.0)
            ax.plot(xs[0], ys[0], marker="o", color=color, markersize=2.5)
        ax.set_title("demonstrations (red: outliers)" if name == "demo" else name, fontsize=8)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xticks([])
        ax.set_yticks([])
    for k in range(len(panels), nrows * cols):
        axes[k // cols][k % cols].axis("off")
    info = os.path.join(directory, "navigation_display.csv")
    rate = read_rows(info)[0]["outlier_rate"] if os.path.exists(info) else "?"
    fig.suptitle((title + ": " if title else "") + "reward map (bright = high), run 0, %g%% outliers"
                 % (100 * float(rate)), fontsize=9)
    fig.tight_layout()
    out = os.path.join(directory, "navigation_map.png")
    fig.savefig(out, dpi=80)
    plt.close(fig)
    print("wrote", out)


def table(summary, metric):
    rows = read_rows(summary)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    rates = list(dict.fromkeys(r["outlier_rate"] for r in rows))
    print("| method | " + " | ".join("%g %%" % (100 * float(r)) for r in rates) + " |")
    print("|---" * (len(rates) + 1) + "|")
    for m in methods:
        cells = []
        for rate in rates:
            r = [x for x in rows if x["method"] == m and x["outlier_rate"] == rate][0]
            mean, se = number(r[metric + "_mean"]), number(r[metric + "_se"])
            cells.append("-" if math.isnan(mean) else "%.3f ± %.3f" % (mean, se))
        print("| %s | %s |" % (m, " | ".join(cells)))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("kind", choices=["field", "navigation", "table"])
    parser.add_argument("directory")
    parser.add_argument("--title", default="")
    parser.add_argument("--metric", default="rmse")
    args = parser.parse_args()
    summary = os.path.join(args.directory, "summary.csv")
    if not os.path.exists(summary):
        sys.exit("no summary.csv in " + args.directory)
    if args.kind == "table":
        table(summary, args.metric)
    elif args.kind == "field":
        curves(summary, ["rmse", "sparsity", "recall", "precision"],
               ["reconstruction RMSE", "sparsity (leverage < 1 - 1e-3)", "recall (leverage < 0.5)",
                "precision (leverage < 0.5)"],
               os.path.join(args.directory, "field_curves.png"), args.title)
        for name in sorted(os.listdir(args.directory)):
            if name.startswith("fields_rate") and name.endswith(".csv"):
                field_panels(args.directory, int(name[len("fields_rate"):-4]), args.title)
    else:
        metrics = ["expected_reward", "sparsity", "recall", "precision"]
        labels = ["expected discounted reward", "sparsity", "recall (leverage < 0.5)",
                  "precision (leverage < 0.5)"]
        if "trajectory_recall_mean" in read_rows(summary)[0]:
            # Detection per demonstration (mean leverage of its samples below 0.5).
            metrics[2:] = ["recall", "trajectory_recall", "trajectory_precision"]
            labels[2:] = ["recall per sample", "recall per trajectory",
                          "precision per trajectory"]
        curves(summary, metrics, labels,
               os.path.join(args.directory, "navigation_curves.png"), args.title)
        navigation_map(args.directory, args.title)


if __name__ == "__main__":
    main()
