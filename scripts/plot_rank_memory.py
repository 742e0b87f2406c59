#!/usr/bin/python3
"""Plots the resident memory of each MPI rank over a fit (docs/scale_out.md), from the samples of
scripts/sample_rank_memory.sh and the fit's progress lines (the noise stages are marked):
  scripts/plot_rank_memory.py rss.txt fit.log OUT.png
"""
import re
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def main():
    samples, log, out = sys.argv[1:4]
    d = np.loadtxt(samples)
    stages = {}
    for line in open(log):
        m = re.search(r"stage (\d+) round +(\d+) .* ([\d.]+) s$", line)
        if m and int(m[1]) not in stages:
            stages[int(m[1])] = float(m[3])
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for rank in sorted(set(d[:, 1].astype(int))):
        x = d[d[:, 1] == rank]
        peak = x[:, 2].max() * 1024 / 1e9
        ax.plot(x[:, 0], x[:, 2] * 1024 / 1e9, lw=1, label=f"rank {rank} (peak {peak:.2f} GB)")
    for stage, t in stages.items():
        ax.axvline(t, color="grey", lw=0.6, ls=":")
        ax.text(t, ax.get_ylim()[1] * 0.97, f" stage {stage}", fontsize=7, va="top", color="grey")
    ax.set_xlabel("seconds since mpirun (stage lines: the stage's first flip round ends)")
    ax.set_ylabel("resident memory, GB")
    ax.set_ylim(bottom=0)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("levgp fit --solver mumps, 10^6 samples, 2 ranks: memory per rank", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=120)


if __name__ == "__main__":
    main()
