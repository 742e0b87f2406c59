#!/usr/bin/python3
"""How many probes the probed diagonal of K^-1 needs, and how accurate it is (docs/scale_out.md).

1. Greedy distance colourings of 10^5 uniform 2-D points with about 30 neighbours per support
   radius, in the rows' (random) order and in Z-order, at 2, 2.5 and 3 radii: the probe counts.
2. The probed diagonal against numpy's dense inverse on 5,000 such points (Wendland k = 1 in
   2-D, (1 - r)^4 (4 r + 1), signal variance 1) for three noise variances: the largest and the
   median relative error, one draw of random signs.

This is an independent re-implementation of levgp's colouring and probing (not a call into it),
so that the figures check the idea rather than the code. Run with Debian's /usr/bin/python3
(numpy, scipy); about two minutes.
"""
import numpy as np
from scipy.spatial import cKDTree

NEIGHBOURS = 30
DISTANCES = (2.0, 2.5, 3.0)


def z_order(points, bits=16):
    q = (points * (2 ** bits - 1)).astype(np.int64)
    code = np.zeros(len(points), np.int64)
    for b in range(bits):
        code |= ((q[:, 0] >> b) & 1) << (2 * b)
        code |= ((q[:, 1] >> b) & 1) << (2 * b + 1)
    return np.argsort(code, kind="stable")


def greedy(balls, order):
    colour = -np.ones(len(balls), int)
    for i in order:
        taken = {colour[j] for j in balls[i]}
        c = 0
        while c in taken:
            c += 1
        colour[i] = c
    return colour


def colour_counts():
    n = 100_000
    points = np.random.default_rng(1).uniform(0, 1, (n, 2))
    radius = np.sqrt(NEIGHBOURS / (np.pi * n))
    tree = cKDTree(points)
    print(f"probes (colours) on {n} points, rows' order / Z-order:")
    for hops in DISTANCES:
        balls = tree.query_ball_point(points, hops * radius)
        rows = greedy(balls, range(n)).max() + 1
        z = greedy(balls, z_order(points)).max() + 1
        print(f"  {hops} radii: {rows} / {z}")


def accuracy():
    n = 5000
    rng = np.random.default_rng(2)
    points = rng.uniform(0, 1, (n, 2))
    radius = np.sqrt(NEIGHBOURS / (np.pi * n))
    r = np.sqrt(((points[:, None, :] - points[None, :, :]) ** 2).sum(-1)) / radius
    base = np.where(r < 1, (1 - r) ** 4 * (4 * r + 1), 0.0)
    del r
    tree = cKDTree(points)
    colourings = {h: greedy(tree.query_ball_point(points, h * radius), z_order(points))
                  for h in DISTANCES}
    print(f"probed diag(K^-1) on {n} points: largest / median relative error")
    for w2 in (0.0025, 1e-4, 1e-6):
        inverse = np.linalg.inv(base + w2 * np.eye(n))
        exact = np.diag(inverse)
        sign = rng.choice([-1.0, 1.0], n)
        for hops, colour in colourings.items():
            estimate = np.empty(n)
            for c in range(colour.max() + 1):
                members = colour == c
                estimate[members] = sign[members] * (inverse @ np.where(members, sign, 0.0))[members]
            error = np.abs(estimate - exact) / exact
            print(f"  w2 {w2:g}, {hops} radii ({colour.max() + 1} probes): "
                  f"{error.max():.2g} / {np.median(error):.2g}")


if __name__ == "__main__":
    colour_counts()
    accuracy()
