#!/usr/bin/python3
"""The scale-out test field (docs/scale_out.md): N uniform points of the unit square, a smooth
field (random Fourier features of an SE kernel, length scale 0.1) plus noise of sd 0.05, and a
spike of +-U(2, 5) on each sample with probability 0.05.

    /usr/bin/python3 scripts/scale_out_field.py N SEED OUT.csv

writes OUT.csv (columns x1, x2, y) and OUT.csv.bad.npy (the spiked samples, a boolean mask) for
scoring the flags. 10^6 samples: SEED 6; 10^5: SEED 5 (the figures of 19 December).
"""
import sys

import numpy as np


def main():
    n, seed, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    rng = np.random.default_rng(seed)
    features, length = 2000, 0.1
    W = rng.normal(0, 1 / length, (features, 2))
    B = rng.uniform(0, 2 * np.pi, features)
    X = rng.uniform(0, 1, (n, 2))
    y = np.empty(n)
    for s in range(0, n, 50000):  # in slices: n x features at once would be 16 GB at 10^6
        y[s:s + 50000] = np.sqrt(2.0 / features) * np.cos(X[s:s + 50000] @ W.T + B).sum(1)
    y += 0.05 * rng.normal(size=n)
    bad = rng.uniform(size=n) < 0.05
    y[bad] += rng.choice([-1.0, 1.0], bad.sum()) * rng.uniform(2.0, 5.0, bad.sum())
    np.savetxt(out, np.column_stack([X, y]), delimiter=",", header="x1,x2,y", comments="",
               fmt="%.17g")
    np.save(out + ".bad.npy", bad)
    print(f"{n} samples, {bad.sum()} spiked")


if __name__ == "__main__":
    main()
