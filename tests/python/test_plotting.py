"""Tests of levgp.plot_fit: every kind of picture is drawn, and a failed plot leaves no file.

Run by ctest (test python_plotting) with Debian's /usr/bin/python3 and matplotlib. With
LEVGP_PLOT_DIR set, the pictures are kept there too (docs/img/python_*.png are made this way).
"""
import os
import shutil

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import levgp  # noqa: E402
from levgp.sklearn import LeveragedGPRegressor  # noqa: E402

KEEP = os.environ.get("LEVGP_PLOT_DIR")


def png(path):
    with open(path, "rb") as stream:
        return stream.read(8) == b"\x89PNG\r\n\x1a\n"


def keep(path, name):
    if KEEP:
        shutil.copy(path, os.path.join(KEEP, name))


def draw(tmp_path, model, name, **kwargs):
    path = str(tmp_path / name)
    assert levgp.plot_fit(model, path=path, **kwargs) == path
    assert png(path)
    assert [f for f in os.listdir(tmp_path) if f.startswith(".levgp-plot-")] == []
    keep(path, name)
    return path


def test_one_input(tmp_path):
    rng = np.random.default_rng(4)
    x = np.sort(rng.uniform(0, 1, 80))[:, None]
    y = np.sin(6 * x[:, 0]) + 0.05 * rng.normal(size=80)
    y[[10, 30, 31, 55]] += [2.5, -2.0, 2.2, 1.8]
    est = LeveragedGPRegressor(kernel="se").fit(x, y)
    assert est.outlier_mask_.sum() >= 4
    draw(tmp_path, est, "python_fit_1d.png")


def test_two_inputs_the_bundled_field(tmp_path):
    source = os.environ.get("LEVGP_SOURCE_DIR", os.path.join(os.path.dirname(__file__), "..", ".."))
    columns, values = levgp.read_csv(os.path.join(source, "datasets", "field_outliers.csv"))
    X, y = values[:, :2], values[:, columns.index("y")]
    est = LeveragedGPRegressor().fit(X, y)
    draw(tmp_path, est, "python_fit_2d.png", X=X, y=y)
    # The binding's own model draws the same way.
    draw(tmp_path, est.model_, "binding_fit_2d.png")


def demonstrations(n=24, steps=15, seed=1):
    """n demonstrations of a 2-D policy (state: position; action: velocity) spiralling in to the
    origin; every sixth demonstrator (1, 7, 13, 19) turns the wrong way round."""
    rng = np.random.default_rng(seed)
    states, actions, groups = [], [], []
    for d in range(n):
        position = rng.uniform(-1, 1, 2)
        sign = -1.0 if d % 6 == 1 else 1.0
        for _ in range(steps):
            velocity = np.array([-position[1], position[0]]) - 0.3 * position
            states.append(position.copy())
            actions.append(sign * velocity + 0.02 * rng.normal(size=2))
            groups.append(d)
            position = position + 0.15 * sign * velocity
    return np.array(states), np.array(actions), np.array(groups)


def test_trajectories(tmp_path):
    states, actions, groups = demonstrations()
    est = LeveragedGPRegressor().fit(states, actions, groups=groups)
    flagged = sorted({int(g) for g in groups[est.outlier_mask_]})
    assert flagged == [1, 7, 13, 19]
    draw(tmp_path, est, "python_fit_trajectories.png", groups=groups)


def test_parity_for_more_inputs(tmp_path):
    rng = np.random.default_rng(2)
    X = rng.uniform(size=(70, 3))
    y = X.sum(axis=1) + 0.05 * rng.normal(size=70)
    y[::9] += 3
    est = LeveragedGPRegressor(kernel="se").fit(X, y)
    draw(tmp_path, est, "python_fit_parity.png")


def test_bad_calls_and_atomic_write(tmp_path, monkeypatch):
    x = np.linspace(0, 1, 20)[:, None]
    est = LeveragedGPRegressor(kernel="se").fit(x, np.sin(5 * x[:, 0]))
    with pytest.raises(ValueError, match="two input"):
        levgp.plot_fit(est, path=str(tmp_path / "a.png"), kind="2d")
    with pytest.raises(ValueError, match="needs groups"):
        X2 = np.column_stack([x[:, 0], x[::-1, 0]])
        levgp.plot_fit(LeveragedGPRegressor(kernel="se").fit(X2, x[:, 0]),
                       path=str(tmp_path / "a.png"), kind="trajectories")
    with pytest.raises(TypeError):
        levgp.plot_fit(object(), path=str(tmp_path / "a.png"))
    with pytest.raises(ValueError, match="fitted"):
        levgp.plot_fit(levgp.LeveragedGP(levgp.Kernel.se()), path=str(tmp_path / "a.png"))
    # A failure while writing leaves the old file as it was and no temporary behind.
    target = tmp_path / "old.png"
    target.write_bytes(b"old")
    from matplotlib.figure import Figure

    def broken(self, *args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(OSError, match="disk full"):
        levgp.plot_fit(est, path=str(target))
    assert target.read_bytes() == b"old"
    assert sorted(os.listdir(tmp_path)) == ["old.png"]
