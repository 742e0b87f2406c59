#!/usr/bin/python3
"""Study for the sparse path's accuracy (docs/sparse_accuracy.md): the predictive mean of sparse,
low-rank and full-scale models against the exact SE GP, all with the TRUE hyperparameters so that
only the approximation differs. Field: an SE sample (random Fourier features) with length scale L,
noise sd 0.05, N uniform points on the unit square; RMSE against the field on a 20 x 20 grid.

Usage: /usr/bin/python3 scripts/study_full_scale.py SEED N L     (numpy and scipy from Debian)
A prototype in numpy/scipy (scipy's LU stands for CHOLMOD): accuracy only, the times are not
levgp's.
"""
import numpy as np, time, sys
import scipy.sparse as sp, scipy.sparse.linalg as spl
from scipy.spatial import cKDTree
rng = np.random.default_rng(int(sys.argv[1]) if len(sys.argv) > 1 else 1)
n = int(sys.argv[2]) if len(sys.argv) > 2 else 5000
l = float(sys.argv[3]) if len(sys.argv) > 3 else 0.1; w2, g2 = 0.05**2, 1.0
F = 2000; W = rng.normal(0, 1/l, (F, 2)); B = rng.uniform(0, 2*np.pi, F)
f = lambda X: np.sqrt(2.0*g2/F) * np.cos(X @ W.T + B).sum(1)
X = rng.uniform(0, 1, (n, 2)); y = f(X) + np.sqrt(w2) * rng.normal(size=n)
G = np.stack(np.meshgrid(np.linspace(0,1,20), np.linspace(0,1,20)), -1).reshape(-1, 2); truth = f(G)
def se(A, Bm): return g2 * np.exp(-0.5 * ((A[:, None] - Bm[None])**2).sum(-1) / l**2)
def wendland(r):  # Wendland phi_{3,1} in 2-D: (1-r)^4 (4r+1)
    return np.where(r < 1, (1 - r)**4 * (4*r + 1), 0.0)
res = {}
t = time.time()
if n <= 6000:
    K = se(X, X) + w2*np.eye(n); a = np.linalg.solve(K, y); res["exact SE"] = (np.sqrt(np.mean((se(G, X) @ a - truth)**2)), time.time()-t)
tree = cKDTree(X)
def sparse_taper(radius, base):  # base(d2) kernel on pairs within radius times Wendland taper
    pairs = tree.query_pairs(radius, output_type='ndarray'); i, j = pairs[:, 0], pairs[:, 1]
    d = np.sqrt(((X[i] - X[j])**2).sum(1)); v = base(d) * wendland(d / radius)
    M = sp.coo_matrix((np.r_[v, v], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsc()
    return M, pairs.shape[0] * 2 / n
# 1. Wendland alone (as today), true g2, w2; radius
for radius in (0.1, 0.2):
    t = time.time()
    Kw, nb = sparse_taper(radius, lambda d: g2 * np.ones_like(d)); Kw = Kw + sp.eye(n) * (g2 + w2)
    a = spl.splu(Kw.tocsc()).solve(y)
    dG = np.sqrt(((G[:, None] - X[None])**2).sum(-1)); kg = g2 * wendland(dG / radius)
    res[f"Wendland r={radius} ({nb:.0f} nb)"] = (np.sqrt(np.mean((kg @ a - truth)**2)), time.time()-t)
# 2. Tapered SE alone: SE * Wendland taper
for radius in (0.1, 0.2):
    t = time.time()
    Kt, nb = sparse_taper(radius, lambda d: g2 * np.exp(-0.5 * d**2 / l**2)); Kt = Kt + sp.eye(n) * (g2 + w2)
    a = spl.splu(Kt.tocsc()).solve(y)
    dG = np.sqrt(((G[:, None] - X[None])**2).sum(-1)); kg = se(G, X) * wendland(dG / radius)
    res[f"tapered SE r={radius} ({nb:.0f} nb)"] = (np.sqrt(np.mean((kg @ a - truth)**2)), time.time()-t)
# 3. Full-scale approximation (Sang & Huang 2012): K ~ Q + (K - Q) o T + w2 I, Q = K_nm K_mm^-1 K_mn
for m in (100, 200, 400):
    for radius in (0.05, 0.1):
        t = time.time()
        idx = rng.choice(n, m, replace=False); Z = X[idx]  # inducing points: a random subset
        Kmm = se(Z, Z) + 1e-8 * np.eye(m); Knm = se(X, Z)
        Lm = np.linalg.cholesky(Kmm); U = np.linalg.solve(Lm, Knm.T).T   # Q = U U^T
        pairs = tree.query_pairs(radius, output_type='ndarray'); i, j = pairs[:, 0], pairs[:, 1]
        d = np.sqrt(((X[i] - X[j])**2).sum(1))
        resid = g2 * np.exp(-0.5 * d**2 / l**2) - (U[i] * U[j]).sum(1)
        v = resid * wendland(d / radius)
        diag = g2 - (U**2).sum(1) + w2   # residual variance on the diagonal (taper 1) plus noise
        S = sp.coo_matrix((np.r_[v, v, diag], (np.r_[i, j, np.arange(n)], np.r_[j, i, np.arange(n)])), shape=(n, n)).tocsc()
        lu = spl.splu(S)   # stands for CHOLMOD
        # Woodbury: (S + U U^T)^-1 y = S^-1 y - S^-1 U (I + U^T S^-1 U)^-1 U^T S^-1 y
        Siy = lu.solve(y); SiU = lu.solve(U); C = np.eye(m) + U.T @ SiU
        a = Siy - SiU @ np.linalg.solve(C, U.T @ Siy)
        # test cross covariance: Q_*n + (K_*n - Q_*n) o T
        Ug = np.linalg.solve(Lm, se(Z, G)).T   # G x m
        dG = np.sqrt(((G[:, None] - X[None])**2).sum(-1)); Kg = se(G, X)
        kg = Ug @ U.T + (Kg - Ug @ U.T) * wendland(dG / radius)
        nb = pairs.shape[0] * 2 / n
        res[f"FSA m={m} r={radius} ({nb:.0f} nb)"] = (np.sqrt(np.mean((kg @ a - truth)**2)), time.time()-t)
# 4. Low rank alone (subset of regressors / DTC with m inducing)
for m in (200, 400):
    t = time.time(); idx = rng.choice(n, m, replace=False); Z = X[idx]
    Kmm = se(Z, Z) + 1e-8*np.eye(m); Kmn = se(Z, X)
    A = Kmm * w2 + Kmn @ Kmn.T; mu = se(G, Z) @ np.linalg.solve(A, Kmn @ y)
    res[f"low rank only m={m}"] = (np.sqrt(np.mean((mu - truth)**2)), time.time()-t)
for k, (r, s) in res.items(): print(f"{k:32s} RMSE {r:.4f}  {s:6.1f} s")
