"""The Giguère-Dudek time-dependent cost and the optimisers' objectives (pure numpy/scipy).

    cost = sum_c  [ sum_t (p(c|x_{t+1}) - p(c|x_t))^2 ]  /  var_t(p(c|x_t))^2

The sum over t only pairs consecutive samples of the same group (``pair_mask``); the variance
(population, ddof = 0) runs over all samples. ``cost_and_grad`` gives the gradient with
respect to the posteriors; ``linear_objective`` and ``knn_objective`` chain it through the
two classifiers of ``TimeDependentClustering``; ``flip_polish`` is the discrete local search
on kNN labels.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.spatial import cKDTree

_VAR_EPS = 1e-12  # keeps the cost finite (if huge) for a class with no spread at all


def pair_mask(n: int, groups: ArrayLike | None) -> NDArray[np.bool_]:
    """Which consecutive pairs (t, t+1) lie in the same group, shape (n - 1,)."""
    if groups is None:
        return np.ones(max(n - 1, 0), dtype=bool)
    g = np.asarray(groups)
    if g.shape != (n,):
        raise ValueError(f"groups must have shape ({n},) (one entry per sample), got {g.shape}")
    mask: NDArray[np.bool_] = g[1:] == g[:-1]
    return mask


def cost_and_grad(
    P: NDArray[np.float64], mask: NDArray[np.bool_], *, reg: float = 0.0
) -> tuple[float, NDArray[np.float64]]:
    """The Giguère-Dudek cost of posteriors and its gradient with respect to them.

    Parameters
    ----------
    P : ndarray, shape (n, C)
        Posteriors p(c | x_t) in time order.
    mask : ndarray of bool, shape (n - 1,)
        True where samples t and t+1 are in the same group (see ``pair_mask``).
    reg : float
        Added to each class's sum of squared differences (0 gives the cost exactly). The
        optimisers use 1/n: in exact arithmetic a class squeezed towards constant posteriors
        costs ever more (S and var both shrink, S / var^2 grows), but in floating point a
        saturated dead class has S = var = 0 and would cost nothing; with ``reg`` it costs
        about reg / 1e-24 instead, while a live class's cost moves by only reg / var^2.

    Returns
    -------
    cost : float
    grad : ndarray, shape (n, C)
        d cost / d P.
    """
    n = P.shape[0]
    D = (P[1:] - P[:-1]) * mask[:, None]
    S = np.einsum("tc,tc->c", D, D) + reg
    mu = P.mean(axis=0)
    R = P - mu
    V = np.einsum("tc,tc->c", R, R) / n + _VAR_EPS
    cost = float(np.sum(S / V**2))
    G = np.zeros_like(P)
    Gs = 2.0 * D / V**2
    G[1:] += Gs
    G[:-1] -= Gs
    G += R * (-4.0 * S / (n * V**3))
    return cost, G


def time_dependent_cost(P: ArrayLike, groups: ArrayLike | None = None) -> float:
    """The cost of posteriors P, shape (n, C), in time order (see module docstring)."""
    arr = np.asarray(P, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"P must have shape (n, C), got {arr.shape}")
    return cost_and_grad(arr, pair_mask(arr.shape[0], groups))[0]


def softmax(Z: NDArray[np.float64]) -> NDArray[np.float64]:
    E = np.exp(Z - Z.max(axis=1, keepdims=True))
    out: NDArray[np.float64] = E / E.sum(axis=1, keepdims=True)
    return out


def softmax_back(P: NDArray[np.float64], G: NDArray[np.float64]) -> NDArray[np.float64]:
    """Gradient w.r.t. the logits from the gradient w.r.t. P = softmax(logits)."""
    out: NDArray[np.float64] = P * (G - np.sum(G * P, axis=1, keepdims=True))
    return out


def linear_objective(
    theta: NDArray[np.float64], X: NDArray[np.float64], mask: NDArray[np.bool_],
    n_classes: int, steepness: float,
) -> tuple[float, NDArray[np.float64]]:
    """Cost and gradient of the fixed-steepness softmax separator.

    ``theta`` = [V (d x C) row-major, b (C)]; W = steepness * Vc / ||Vc||_F with Vc = V centred
    across classes (the softmax ignores a shift common to all classes).
    """
    return linear_objective_t(theta, np.ascontiguousarray(X.T), mask.astype(np.float64),
                              n_classes, steepness)


def linear_objective_t(
    theta: NDArray[np.float64], Xt: NDArray[np.float64], maskf: NDArray[np.float64],
    n_classes: int, steepness: float,
) -> tuple[float, NDArray[np.float64]]:
    """``linear_objective`` on prepared data: ``Xt`` = X.T (d, n) C-contiguous, ``maskf`` the
    pair mask as floats (n - 1,). What the optimiser calls thousands of times.

    The same formula as ``cost_and_grad`` chained through the softmax, laid out class-major
    (C, n): every reduction over the C classes is then an element-wise operation across C
    contiguous rows and every one over time a contiguous row sum, where the (n, C) layout
    reduced along a short strided axis (about 2.5x the time per call on 13 500 cycles).
    """
    d, n = Xt.shape
    C = n_classes
    V = theta[: d * C].reshape(d, C)
    b = theta[d * C:]
    Vc = V - V.mean(axis=1, keepdims=True)
    norm = float(np.sqrt(np.sum(Vc * Vc))) + 1e-300
    W = steepness * Vc / norm
    Z = W.T @ Xt
    Z += b[:, None]
    Z -= Z.max(axis=0)
    P = np.exp(Z, out=Z)
    P /= P.sum(axis=0)
    # cost_and_grad, class-major.
    D = P[:, 1:] - P[:, :-1]
    D *= maskf
    S = np.einsum("ct,ct->c", D, D) + 1.0 / n
    R = P - P.mean(axis=1, keepdims=True)
    Vr = np.einsum("ct,ct->c", R, R) / n + _VAR_EPS
    cost = float(np.sum(S / Vr**2))
    G = R * (-4.0 * S / (n * Vr**3))[:, None]
    D *= (2.0 / Vr**2)[:, None]
    G[:, 1:] += D
    G[:, :-1] -= D
    # softmax_back, class-major.
    G -= np.einsum("ct,ct->t", G, P)
    G *= P
    GW = Xt @ G.T
    Vhat = Vc / norm
    GVc = (steepness / norm) * (GW - np.sum(GW * Vhat) * Vhat)
    GV = GVc - GVc.mean(axis=1, keepdims=True)
    return cost, np.concatenate([GV.ravel(), G.sum(axis=1)])


def knn_graph(X: NDArray[np.float64], k: int) -> sparse.csr_matrix:
    """Row-stochastic (n, n) matrix: row t averages the labels of the k training samples
    nearest to x_t, x_t itself included.

    Including the sample itself makes the training posterior exactly what ``predict_proba``
    returns for that point later (its nearest training sample is itself). Leaving it out
    lets the cost prefer scrambled labels whose *neighbour* fractions are smooth; on
    overlapping blobs it cost 3-5 points of accuracy.
    """
    n = X.shape[0]
    _, idx = cKDTree(X).query(X, k=k)
    cols = np.asarray(idx).reshape(n, k)
    return sparse.csr_matrix(
        (np.full(n * k, 1.0 / k), (np.repeat(np.arange(n), k), cols.ravel())), shape=(n, n))


def knn_objective(
    u: NDArray[np.float64], A: sparse.csr_matrix, At: sparse.csr_matrix,
    mask: NDArray[np.bool_], n_classes: int,
) -> tuple[float, NDArray[np.float64]]:
    """Cost and gradient of soft training labels L = softmax(U), posteriors P = A L."""
    U = u.reshape(-1, n_classes)
    L = softmax(U)
    P = A @ L
    cost, GP = cost_and_grad(P, mask, reg=1.0 / L.shape[0])
    return cost, softmax_back(L, At @ GP).ravel()


def flip_polish(
    labels: NDArray[np.int64], A: sparse.csr_matrix, mask: NDArray[np.bool_],
    n_classes: int, max_passes: int,
) -> NDArray[np.int64]:
    """Greedy single-label flips that lower the cost of hard labels, until none does.

    A flip of sample i only changes the posteriors of the samples that have i among their
    neighbours, and only in two classes, so its cost change is computed from the few pairs
    around them and running per-class sums (plain floats: far cheaper than numpy calls on
    three-element slices). The sums are recomputed exactly at the start of every pass.
    """
    y = labels.astype(np.int64).copy()
    n = y.shape[0]
    C = n_classes
    reg = 1.0 / n  # as in the soft objective: emptying a class must not look free
    At = A.T.tocsr()
    rev = [At.indices[At.indptr[i]:At.indptr[i + 1]].tolist() for i in range(n)]
    wts = [At.data[At.indptr[i]:At.indptr[i + 1]].tolist() for i in range(n)]
    m = mask.tolist()
    pairs_of = [sorted({t for r in rev[i] for t in (r - 1, r) if 0 <= t < n - 1 and m[t]})
                for i in range(n)]
    for _ in range(max_passes):
        Pa = A @ np.eye(C)[y]
        D = (Pa[1:] - Pa[:-1]) * mask[:, None]
        S = np.einsum("tc,tc->c", D, D).tolist()
        s1 = Pa.sum(axis=0).tolist()
        s2 = np.einsum("tc,tc->c", Pa, Pa).tolist()
        P = Pa.tolist()

        def term(c: int, Sc: float, s1c: float, s2c: float) -> float:
            v = s2c / n - (s1c / n) ** 2 + _VAR_EPS
            return (Sc + reg) / (v * v)

        changed = 0
        for i in range(n):
            rows, w, pairs = rev[i], wts[i], pairs_of[i]
            if not rows:
                continue
            a = int(y[i])
            best_gain, best = 0.0, None
            for c in range(C):
                if c == a:
                    continue
                old_a = sum((P[t + 1][a] - P[t][a]) ** 2 for t in pairs)
                old_c = sum((P[t + 1][c] - P[t][c]) ** 2 for t in pairs)
                d1a = d2a = d1c = d2c = 0.0
                for r, wr in zip(rows, w, strict=True):
                    d1a -= wr
                    d2a += wr * wr - 2.0 * wr * P[r][a]
                    d1c += wr
                    d2c += wr * wr + 2.0 * wr * P[r][c]
                    P[r][a] -= wr
                    P[r][c] += wr
                new_a = sum((P[t + 1][a] - P[t][a]) ** 2 for t in pairs)
                new_c = sum((P[t + 1][c] - P[t][c]) ** 2 for t in pairs)
                for r, wr in zip(rows, w, strict=True):
                    P[r][a] += wr
                    P[r][c] -= wr
                na = (S[a] - old_a + new_a, s1[a] + d1a, s2[a] + d2a)
                nc = (S[c] - old_c + new_c, s1[c] + d1c, s2[c] + d2c)
                gain = (term(a, S[a], s1[a], s2[a]) + term(c, S[c], s1[c], s2[c])
                        - term(a, *na) - term(c, *nc))
                if gain > best_gain + 1e-12:
                    best_gain, best = gain, (c, na, nc)
            if best is not None:
                c, na, nc = best
                for r, wr in zip(rows, w, strict=True):
                    P[r][a] -= wr
                    P[r][c] += wr
                S[a], s1[a], s2[a] = na
                S[c], s1[c], s2[c] = nc
                y[i] = c
                changed += 1
        if changed == 0:
            break
    return y
