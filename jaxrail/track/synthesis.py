"""Synthetic irregularities from a PSD: random-phase harmonic sums over a wavelength band.

Each channel c is synthesised independently as

    x_c(s) = sum_k A_k cos(Omega_k (s - start) + theta_k),   A_k = sqrt(2 S_c(Omega_k) dOmega),

with phases theta_k ~ U(0, 2 pi) drawn from a `jax.random` key (one sub-key
per channel, always in the order of `CHANNELS`, so choosing fewer channels
never changes the others), and Omega_k restricted to
[2 pi / lambda_max, 2 pi / lambda_min].  S_c is the one-sided PSD of
`jaxrail.track.spectra` [m^2/(rad/m)], so E[x^2] = sum_k S_c(Omega_k) dOmega ~
integral of S_c over the band.

Two ways of choosing the harmonics:

* ``n_harmonics=None`` (default): all harmonics of the sample length,
  Omega_k = 2 pi k / (n ds), evaluated with one inverse real FFT per channel
  (O(n log n)); a bin that straddles a band edge gets the in-band part of
  its width.  Over the whole grid the sample variance equals
  sum_k A_k^2 / 2 = sum_k S(Omega_k) w_k exactly (orthogonality), and the periodogram is the target
  PSD at every in-band bin.
* ``n_harmonics=N``: N harmonics at the midpoints of N equal bins of
  Omega in the band (as in [Loco-hunting]: 40-100 m, 30 harmonics), summed directly.

Everything is pure JAX: `sample` and `irregularity` are jit-able and
`vmap`-able over seeds (int seeds or key arrays); shapes depend only on the
static arguments (length, ds, band, n_harmonics, channels).
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail.track._checks import check
from jaxrail._spline import natural_second_derivatives
from jaxrail.track.irregularity import CHANNELS, Irregularity, default_taper
from jaxrail.track.spectra import Spectrum, spectrum as _spectrum


def _key(seed) -> Array:
    """A PRNG key from an int seed (concrete or traced), a typed key or a raw uint32 (2,) key."""
    if isinstance(seed, int):
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        return jax.random.PRNGKey(seed)
    seed = jnp.asarray(seed) if not hasattr(seed, "dtype") else seed
    if jnp.issubdtype(seed.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(seed)
    if seed.dtype == jnp.uint32 and seed.shape == (2,):
        return seed
    if jnp.issubdtype(seed.dtype, jnp.integer) and seed.shape == ():
        return jax.random.PRNGKey(seed)
    raise TypeError(f"seed must be an int, an integer scalar array or a PRNG key, got {seed.dtype} {seed.shape}")


def _settings(sp: Spectrum, length, wavelengths, ds, channels, n_harmonics):
    for c in channels:
        if c not in CHANNELS:
            raise ValueError(f"irregularity: channels must be a subset of {CHANNELS}, got {c!r}")
    lo, hi = sp.wavelengths if wavelengths is None else (float(wavelengths[0]), float(wavelengths[1]))
    if not (0 < lo < hi):
        raise ValueError(f"irregularity: wavelengths must satisfy 0 < min < max, got {(lo, hi)}")
    length = float(length)
    if not (math.isfinite(length) and length > 0):
        raise ValueError(f"irregularity: length must be > 0 m, got {length}")
    ds = lo / 8.0 if ds is None else float(ds)
    if not ds > 0:
        raise ValueError(f"irregularity: ds must be > 0 m, got {ds}")
    if lo < 2.0 * ds:
        raise ValueError(f"irregularity: wavelengths[0] = {lo} m must be >= 2 ds = {2 * ds} m (Nyquist)")
    if n_harmonics is None and hi > length:
        raise ValueError(f"irregularity: wavelengths[1] = {hi} m must be <= length = {length} m "
                         "(or give n_harmonics)")
    if n_harmonics is not None and int(n_harmonics) < 1:
        raise ValueError(f"irregularity: n_harmonics must be >= 1, got {n_harmonics}")
    n = int(round(length / ds)) + 1
    return lo, hi, ds, n


def sample(spectrum: str | Spectrum, length: float, seed, *, wavelengths: tuple | None = None,
           ds: float | None = None, channels: tuple = CHANNELS, n_harmonics: int | None = None,
           start: ArrayLike = 0.0, dtype=None) -> tuple[Array, Array]:
    """Grid s [m] (n,) and synthetic samples [m] (4, n) of the four channels (unselected ones are 0).

    Args:
        spectrum: a `Spectrum` or its registry name (e.g. ``'german-low'``).
        length: length of the sample [m]; the grid is start + ds * arange(n),
            n = round(length / ds) + 1.
        seed: int, integer scalar array (traced under vmap) or PRNG key.
        wavelengths: band (lambda_min, lambda_max) [m]; default the spectrum's.
        ds: grid spacing [m]; default lambda_min / 8.
        channels: channels to synthesise.
        n_harmonics: None for the FFT harmonic set, or the number of harmonics.
        start: distance of the first grid point [m].
        dtype: floating dtype (default: JAX's default float).
    """
    sp = _spectrum(spectrum)
    lo, hi, ds, n = _settings(sp, length, wavelengths, ds, channels, n_harmonics)
    dtype = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)
    nh = None if n_harmonics is None else int(n_harmonics)
    return _sample_jit(_key(seed), jnp.asarray(start, dtype), sp, lo, hi, ds, n, tuple(channels), nh, dtype)


@partial(jax.jit, static_argnums=(2, 3, 4, 5, 6, 7, 8, 9))
def _sample_jit(key, start, sp, lo, hi, ds, n, channels, n_harmonics, dtype):
    keys = jax.random.split(key, len(CHANNELS))
    om_lo, om_hi = 2.0 * np.pi / hi, 2.0 * np.pi / lo
    rel = ds * jnp.arange(n, dtype=dtype)
    out = []
    for c, key in zip(CHANNELS, keys):
        if c not in channels:
            out.append(jnp.zeros((n,), dtype))
            continue
        if n_harmonics is None:
            kk = np.arange(n // 2 + 1)
            om = 2.0 * np.pi * kk / (n * ds)
            d_om = 2.0 * np.pi / (n * ds)
            # bin widths clipped to the band (the edge bins count partly): sum_k S_k w_k ~ band integral
            width = np.clip(np.minimum(om + 0.5 * d_om, om_hi) - np.maximum(om - 0.5 * d_om, om_lo), 0.0, d_om)
            band = (width > 1e-12 * d_om) & (kk > 0) & (2 * kk != n)
            width = np.where(band, width, 0.0)
            om_j = jnp.asarray(np.where(band, om, 1.0), dtype)
            amp = jnp.where(jnp.asarray(band), jnp.sqrt(2.0 * sp.psd(c, om_j).astype(dtype) * jnp.asarray(width, dtype)),
                            0.0)
            theta = jax.random.uniform(key, (kk.size,), jnp.float32, 0.0, 2.0 * np.pi).astype(dtype)
            spec = 0.5 * n * amp * jnp.exp(1j * theta)
            out.append(jnp.fft.irfft(spec, n).astype(dtype))
        else:
            d_om = (om_hi - om_lo) / n_harmonics
            om = jnp.asarray(om_lo + (np.arange(n_harmonics) + 0.5) * d_om, dtype)
            amp = jnp.sqrt(2.0 * sp.psd(c, om).astype(dtype) * d_om)
            theta = jax.random.uniform(key, (n_harmonics,), jnp.float32, 0.0, 2.0 * np.pi).astype(dtype)
            out.append(_harmonic_sum(rel, om, amp, theta))
    return start + rel, jnp.stack(out)


def _harmonic_sum(s, om, amp, theta, block: int = 2048):
    """sum_k amp_k cos(om_k s + theta_k) for all s, in blocks of s (bounded memory)."""
    n = s.shape[0]
    nb = -(-n // block)
    sp = jnp.pad(s, (0, nb * block - n)).reshape(nb, block)
    vals = jax.lax.map(lambda sb: jnp.cos(sb[:, None] * om[None, :] + theta[None, :]) @ amp, sp)
    return vals.reshape(-1)[:n]


def irregularity(spectrum: str | Spectrum, length: float, seed, *, wavelengths: tuple | None = None,
                 ds: float | None = None, channels: tuple = CHANNELS, n_harmonics: int | None = None,
                 start: ArrayLike = 0.0, taper: ArrayLike | None = None, scale: ArrayLike = 1.0,
                 dtype=None) -> Irregularity:
    """Synthetic `Irregularity` of ``length`` metres from ``spectrum`` (see `sample` for the arguments).

    The irregular section is [start, start + length]; it fades in and out over
    ``taper`` metres (default min(10 m, length / 10)) and the track is smooth
    outside it.  ``scale`` multiplies every channel (scalar or (4,)).  Pass the
    result to `jaxrail.track.straight` or `jaxrail.track.curve`.

    vmap over seeds: ``jax.vmap(lambda k: irregularity('german-low', 500.0, k))(jnp.arange(8))``.
    """
    check(scale, "irregularity.scale")
    s, vals = sample(spectrum, length, seed, wavelengths=wavelengths, ds=ds, channels=channels,
                     n_harmonics=n_harmonics, start=start, dtype=dtype)
    vals = vals * jnp.reshape(jnp.asarray(scale, vals.dtype), (-1, 1))
    m = _second_derivatives(s, vals)
    tp = default_taper(s[-1] - s[0]) if taper is None else jnp.asarray(taper, vals.dtype)
    return Irregularity(s, vals, m, s[0], s[-1], jnp.asarray(tp, vals.dtype))


@jax.jit
def _second_derivatives(s, vals):
    return jax.vmap(natural_second_derivatives, in_axes=(None, 0))(s, vals)


def irregularities(spectrum: str | Spectrum, length: float, seeds: ArrayLike, **kwargs) -> Irregularity:
    """A batch of irregularities (leading axis = seeds): `irregularity` vmapped over ``seeds``."""
    seeds = jnp.asarray(seeds)
    return jax.vmap(lambda k: irregularity(spectrum, length, k, **kwargs))(seeds)
