#!/usr/bin/env python3
"""Independent reference for `levgp evaluate`: scikit-learn's log marginal likelihood of a plain GP.

Usage: sklearn_oracle.py DATA.csv G2 L2 W2 [KERNEL]
DATA.csv has a header row and the columns x1, x2, y. Prints the log marginal likelihood of
ConstantKernel(g2) * RBF(sqrt(l2)) + WhiteKernel(w2), all fixed, alpha = 0, normalize_y = False,
with 17 significant digits. KERNEL: se (the default), matern12, matern32 or matern52 (Matern with
nu = 0.5, 1.5, 2.5 and length scale sqrt(l2) in place of the RBF). Exit code 3 if scikit-learn cannot be imported.
"""
import sys

try:
    import numpy as np
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Matern, WhiteKernel
except ImportError as error:  # The C++ test skips on this exit code.
    print(f"cannot import scikit-learn: {error}", file=sys.stderr)
    sys.exit(3)


def main():
    path, g2, l2, w2 = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
    with open(path) as stream:
        header = stream.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    columns = {name: index for index, name in enumerate(header)}
    x = data[:, [columns["x1"], columns["x2"]]]
    y = data[:, columns["y"]]
    name = sys.argv[5] if len(sys.argv) > 5 else "se"
    nu = {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}
    base = (RBF(np.sqrt(l2), length_scale_bounds="fixed") if name == "se"
            else Matern(np.sqrt(l2), length_scale_bounds="fixed", nu=nu[name]))
    kernel = (ConstantKernel(g2, constant_value_bounds="fixed") * base
              + WhiteKernel(w2, noise_level_bounds="fixed"))
    gp = GaussianProcessRegressor(kernel=kernel, alpha=0.0, optimizer=None, normalize_y=False)
    gp.fit(x, y)
    print(f"{gp.log_marginal_likelihood_value_:.17g}")


if __name__ == "__main__":
    main()
