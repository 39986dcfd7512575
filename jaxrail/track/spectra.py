"""Track-irregularity PSD models (REFERENCES.md §7), in one convention.

Every model here returns **one-sided** power spectral densities in
**m^2/(rad/m)** as functions of the spatial angular frequency Omega = 2 pi / lambda
[rad/m], so that the variance of a channel is the integral of S(Omega) over
Omega from 0 to infinity (restricted to a wavelength band in practice).  The
sources give the German, ERRI and FRA formulas without stating the
sidedness; jaxrail reads them as one-sided, the usual reading in
railway-dynamics practice (harmonic amplitudes sqrt(2 S dOmega)), and the
Chinese TB/T 3352 spectrum is one-sided in its own definition (its variance is
the integral over f > 0).  Each class' docstring gives the native form and the
conversion.

Channels (`jaxrail.track.CHANNELS`), all in metres:

* ``alignment``   lateral centreline position;
* ``level``       vertical centreline position ("vertical profile");
* ``cross_level`` height difference of the two rails (left minus right);
* ``gauge``       gauge deviation.

The channels are independent (no cross-spectra are modelled).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail.track.irregularity import CHANNELS

_GERMAN_OMEGA_C, _GERMAN_OMEGA_R, _GERMAN_OMEGA_S, _GERMAN_B = 0.8246, 0.0206, 0.4380, 0.75
#: (A_a, A_v, A_g) [m rad], REFERENCES.md §7.1
_GERMAN_A = {"low": (2.119e-7, 4.032e-7, 0.532e-7), "high": (6.125e-7, 1.080e-6, 1.032e-7)}
_FRA_OMEGA_C, _FRA_K = 0.8245, 0.25
#: class: (A_v, A_a [cm^2 rad/m], Omega_s [rad/m]), REFERENCES.md §7.3
_FRA = {1: (1.2107, 3.3634, 0.6046), 2: (1.0181, 1.2107, 0.9308), 3: (0.6816, 0.4128, 0.8520),
        4: (0.5376, 0.3027, 1.1312), 5: (0.2095, 0.0762, 0.8209), 6: (0.0339, 0.0339, 0.4380)}
#: channel: (breakpoints f [1/m], A per segment, n per segment), REFERENCES.md §7.4; S(f) = A / f^n [mm^2/(1/m)]
_CHINESE = {
    "level": ((0.0187, 0.0474, 0.1533), (1.0544e-5, 3.5588e-3, 1.9784e-2, 3.9488e-4),
              (3.3891, 1.9271, 1.3643, 3.4516)),
    "alignment": ((0.0450, 0.1234), (3.9513e-3, 1.1047e-2, 7.5633e-4), (1.8670, 1.5354, 2.8171)),
    "cross_level": ((0.0258, 0.1163), (3.6148e-3, 4.3685e-2, 4.5867e-3), (1.7278, 1.0461, 2.0939)),
    "gauge": ((0.1090, 0.2938), (5.4978e-2, 5.0701e-3, 1.8778e-4), (0.8282, 1.9037, 4.5948)),
}


def _check_channel(channel: str) -> None:
    if channel not in CHANNELS:
        raise ValueError(f"channel must be one of {CHANNELS}, got {channel!r}")


class Spectrum(eqx.Module):
    """Base class: ``psd(channel, omega)`` one-sided [m^2/(rad/m)], omega [rad/m].

    Attributes:
        name: registry name (static).
        wavelengths: default synthesis band (lambda_min, lambda_max) [m] (static).
    """

    name: str = eqx.field(static=True)
    wavelengths: tuple = eqx.field(static=True)

    def psd(self, channel: str, omega: ArrayLike) -> Array:
        """One-sided PSD of ``channel`` at omega [rad/m], in m^2/(rad/m)."""
        _check_channel(channel)
        return self._psd(channel, jnp.asarray(omega, dtype=jnp.result_type(float, omega)))

    @abc.abstractmethod
    def _psd(self, channel: str, omega: Array) -> Array:
        """The model's PSD formula (each spectrum family implements it)."""

    def psd_f(self, channel: str, f: ArrayLike) -> Array:
        """The same PSD per cycles: S_f(f) = 2 pi S(2 pi f) in m^2/(1/m), f [1/m] (one-sided)."""
        f = jnp.asarray(f, dtype=jnp.result_type(float, f))
        return 2.0 * jnp.pi * self.psd(channel, 2.0 * jnp.pi * f)

    def variance(self, channel: str, wavelengths: tuple | None = None, n: int = 20001) -> Array:
        """Variance [m^2] in the band (lambda_min, lambda_max) [m]: trapezoid rule on a log grid in Omega.

        Relative accuracy ~1e-7 for these smooth spectra (n points).
        """
        lo, hi = self.wavelengths if wavelengths is None else wavelengths
        x = jnp.linspace(jnp.log(2 * jnp.pi / hi), jnp.log(2 * jnp.pi / lo), n)
        om = jnp.exp(x)
        return jnp.trapezoid(self.psd(channel, om) * om, x)

    def std(self, channel: str, wavelengths: tuple | None = None) -> Array:
        """Standard deviation [m] in the band (see `variance`)."""
        return jnp.sqrt(self.variance(channel, wavelengths))


class German(Spectrum):
    """German high-speed spectra, low or high interference (REFERENCES.md §7.1, three sources).

    Native form, one-sided, S in m^2/(rad/m), Omega in rad/m, A in m rad::

        level:       A_v Wc^2 / ((W^2 + Wr^2)(W^2 + Wc^2))
        alignment:   A_a Wc^2 / ((W^2 + Wr^2)(W^2 + Wc^2))
        cross level: (A_v / b^2) Wc^2 W^2 / ((W^2 + Wr^2)(W^2 + Wc^2)(W^2 + Ws^2))   [rad^2/(rad/m)]
        gauge:       A_g Wc^2 W^2 / ((W^2 + Wr^2)(W^2 + Wc^2)(W^2 + Ws^2))
        Wc = 0.8246, Wr = 0.0206, Ws = 0.4380 rad/m, b = 0.75 m

    The cross-level formula is the spectrum of the cross-level *angle*
    (height difference / 2b); jaxrail returns the height difference, i.e. it
    multiplies by (2b)^2 = 2.25 m^2.  Default band 1-80 m.

    Attributes:
        level_name: ``'low'`` or ``'high'`` (static).
    """

    level_name: str = eqx.field(static=True)

    def __init__(self, level: str = "low"):
        if level not in _GERMAN_A:
            raise ValueError(f"German: level must be 'low' or 'high', got {level!r}")
        self.level_name = level
        self.name = f"german-{level}"
        self.wavelengths = (1.0, 80.0)

    def _psd(self, channel, om):
        a_a, a_v, a_g = _GERMAN_A[self.level_name]
        return _german_form(channel, om, a_a, a_v, a_g)


def _german_form(channel, om, a_a, a_v, a_g):
    wc, wr, ws, b = _GERMAN_OMEGA_C, _GERMAN_OMEGA_R, _GERMAN_OMEGA_S, _GERMAN_B
    o2 = om * om
    base = wc**2 / ((o2 + wr**2) * (o2 + wc**2))
    if channel == "level":
        return a_v * base
    if channel == "alignment":
        return a_a * base
    shaped = base * o2 / (o2 + ws**2)
    if channel == "cross_level":
        return (2.0 * b) ** 2 * (a_v / b**2) * shaped
    return a_g * shaped


class ERRIB176(Spectrum):
    """ERRI B176 (ORE B176) spectrum, low or high level (REFERENCES.md §7.2; attribution unverified).

    Native form S(W) = A Wc^2 / ((W^2 + Wr^2)(W^2 + Wc^2)) [m^2/(rad/m)], one-sided,
    Wc = 0.8246, Wr = 0.0206 rad/m, A = 4.032e-7 (low) or 1.080e-6 (high) m rad,
    used for both ``level`` and ``alignment``.  B176 gives no cross-level or
    gauge spectrum; jaxrail uses the German forms (§7.1) with A_v = A for the
    cross level and the German A_g of the same level for the gauge.  A
    default, not a test oracle.  Default band 1-80 m.
    """

    level_name: str = eqx.field(static=True)

    def __init__(self, level: str = "low"):
        if level not in _GERMAN_A:
            raise ValueError(f"ERRIB176: level must be 'low' or 'high', got {level!r}")
        self.level_name = level
        self.name = f"erri-b176-{level}"
        self.wavelengths = (1.0, 80.0)

    def _psd(self, channel, om):
        a = {"low": 4.032e-7, "high": 1.080e-6}[self.level_name]
        return _german_form(channel, om, a, a, _GERMAN_A[self.level_name][2])


class FRA(Spectrum):
    """US FRA track classes 1-6 (REFERENCES.md §7.3).

    Native form, one-sided, S in cm^2/(rad/m), A in cm^2 rad/m, k = 0.25,
    Wc = 0.8245 rad/m::

        level:                 k A_v Wc^2 / (W^2 (W^2 + Wc^2))
        alignment:             k A_a Wc^2 / (W^2 (W^2 + Wc^2))
        cross level and gauge: 4 k A_v Wc^2 / ((W^2 + Wc^2)(W^2 + Ws^2))

    converted to m^2/(rad/m) (x 1e-4).  A_v and Wc are sourced; A_a, Ws and
    the cross-level/gauge form are unverified defaults.  Default band
    1.524-304.8 m (TTB-2D).  AAR class 5 is taken as FRA class 5 (unverified).

    Attributes:
        track_class: 1 (worst) ... 6 (best) (static).
    """

    track_class: int = eqx.field(static=True)

    def __init__(self, track_class: int = 5):
        if track_class not in _FRA:
            raise ValueError(f"FRA: track_class must be 1..6, got {track_class!r}")
        self.track_class = int(track_class)
        self.name = f"fra-{track_class}"
        self.wavelengths = (1.524, 304.8)

    def _psd(self, channel, om):
        a_v, a_a, ws = _FRA[self.track_class]
        wc, k = _FRA_OMEGA_C, _FRA_K
        o2 = om * om
        if channel in ("level", "alignment"):
            a = a_v if channel == "level" else a_a
            return 1e-4 * k * a * wc**2 / (o2 * (o2 + wc**2))
        return 1e-4 * 4.0 * k * a_v * wc**2 / ((o2 + wc**2) * (o2 + ws**2))


class Chinese(Spectrum):
    """Chinese high-speed ballastless track, TB/T 3352-2014 (REFERENCES.md §7.4, three sources).

    Native form S(f) = A / f^n, piecewise in f [1/m] (cycles per metre), S in
    mm^2/(1/m), one-sided (variance = integral over f > 0); valid for
    0.005-0.5 1/m (wavelengths 2-200 m, the default band).  Converted with
    S(W) = 1e-6 S_f(W / 2 pi) / (2 pi) [m^2/(rad/m)].  The first and last
    segments extend beyond the validity range.
    """

    def __init__(self):
        self.name = "chinese"
        self.wavelengths = (2.0, 200.0)

    def psd_f_native(self, channel: str, f: ArrayLike) -> Array:
        """Native S_f(f) [mm^2/(1/m)], f [1/m]."""
        _check_channel(channel)
        brk, a, n = _CHINESE[channel]
        f = jnp.asarray(f, dtype=jnp.result_type(float, f))
        idx = jnp.searchsorted(jnp.asarray(brk, f.dtype), f, side="right")
        return jnp.asarray(a, f.dtype)[idx] / f ** jnp.asarray(n, f.dtype)[idx]

    def _psd(self, channel, om):
        return 1e-6 * self.psd_f_native(channel, om / (2.0 * jnp.pi)) / (2.0 * jnp.pi)

    def variance_closed_form(self, channel: str, wavelengths: tuple | None = None) -> float:
        """Variance [m^2] in the band: sum over segments of A (f_hi^(1-n) - f_lo^(1-n)) / (1 - n) (x 1e-6)."""
        _check_channel(channel)
        lo, hi = self.wavelengths if wavelengths is None else wavelengths
        f_lo, f_hi = 1.0 / hi, 1.0 / lo
        brk, a, n = _CHINESE[channel]
        edges = [-np.inf, *brk, np.inf]
        total = 0.0
        for i in range(len(a)):
            l, h = max(f_lo, edges[i]), min(f_hi, edges[i + 1])
            if h > l:
                total += a[i] * (h ** (1 - n[i]) - l ** (1 - n[i])) / (1 - n[i])
        return 1e-6 * total


def spectra_names() -> tuple[str, ...]:
    """Registry names accepted by `spectrum`."""
    return ("german-low", "german-high", "erri-b176-low", "erri-b176-high",
            *(f"fra-{k}" for k in range(1, 7)), "aar-5", "chinese")


def spectrum(name: str | Spectrum) -> Spectrum:
    """A PSD model by name (see `spectra_names`); a `Spectrum` passes through."""
    if isinstance(name, Spectrum):
        return name
    key = str(name).lower().replace("_", "-")
    if key in ("german-low", "german-high"):
        return German(key.split("-")[1])
    if key in ("erri-b176-low", "erri-b176-high"):
        return ERRIB176(key.split("-")[-1])
    if key.startswith("fra-") and key[4:].isdigit():
        return FRA(int(key[4:]))
    if key == "aar-5":
        return FRA(5)
    if key in ("chinese", "tbt3352", "tb/t3352", "chinese-ballastless"):
        return Chinese()
    raise ValueError(f"unknown spectrum {name!r}; known: {spectra_names()}")
