#!/usr/bin/env python3
"""Independent reference for `levgp fit --method none`: scikit-learn's plain GP predictions.

Usage: sklearn_gp_predict.py TRAIN.csv TEST.csv G2 L2 W2 [KERNEL]
TRAIN.csv has the columns x1, x2, y; TEST.csv the columns x1, x2. Fits
GaussianProcessRegressor(ConstantKernel(g2) * RBF(sqrt(l2)) + WhiteKernel(w2), all fixed,
alpha = 0, normalize_y = False) to y minus its upper median (levgp's centring: its GP prior has
zero mean and it subtracts each output's upper median, the middle value of the sorted column)
and prints, per test row, the mean (the median added back) and the latent variance (the WhiteKernel's noise removed), with 17 significant digits.
KERNEL: se (default), matern12, matern32 or matern52. Exit code 3 if scikit-learn is missing.
"""
import sys

try:
    import numpy as np
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Matern, WhiteKernel
except ImportError as error:  # The C++ test skips on this exit code.
    print(f"cannot import scikit-learn: {error}", file=sys.stderr)
    sys.exit(3)


def read(path, names):
    with open(path) as stream:
        header = stream.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return data[:, [header.index(name) for name in names]]


def main():
    train, test = sys.argv[1], sys.argv[2]
    g2, l2, w2 = (float(v) for v in sys.argv[3:6])
    name = sys.argv[6] if len(sys.argv) > 6 else "se"
    x = read(train, ["x1", "x2"])
    y = read(train, ["y"])[:, 0]
    x_test = read(test, ["x1", "x2"])
    nu = {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}
    base = (RBF(np.sqrt(l2), length_scale_bounds="fixed") if name == "se"
            else Matern(np.sqrt(l2), length_scale_bounds="fixed", nu=nu[name]))
    kernel = (ConstantKernel(g2, constant_value_bounds="fixed") * base
              + WhiteKernel(w2, noise_level_bounds="fixed"))
    offset = np.sort(y)[len(y) // 2]
    gp = GaussianProcessRegressor(kernel=kernel, alpha=0.0, optimizer=None, normalize_y=False)
    gp.fit(x, y - offset)
    mean, std = gp.predict(x_test, return_std=True)
    # sklearn's std includes the WhiteKernel (its k(x*, x*) has the noise on the diagonal).
    for m, s in zip(mean + offset, std):
        print(f"{m:.17g} {s * s - w2:.17g}")


if __name__ == "__main__":
    main()
