"""Figures in the style of the papers (docs/references.md) for linear stability (matplotlib, imported lazily).

Axes use the library sign convention ζ = −Re λ/|λ| (positive = damped) unless
``re_lambda_sign=True`` ([EMU-wear] and [Li-yaw] print Re λ/|λ|).  Speeds on axes in km/h.
"""

from __future__ import annotations

import numpy as np

from jaxrail.stability.modes import HUNTING_KINDS

__all__ = ["plot_root_locus", "plot_damping_vs_speed"]


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(6, 4.5))
    return ax


def plot_root_locus(locus, ax=None, *, f_max: float | None = 15.0, kinds=None, highlight=HUNTING_KINDS,
                    thresholds=(0.0, 0.05), re_lambda_sign: bool = False, marker_size=(6.0, 60.0), label=None,
                    mark=None, mark_label="THMM (threatening hunting mode: least-damped hunting mode per speed)"):
    """ζ (x) against damped frequency f [Hz] (y), one marker per mode and path point, marker
    size growing with the path parameter ([EMU-wear] Fig. 11, [Loco-hunting] Fig. 9, [Li-yaw] Fig. 8).

    Hunting modes (``highlight``) are drawn in colour, the others in grey; dashed lines at
    the damping thresholds.  The legend says what the marker size means (the smallest and
    largest speed in km/h, or the path parameter) and what the dashed lines are.

    Args:
        f_max: upper frequency [Hz] of the modes drawn; None: 1.15 × the highest frequency
            of a highlighted mode (at least 15 Hz), so that every hunting mode is on the plot.
        mark: optional ``(damping_ratios, frequencies_hz)`` of modes to mark with black
            crosses (e.g. the ``thmm`` a table reports), always drawn, whatever ``f_max``.
        mark_label: legend text of ``mark``.

    Returns the axes."""
    ax = _axes(ax)
    if f_max is None:
        f_all, k_all = np.asarray(locus.frequency), np.asarray(locus.kind)
        f_h = f_all[np.isin(k_all, highlight) & np.asarray(locus.upper)]
        f_max = max(15.0, 1.15 * float(f_h.max())) if f_h.size else 15.0
    if mark is not None:
        zm, fm = (np.asarray(a, dtype=float) for a in mark)
        ok = np.isfinite(zm) & np.isfinite(fm)
        if ok.any():
            f_max = max(f_max, 1.05 * float(fm[ok].max()))
    z = np.asarray(locus.damping_ratio) * (-1.0 if re_lambda_sign else 1.0)
    f = np.asarray(locus.frequency)
    up = np.asarray(locus.upper) & (f > 0) & (f <= f_max)
    kind = np.asarray(locus.kind)
    p = np.asarray(locus.parameter)
    s = marker_size[0] + (marker_size[1] - marker_size[0]) * (p - p.min()) / max(np.ptp(p), 1e-30)
    S = np.broadcast_to(s[:, None], z.shape)
    keep = up if kinds is None else up & np.isin(kind, kinds)
    hl = keep & np.isin(kind, highlight)
    ax.scatter(z[keep & ~hl], f[keep & ~hl], s=S[keep & ~hl], marker="o", facecolors="none", edgecolors="0.6",
               linewidths=0.7)
    for kname, colour in zip(highlight, ("tab:green", "tab:red", "tab:blue")):
        mk = hl & (kind == kname)
        if mk.any():
            ax.scatter(z[mk], f[mk], s=S[mk], marker="o", facecolors="none", edgecolors=colour, linewidths=1.0,
                       label=kname if label is None else f"{label}: {kname}")
    if mark is not None and ok.any():
        ax.scatter(zm[ok] * (-1.0 if re_lambda_sign else 1.0), fm[ok], marker="x", color="k", s=25, linewidths=1.0,
                   label=mark_label)
    for i, t in enumerate(thresholds):
        ax.axvline(-t if re_lambda_sign else t, color="r", ls="--", lw=0.8,
                   label="damping thresholds ζ = " + ", ".join(f"{x:g}" for x in thresholds) if i == 0 else None)
    name = getattr(locus, "parameter_name", "speed")
    lo_hi = (p * 3.6 if name == "speed" else p)[[int(np.argmin(p)), int(np.argmax(p))]]
    unit = " km/h" if name == "speed" else ""
    for size, value in zip(marker_size, lo_hi):
        ax.scatter([], [], s=size, marker="o", facecolors="none", edgecolors="k", linewidths=0.7,
                   label=f"marker size: {name} {value:.4g}{unit}")
    ax.set_xlabel("damping ratio " + ("Re λ/|λ|" if re_lambda_sign else "ζ = −Re λ/|λ|"))
    ax.set_ylabel("damped frequency f [Hz]")
    ax.set_ylim(0.0, f_max)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return ax


def plot_damping_vs_speed(locus, ax=None, *, kinds=HUNTING_KINDS, f_max: float = 15.0, threshold=0.05, label=None):
    """ζ of each tracked locus (lines) against speed [km/h]; ``kinds`` selects loci by their
    most frequent label.  Returns the axes."""
    ax = _axes(ax)
    v = np.asarray(locus.speed) * 3.6
    z = np.asarray(locus.damping_ratio)
    f = np.asarray(locus.frequency)
    lk = locus.locus_kind()
    up = np.asarray(locus.upper).all(axis=0) & (f.max(axis=0) > 0) & (f.min(axis=0) <= f_max)
    for j in np.nonzero(up & np.isin(lk, kinds))[0]:
        ax.plot(v, z[:, j], lw=1.0, label=(f"{label}: " if label else "") + str(lk[j]))
    if threshold is not None:
        ax.axhline(threshold, color="r", ls="--", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("damping ratio ζ")
    ax.grid(True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), fontsize=7)
    return ax
