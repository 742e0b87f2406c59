"""Leveraged Gaussian processes: robust regression and learning from demonstration.

The compiled extension (levgp._levgp) is the library's own API: Kernel, Options, LeveragedGP,
MarginalLikelihood, the data files and the experiments. Two pure-Python faces sit on it:

- levgp.sklearn: LeveragedGPRegressor and LeveragedGPOutlierDetector, scikit-learn estimators.
- levgp.plot_fit: a picture of a fit (matplotlib), also behind `levgp fit --plot`.

Neither scikit-learn nor matplotlib is imported by `import levgp`; each is imported by the face
that needs it.
"""
from ._levgp import *  # noqa: F401,F403  (the extension is the package's API)
from ._levgp import __doc__ as _extension_doc, __version__  # noqa: F401

__doc__ = __doc__ + "\n" + _extension_doc


def plot_fit(model, X=None, y=None, path=None, **kwargs):
    """Draws a fit to a PNG file; see levgp.plotting.plot_fit (imports matplotlib on first use)."""
    from .plotting import plot_fit as _plot_fit

    return _plot_fit(model, X, y, path, **kwargs)
