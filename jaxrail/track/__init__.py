"""Track geometry for time-domain runs: layout, irregularities, speed profiles.

Layering inside the package (imports point downward only)::

    scenarios.py (papers' presets)   -> layout.py, speed.py, synthesis.py
    layout.py (Track, straight, curve) -> irregularity.py, state.py
    synthesis.py (irregularity)      -> spectra.py, irregularity.py
    irregularity.py (Irregularity, window, CSV) -> jaxrail._spline
    speed.py (ConstantSpeed, LinearSpeed)

Conventions: docs/track.md and docs/conventions.md.
"""

from jaxrail.track.irregularity import (CHANNELS, Irregularity, load_irregularity_csv, save_irregularity_csv,
                                        window)
from jaxrail.track.layout import (GRAVITY, RAIL_DISTANCE, Track, angle_to_cant, cant_deficiency, cant_to_angle,
                                  curve, equilibrium_cant, equilibrium_speed, quasi_static_acceleration, straight,
                                  track_plane_acceleration)
from jaxrail.track.scenarios import (DYTSI_CURVE, OPERATING_SCENARIOS, Scenario, aar5_irregularity, decreasing_speed_irregularity,
                                     dytsi_curve, dytsi_straight,
                                     decreasing_speed_profile, operating_scenario, operating_scenarios, r300_curve,
                                     r5000_curve, ride_irregularity)
from jaxrail.track.spectra import ERRIB176, FRA, Chinese, German, Spectrum, spectra_names, spectrum
from jaxrail.track.speed import ConstantSpeed, LinearSpeed
from jaxrail.track.state import TrackState
from jaxrail.track.synthesis import irregularities, irregularity, sample

__all__ = [
    "TrackState", "Track", "straight", "curve",
    "cant_to_angle", "angle_to_cant", "equilibrium_cant", "cant_deficiency", "quasi_static_acceleration",
    "track_plane_acceleration", "equilibrium_speed", "GRAVITY", "RAIL_DISTANCE",
    "Irregularity", "CHANNELS", "window", "load_irregularity_csv", "save_irregularity_csv",
    "irregularity", "irregularities", "sample",
    "Spectrum", "German", "ERRIB176", "FRA", "Chinese", "spectrum", "spectra_names",
    "ConstantSpeed", "LinearSpeed",
    "Scenario", "OPERATING_SCENARIOS", "r5000_curve", "r300_curve", "operating_scenario", "operating_scenarios",
    "decreasing_speed_profile", "decreasing_speed_irregularity", "ride_irregularity",
    "aar5_irregularity",
    "DYTSI_CURVE", "dytsi_straight", "dytsi_curve",
]
