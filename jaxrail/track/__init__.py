"""Track geometry for time-domain runs: layout, irregularities, speed profiles.

Layering inside the package (imports point downward only)::

    scenarios.py (seed presets)      -> layout.py, speed.py, synthesis.py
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
from jaxrail.track.speed import ConstantSpeed, LinearSpeed
from jaxrail.track.state import TrackState

__all__ = [
    "TrackState", "Track", "straight", "curve",
    "cant_to_angle", "angle_to_cant", "equilibrium_cant", "cant_deficiency", "quasi_static_acceleration",
    "track_plane_acceleration", "equilibrium_speed", "GRAVITY", "RAIL_DISTANCE",
    "Irregularity", "CHANNELS", "window", "load_irregularity_csv", "save_irregularity_csv",
    "ConstantSpeed", "LinearSpeed",
]
