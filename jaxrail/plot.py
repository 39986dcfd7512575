"""Matplotlib figures for jaxrail results (user edge; SI inside, mm/km·h⁻¹ on axes).

Every function takes an optional ``ax`` and returns it, so figures compose.
Linear stability (`plot_root_locus`, `plot_damping_vs_speed`): ζ = −Re λ/|λ| (positive =
damped) unless ``re_lambda_sign=True`` ([EMU-wear] and [Li-yaw] print Re λ/|λ|); speeds in km/h.
matplotlib is imported lazily (the numerical library does not need it).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from jaxrail.stability.modes import HUNTING_KINDS


def _axes(ax=None, figsize=(6, 4)):
    import matplotlib

    if ax is None:
        matplotlib.use(matplotlib.get_backend() if matplotlib.get_backend() else "Agg")
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=figsize)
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
    ax = _axes(ax, figsize=(6, 4.5))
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
    ax = _axes(ax, figsize=(6, 4.5))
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
