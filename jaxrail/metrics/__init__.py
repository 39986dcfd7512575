"""Ride, running-safety, stability-criterion, wear and energy indices as JAX functions.

Every function takes plain, unbatched arrays (a signal and its sample
interval ``dt`` [s] or distance step) and is ``jit``- and ``vmap``-safe;
sample intervals, window lengths and filter orders are static Python numbers.
Criteria with a limit return small ``equinox.Module`` results (``value``,
``limit``, ``passed``).  Smooth variants sit beside the exact ones where an
optimiser needs gradients (`hollow_wear_index_smooth`, ``eps`` widths).
See ``docs/metrics.md`` for equations, sources and what is unverified.

Layering inside the package (imports point downward only)::

    evaluate.py (evaluate, default_spec) -> comfort.py, safety.py
    comfort.py, safety.py, wear.py -> filters.py
    energy.py (stand-alone)
    filters.py -> jax, numpy (and jaxrail._smooth via wear.py)

This package depends only on jax, numpy, equinox and jaxrail's base modules.
"""

from jaxrail.metrics.comfort import (NMV_SCALE, SPERLING_F_RANGE, SPERLING_GRADES, comfort_norm, continuous_comfort,
                                     nmv, sperling, sperling_correction, sperling_weighting)
from jaxrail.metrics.energy import (contact_power, damper_power, delr, delr_from_speeds, dissipated_energy,
                                    mean_power)
from jaxrail.metrics.evaluate import (Index, carbody_signal, default_spec, evaluate, frame_signal, rename_signals,
                                      wheel_signal, wheelset_signal, worst_of)
from jaxrail.metrics.filters import (WEIGHTINGS, apply_weighting, butter_filter, butter_sos, fft_filter, frames,
                                     percentile, sliding_mean, sliding_rms, sos_response, sosfilt, sosfilt_zi,
                                     sosfiltfilt, to_distance, to_time, weighting, weighting_sos, window_samples)
from jaxrail.metrics.safety import (GBT5599_LIMIT, Assessment, PeakStability, a_high, derailment_coefficient,
                                    en14363_acceleration_limit, en14363_force_limit, en14363_stability,
                                    gbt5599_stability, half_wave_peaks, six_peak_criterion, track_shift_force,
                                    wheel_unloading, wheelset_lateral_force)
from jaxrail.metrics.wear import (HWI_WINDOW, HWI_Y_RANGE, HWIResult, energy_wear_index, frictional_power,
                                  hollow_wear_index, hollow_wear_index_smooth, wear_number)

__all__ = [
    # filters
    "butter_sos", "sosfilt", "sosfiltfilt", "sosfilt_zi", "sos_response", "butter_filter", "fft_filter",
    "weighting", "weighting_sos", "apply_weighting", "WEIGHTINGS",
    "window_samples", "frames", "sliding_mean", "sliding_rms", "percentile", "to_distance", "to_time",
    # comfort
    "sperling", "sperling_correction", "sperling_weighting", "continuous_comfort", "nmv", "comfort_norm",
    "SPERLING_F_RANGE", "SPERLING_GRADES", "NMV_SCALE",
    # safety
    "Assessment", "PeakStability", "gbt5599_stability", "six_peak_criterion", "half_wave_peaks", "a_high",
    "en14363_stability", "en14363_force_limit", "en14363_acceleration_limit", "track_shift_force",
    "derailment_coefficient", "wheel_unloading", "wheelset_lateral_force", "GBT5599_LIMIT",
    # wear
    "wear_number", "frictional_power", "energy_wear_index", "hollow_wear_index", "hollow_wear_index_smooth",
    "HWIResult", "HWI_WINDOW", "HWI_Y_RANGE",
    # energy
    "delr", "delr_from_speeds", "damper_power", "contact_power", "mean_power", "dissipated_energy",
    # evaluate
    "evaluate", "default_spec", "Index", "rename_signals", "worst_of",
    "carbody_signal", "frame_signal", "wheelset_signal", "wheel_signal",
]
