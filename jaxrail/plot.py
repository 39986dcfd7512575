"""Matplotlib figures for jaxrail results (user edge; SI inside, mm/km·h⁻¹ on axes).

Every function takes an optional ``ax`` and returns it, so figures compose.
matplotlib is imported lazily (the numerical library does not need it).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


def _axes(ax=None):
    import matplotlib

    if ax is None:
        matplotlib.use(matplotlib.get_backend() if matplotlib.get_backend() else "Agg")
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(6, 4))
    return ax


def plot_delta_r(tables: Sequence, labels: Sequence[str] | None = None, ax=None, mark_jumps: bool = True):
    """Rolling-radius difference Δr(y) = r_left − r_right [mm] against the lateral shift y [mm]."""
    ax = _axes(ax)
    tables = list(tables) if isinstance(tables, (list, tuple)) else [tables]
    for i, t in enumerate(tables):
        y, dr = np.asarray(t.y) * 1e3, np.asarray(t.delta_r) * 1e3
        line, = ax.plot(y, dr, label=(labels[i] if labels else t.name))
        if mark_jumps:
            j = np.asarray(t.jump_left) | np.asarray(t.jump_right)
            ax.plot(y[j], dr[j], "x", color=line.get_color(), ms=5)
    ax.set_xlabel("lateral wheelset shift y [mm] (left +)")
    ax.set_ylabel("Δr = r_left − r_right [mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def plot_conicity_function(amplitudes, conicities, labels: Sequence[str] | None = None, ax=None):
    """Equivalent conicity λ(A) against the amplitude A [mm]; ``conicities`` shape (k,) or (m, k)."""
    ax = _axes(ax)
    a = np.asarray(amplitudes) * 1e3
    lam = np.atleast_2d(np.asarray(conicities))
    for i, row in enumerate(lam):
        ax.plot(a, row, label=labels[i] if labels else None)
    ax.set_xlabel("amplitude ŷ [mm]")
    ax.set_ylabel("equivalent conicity tan γe")
    ax.grid(True, alpha=0.3)
    if labels:
        ax.legend(fontsize=8)
    return ax


def plot_profiles(profiles, ax=None, labels: Sequence[str] | None = None):
    """Wheel/rail profiles in their local coordinates [mm] (z up)."""
    ax = _axes(ax)
    for i, p in enumerate(profiles if isinstance(profiles, (list, tuple)) else [profiles]):
        y, z = p.to_mm()
        ax.plot(y, z, label=labels[i] if labels else p.name)
    ax.set_xlabel("y [mm] (field side +)")
    ax.set_ylabel("z [mm] (up)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def plot_bifurcation(branches, labels: Sequence[str] | None = None, ax=None, speed_kmh: bool = True,
                     amplitude_scale: float = 1e3, amplitude_unit: str = "mm", mark_folds: bool = True,
                     hopf_speeds: Sequence[float] | None = None):
    """Bifurcation diagram in the papers' style: amplitude of the monitored state (e.g. the
    leading wheelset's lateral displacement, half peak-to-peak) against speed; stable cycles
    solid, unstable cycles dashed, the equilibrium (amplitude 0) solid where stable and
    dashed where unstable (from the Hopf speed up), folds marked with a triangle.

    Args:
        branches: one `jaxrail.stability.nonlinear.Branch` (kind ``"cycle"``) or a list.
        labels: legend label per branch.
        speed_kmh: speed axis in km/h (else m/s).
        amplitude_scale, amplitude_unit: amplitude axis factor and unit (default mm).
        hopf_speeds: Hopf speed [m/s] per branch, to draw the equilibrium line's stability
            change (default: the first branch point's speed).
    """
    ax = _axes(ax)
    branches = list(branches) if isinstance(branches, (list, tuple)) else [branches]
    f = 3.6 if speed_kmh else 1.0
    for i, br in enumerate(branches):
        n = int(br.count)
        v = np.asarray(br.parameter)[:n] * f
        a = np.asarray(br.amplitude)[:n] * amplitude_scale
        st = np.asarray(br.stable)[:n]
        color = f"C{i}"
        label = labels[i] if labels else None
        # split into runs of equal stability (each run joined to the next point for continuity)
        start = 0
        first = True
        for k in range(1, n + 1):
            if k == n or st[k] != st[start]:
                seg = slice(start, min(k + 1, n))
                ax.plot(v[seg], a[seg], "-" if st[start] else "--", color=color, lw=1.6,
                        label=label if first else None)
                first = False
                start = k
        vh = (hopf_speeds[i] * f) if hopf_speeds is not None else (v[0] if n else np.nan)
        if n:
            vmin, vmax = min(v.min(), vh) * 0.9, max(v.max(), vh) * 1.05
            ax.plot([vmin, vh], [0, 0], "-", color=color, lw=1.0)
            ax.plot([vh, vmax], [0, 0], "--", color=color, lw=1.0)
            ax.plot([vh], [0], "o", color=color, ms=5, mfc="white")
        if mark_folds:
            fv = np.asarray(br.folds)
            fa = np.asarray(br.fold_amplitudes)
            ok = np.isfinite(fv)
            ax.plot(fv[ok] * f, fa[ok] * amplitude_scale, "v", color=color, ms=7,
                    label="fold of cycles" if (i == 0 and ok.any()) else None)
    ax.set_xlabel("speed [km/h]" if speed_kmh else "speed [m/s]")
    name = branches[0].amplitude_state if branches else ""
    ax.set_ylabel(f"{name} amplitude (half peak-to-peak) [{amplitude_unit}]")
    ax.plot([], [], "k-", lw=1.2, label="stable")
    ax.plot([], [], "k--", lw=1.2, label="unstable")
    ax.plot([], [], "ko", mfc="white", ms=5, label="Hopf point")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax
