"""Track irregularities: four channels on a uniform s-grid, C2 spline interpolation, windowing.

An `Irregularity` holds samples of the four channels (order `CHANNELS`):

* ``alignment``   lateral position of the track centreline [m], + to the left;
* ``level``       vertical position of the centreline [m], + up;
* ``cross_level`` height of the left rail over the right rail [m] (the track
  converts it to a roll angle by dividing by the rail-centre distance);
* ``gauge``       gauge deviation from nominal [m], + wider.

Between the grid points each channel is a natural cubic spline
(`jaxrail._spline.CubicSpline`, uniform O(1) evaluation; C2).  The spline is
multiplied by a C2 window W(s): W = 1 on [window_start + taper,
window_end - taper], a quintic smoothstep over each taper, and exactly 0
(with zero derivatives) outside [window_start, window_end] — "an irregular
section of L metres, then smooth track".  Sampling synthetic irregularities
from PSDs lives in `jaxrail.track.synthesis`; PSD models in `jaxrail.track.spectra`.
"""

from __future__ import annotations

from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail._spline import CubicSpline, natural_second_derivatives
from jaxrail.track._checks import check, check_le, is_concrete
from jaxrail.track._ramp import smoothstep5

#: channel order of `Irregularity.values`
CHANNELS = ("alignment", "level", "cross_level", "gauge")


def _f(x) -> Array:
    return jnp.asarray(x, dtype=jnp.result_type(float, x))


def default_taper(length: ArrayLike) -> Array:
    """Default taper length [m]: min(10 m, length / 10)."""
    return jnp.minimum(10.0, 0.1 * _f(length))


class Irregularity(eqx.Module):
    """Four irregularity channels on a uniform grid, windowed to a section.

    Attributes:
        s: uniform grid [m], shape (n,), n >= 3.
        values: samples [m], shape (4, n), channel order `CHANNELS`.
        m: natural-spline second derivatives at the grid points [1/m], shape (4, n).
        window_start: start of the irregular section [m].
        window_end: end of the irregular section [m].
        taper: length of the C2 fade-in and fade-out inside the section [m].
    """

    s: Array
    values: Array
    m: Array
    window_start: Array
    window_end: Array
    taper: Array

    def __check_init__(self):
        if self.s.ndim != 1 or self.values.shape != (4, self.s.shape[0]) or self.s.shape[0] < 3:
            raise ValueError(f"Irregularity: s must be (n,) with n >= 3 and values (4, n), got "
                             f"{self.s.shape}, {self.values.shape}")
        check(self.values, "Irregularity.values")
        check(self.taper, "Irregularity.taper", positive=True)
        check_le(self.window_start, self.window_end, "Irregularity.window_start must be <= window_end")
        check_le(2.0 * jnp.asarray(self.taper), jnp.asarray(self.window_end) - jnp.asarray(self.window_start),
                 "Irregularity.taper must be <= (window_end - window_start) / 2")
        if is_concrete(self.s):
            s = np.asarray(self.s)
            h = np.diff(s)
            if not (np.all(np.isfinite(s)) and np.all(h > 0) and np.allclose(h, h[0], rtol=1e-6, atol=0)):
                raise ValueError("Irregularity.s must be a finite, strictly increasing uniform grid")
            tol = 1e-9 * max(1.0, float(np.max(np.abs(s))))
            if (is_concrete(self.window_start, self.window_end)
                    and (np.any(np.asarray(self.window_start) < s[0] - tol)
                         or np.any(np.asarray(self.window_end) > s[-1] + tol))):
                raise ValueError(f"Irregularity window [{self.window_start}, {self.window_end}] must lie "
                                 f"inside the grid [{s[0]}, {s[-1]}]")

    @classmethod
    def from_samples(cls, s: ArrayLike, values: ArrayLike, *, window: tuple | None = None,
                     taper: ArrayLike | None = None) -> "Irregularity":
        """Irregularity through samples ``values`` [m] (4, n) on the uniform grid ``s`` [m].

        ``window`` = (start, end) [m] defaults to the whole grid; ``taper`` [m]
        to `default_taper` of the window length.
        """
        values = _f(values)
        s = jnp.asarray(s, dtype=values.dtype)
        if s.ndim != 1 or values.shape != (4, s.shape[0]) or s.shape[0] < 3:
            raise ValueError(f"Irregularity.from_samples: s must be (n,), n >= 3, and values (4, n), got "
                             f"{s.shape}, {values.shape}")
        m = jax.vmap(natural_second_derivatives, in_axes=(None, 0))(s, values)
        a, b = (s[0], s[-1]) if window is None else (_f(window[0]), _f(window[1]))
        tp = default_taper(b - a) if taper is None else _f(taper)
        return cls(s, values, m, jnp.asarray(a, values.dtype), jnp.asarray(b, values.dtype),
                   jnp.asarray(tp, values.dtype))

    @property
    def ds(self) -> Array:
        """Grid spacing [m]."""
        return self.s[1] - self.s[0]

    def channel(self, name: str) -> Array:
        """Samples of one channel [m] (name in `CHANNELS`), unwindowed."""
        if name not in CHANNELS:
            raise ValueError(f"channel must be one of {CHANNELS}, got {name!r}")
        return self.values[CHANNELS.index(name)]

    def window_weight(self, s: ArrayLike) -> tuple[Array, Array]:
        """Window W(s) in [0, 1] and dW/ds [1/m] (C2, exactly 0 outside the section)."""
        s = _f(s)
        up, dup = smoothstep5((s - self.window_start) / self.taper)
        dn, ddn = smoothstep5((self.window_end - s) / self.taper)
        return up * dn, (dup * dn - up * ddn) / self.taper

    def __call__(self, s: ArrayLike) -> tuple[Array, Array]:
        """Windowed values [m] and d/ds [-] of the four channels at scalar s [m]: two (4,) arrays."""
        s = _f(s)
        sc = jnp.clip(s, self.s[0], self.s[-1])

        def one(y, m):
            val, d1, _ = CubicSpline(self.s, y, m, uniform=True).evaluate(sc)
            return val, d1

        val, d1 = jax.vmap(one)(self.values, self.m)
        w, dw = self.window_weight(s)
        return w * val, dw * val + w * d1

    def shifted(self, ds: ArrayLike) -> "Irregularity":
        """The same irregularity with its origin moved ``ds`` metres forward:
        ``irr.shifted(ds)(s) == irr(s + ds)`` (grid and window moved by -ds, samples unchanged;
        e.g. a run that starts where another one, at s = ds, ended)."""
        d = jnp.asarray(_f(ds), self.s.dtype)
        return Irregularity(self.s - d, self.values, self.m, self.window_start - d, self.window_end - d, self.taper)

    def scaled(self, factor: ArrayLike) -> "Irregularity":
        """All channels multiplied by ``factor`` (scalar, or (4,) per channel)."""
        f = jnp.reshape(_f(factor), (-1, 1))
        return Irregularity(self.s, self.values * f, self.m * f, self.window_start, self.window_end, self.taper)


def window(irregularity: Irregularity, start: ArrayLike, length: ArrayLike,
           taper: ArrayLike | None = None) -> Irregularity:
    """Restrict ``irregularity`` to the section [start, start + length] [m], smooth track elsewhere.

    The irregularity fades in and out over ``taper`` metres inside the section
    (C2 quintic smoothstep; default `default_taper` of ``length``) and is
    exactly zero outside.  The section must lie inside the sample grid.
    """
    check(length, "window.length", positive=True)
    start = jnp.asarray(_f(start), irregularity.s.dtype)
    end = start + jnp.asarray(_f(length), irregularity.s.dtype)
    tp = default_taper(end - start) if taper is None else _f(taper)
    return Irregularity(irregularity.s, irregularity.values, irregularity.m, start, end,
                        jnp.asarray(tp, irregularity.s.dtype))


# ----------------------------------------------------------------------------- measured data
def load_irregularity_csv(path: str | Path, *, ds: float | None = None, window: tuple | None = None,
                          taper: float | None = None, delimiter: str = ",") -> Irregularity:
    """Measured irregularities from a CSV file with columns s [m], alignment, level, cross level, gauge [mm].

    A first line that is not numeric is taken as a header.  Signs must follow
    jaxrail's conventions (alignment + left, level + up, cross level + left
    rail higher, gauge + wider).  Non-uniform or unsorted ``s`` is sorted and
    resampled linearly onto a uniform grid of spacing ``ds`` [m] (default: the
    median spacing of the file).  Values are converted to metres.
    """
    path = Path(path)
    with path.open() as fh:
        first = fh.readline()
    try:
        [float(x) for x in first.strip().split(delimiter)]
        skip = 0
    except ValueError:
        skip = 1
    data = np.loadtxt(path, delimiter=delimiter, skiprows=skip, ndmin=2)
    if data.shape[1] != 5:
        raise ValueError(f"{path}: expected 5 columns (s, alignment, level, cross level, gauge), got {data.shape[1]}")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{path}: non-finite values")
    order = np.argsort(data[:, 0], kind="stable")
    data = data[order]
    s = data[:, 0]
    if np.any(np.diff(s) <= 0):
        raise ValueError(f"{path}: column s has repeated distances")
    h = np.diff(s)
    step = float(np.median(h)) if ds is None else float(ds)
    if not step > 0:
        raise ValueError(f"load_irregularity_csv: ds must be > 0, got {step}")
    if np.allclose(h, step, rtol=1e-6, atol=0):
        grid, vals = s, data[:, 1:].T
    else:
        n = int(np.floor((s[-1] - s[0]) / step + 1e-9)) + 1
        grid = s[0] + step * np.arange(n)
        vals = np.stack([np.interp(grid, s, data[:, k]) for k in range(1, 5)])
    return Irregularity.from_samples(grid, 1e-3 * vals, window=window, taper=taper)


def save_irregularity_csv(irregularity: Irregularity, path: str | Path) -> None:
    """Write the (unwindowed) grid samples as CSV: s [m], alignment, level, cross level, gauge [mm]."""
    s = np.asarray(irregularity.s)
    vals = 1e3 * np.asarray(irregularity.values)
    table = np.column_stack([s, vals.T])
    np.savetxt(path, table, delimiter=",", header="s_m,alignment_mm,level_mm,cross_level_mm,gauge_mm",
               comments="", fmt="%.10g")
