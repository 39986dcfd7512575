"""`TrackState`: the track geometry a vehicle sees at one distance s.

Sign conventions (docs/conventions.md): x forward, y to the **left**, z **up**;
roll about +x, positive when the **left** rail is higher.  All SI units.
"""

from __future__ import annotations

import equinox as eqx
from jaxtyping import Array


class TrackState(eqx.Module):
    """Values at distance s along the track, SI units.

    The layout (curvature, cant) and the irregularities (alignment, level,
    cross level, gauge) are superposed as follows:

    Attributes:
        alignment: lateral position of the track centreline [m], + to the left;
            irregularity only (the curve geometry is carried by ``curvature``).
        alignment_ds: d(alignment)/ds [-].
        level: vertical position of the centreline [m], + up (irregularity).
        level_ds: d(level)/ds [-].
        roll: roll angle of the track plane about +x [rad], + when the LEFT rail
            is higher: cant of the layout (negative in a left curve, whose outer
            rail is the right one) + cross-level irregularity / rail-centre distance.
        roll_ds: d(roll)/ds [rad/m].
        gauge: gauge deviation from nominal [m], + wider; each rail moves outward
            by gauge/2.
        gauge_ds: d(gauge)/ds [-].
        curvature: curvature of the layout [1/m], + for a curve to the LEFT
            (centre of curvature on the +y side); 0 on straight track.
        curvature_ds: d(curvature)/ds [1/m^2].
    """

    alignment: Array
    alignment_ds: Array
    level: Array
    level_ds: Array
    roll: Array
    roll_ds: Array
    gauge: Array
    gauge_ds: Array
    curvature: Array
    curvature_ds: Array
