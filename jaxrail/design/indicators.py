"""Quality indicators of an approximated Pareto front (minimisation), for comparing
optimisers and runs: hypervolume and the distance to a known front.

    hypervolume(res.pareto_objectives, reference=[1.1, 1.1])

Host-side NumPy (the fronts are small; nothing here is differentiated).
"""

from __future__ import annotations

import numpy as np

__all__ = ["hypervolume", "generational_distance"]


def _nondominated(F):
    keep = np.ones(len(F), bool)
    for i in range(len(F)):
        if keep[i]:
            dominated = np.all(F[i] <= F, axis=1) & np.any(F[i] < F, axis=1)
            keep &= ~dominated
    return F[keep]


def _hv(F, ref):
    """Hypervolume of points F (all strictly below ref) by slicing along the last objective
    (Zitzler's HSO): exact, O(n^(M−1) log n)."""
    if len(F) == 0:
        return 0.0
    M = F.shape[1]
    if M == 1:
        return float(ref[0] - F[:, 0].min())
    if M == 2:
        F = F[np.argsort(F[:, 0], kind="stable")]
        best = np.minimum.accumulate(F[:, 1])
        right = np.append(F[1:, 0], ref[0])
        return float(np.sum((right - F[:, 0]) * (ref[1] - best)))
    F = F[np.argsort(F[:, -1], kind="stable")]
    z = np.append(F[1:, -1], ref[-1])
    total = 0.0
    for k in range(len(F)):
        if z[k] > F[k, -1]:
            total += (z[k] - F[k, -1]) * _hv(_nondominated(F[:k + 1, :-1]), ref[:-1])
    return total


def hypervolume(F, reference) -> float:
    """Lebesgue measure of the region dominated by the points F (N, M) and bounded by the
    ``reference`` point (M,) — larger is better.  Points not strictly better than the
    reference in every objective, and non-finite rows, contribute nothing.  Exact: a sweep
    for M = 2, slicing along the last objective for M ≥ 3 (fine for fronts of a few
    hundred points at M = 3)."""
    F = np.asarray(F, dtype=float)
    ref = np.asarray(reference, dtype=float)
    if F.ndim != 2 or ref.shape != (F.shape[1],):
        raise ValueError(f"hypervolume: F must be (N, M) and reference (M,), got {F.shape} and {ref.shape}")
    if not np.all(np.isfinite(ref)):
        raise ValueError("hypervolume: the reference point must be finite")
    F = F[np.all(np.isfinite(F), axis=1) & np.all(F < ref, axis=1)]
    return _hv(_nondominated(F), ref)


def generational_distance(F, front) -> float:
    """Mean Euclidean distance from each point of F (N, M) to the nearest point of a
    reference front (K, M) (Van Veldhuizen 1999, with p = 1); 0 when F lies on it."""
    F, front = np.asarray(F, dtype=float), np.asarray(front, dtype=float)
    if F.ndim != 2 or front.ndim != 2 or F.shape[1] != front.shape[1]:
        raise ValueError(f"generational_distance: F (N, M) and front (K, M) must share M, got {F.shape} and "
                         f"{front.shape}")
    d = np.sqrt(((F[:, None, :] - front[None, :, :]) ** 2).sum(-1)).min(axis=1)
    return float(d.mean())
