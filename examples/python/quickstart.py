"""levgp quickstart: robust reconstruction of a sensory field with outliers.

    PYTHONPATH=build/python /usr/bin/python3 examples/python/quickstart.py [--out quickstart.png]

A notebook in script form: generate a field with 15% outlier sensors, fit a leveraged GP (leverages
and kernel hyperparameters), compare with the plain GP, and save a figure of the leverages and the
reconstruction.
"""
import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import levgp  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default="quickstart.png", help="PNG file to write")
parser.add_argument("--sensors", type=int, default=200)
args = parser.parse_args()

# 1. Data: 200 sensors on [0, 1]^2, 15% of them read an unrelated field.
problem = levgp.make_field_problem(sensors=args.sensors, outlier_rate=0.15, seed=2, grid=40)
X, y = problem.inputs, problem.outputs

# 2. The leveraged GP: a data-driven starting kernel, hyperparameters fitted with the leverages.
kernel = levgp.Kernel.initial("se", X, y)
gp = levgp.LeveragedGP(kernel, fit_hyperparameters=True)
summary = gp.fit(X, y)
print(summary.brief_report())
print("kernel:", gp.kernel)

# 3. The plain GP for comparison: same kernel, every leverage 1.
plain = levgp.LeveragedGP(gp.kernel)
plain.condition(X, y, np.ones(len(X)))

mean, variance, _ = gp.predict(problem.grid_inputs)
plain_mean = plain.predict(problem.grid_inputs)[0]
recall, precision = levgp.detection_scores(gp.leverage, problem.is_outlier, 0.5)
print(f"flagged {np.sum(gp.leverage < 0.5)} of {len(X)} sensors "
      f"(recall {recall:.2f}, precision {precision:.2f})")
print(f"grid RMSE: leveraged GP {levgp.rmse(mean[:, 0], problem.grid_truth):.4f}, "
      f"plain GP {levgp.rmse(plain_mean[:, 0], problem.grid_truth):.4f}")

# 4. The figure: truth, plain GP, leveraged GP, and the sensors coloured by leverage.
side = int(round(np.sqrt(len(problem.grid_truth))))
extent = (0, 1, 0, 1)
lo, hi = problem.grid_truth.min(), problem.grid_truth.max()


def image(ax, values, title):
    # The lattice is ordered (x1 slow, x2 fast): grid[i, j] is at (x1_i, x2_j); imshow wants rows = x2.
    grid = values.reshape(side, side)
    ax.imshow(grid.T, origin="lower", extent=extent, vmin=lo, vmax=hi, cmap="viridis")
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])


fig, axes = plt.subplots(1, 4, figsize=(16, 4.2))
image(axes[0], problem.grid_truth, "reference field")
image(axes[1], plain_mean[:, 0], "plain GP")
image(axes[2], mean[:, 0], "leveraged GP")
sc = axes[3].scatter(X[:, 0], X[:, 1], c=gp.leverage, cmap="coolwarm_r", vmin=0, vmax=1, s=18)
axes[3].scatter(X[problem.is_outlier, 0], X[problem.is_outlier, 1], facecolors="none",
                edgecolors="k", s=60, linewidths=0.8, label="true outlier")
axes[3].set_title("leverage per sensor")
axes[3].set_xlim(0, 1)
axes[3].set_ylim(0, 1)
axes[3].set_aspect("equal")
axes[3].legend(loc="upper right", fontsize=8)
fig.colorbar(sc, ax=axes[3], fraction=0.046)
fig.tight_layout()
fig.savefig(args.out, dpi=90)
print("wrote", args.out)
