"""The track scenarios of the studies jaxrail reproduces, as presets (the papers are listed
in docs/references.md).

- `r5000_curve`: the R5000 m curving check of [EMU-wear];
- `r300_curve`: the R300 m curve of [Li-yaw] (Table 3);
- `OPERATING_SCENARIOS`, `operating_scenario`, `operating_scenarios`: the operational
  scenarios OS1–OS5 of [Bogie-GSA] (Table 2), keyed by the paper's own names;
- `decreasing_speed_profile`, `decreasing_speed_irregularity`, `ride_irregularity`: the
  decreasing-speed runs and ride excitation of [Loco-hunting];
- `aar5_irregularity`: the AAR class 5 excitation of [EMU-wear]'s constant-speed method.

Each preset returns a `Scenario` (track + speed profile) or an
`Irregularity`.  Where a paper does not state a number that a track needs
(transition and body lengths, curve direction, spectrum level), the preset
chooses one and says so in its docstring; every such choice is a keyword
argument.
"""

from __future__ import annotations

import equinox as eqx

from jaxrail.track.irregularity import Irregularity
from jaxrail.track.layout import Track, curve, straight
from jaxrail.track.speed import ConstantSpeed, LinearSpeed
from jaxrail.track.synthesis import irregularity

#: [Bogie-GSA], Table 2: name -> (radius [m] or None for tangent, speed [km/h], cant [mm])
OPERATING_SCENARIOS = {
    "OS1": (300.0, 88.0, 150.0),
    "OS2": (600.0, 125.0, 150.0),
    "OS3": (1000.0, 161.0, 150.0),
    "OS4": (3200.0, 263.0, 100.0),
    "OS5": (None, 300.0, 0.0),
}


class Scenario(eqx.Module):
    """A track with the speed profile it is run at.

    Attributes:
        track: `Track`.
        speed: `ConstantSpeed` or `LinearSpeed`.
        name: short name (static).
        description: where the numbers come from (static).
    """

    track: Track
    speed: ConstantSpeed | LinearSpeed
    name: str = eqx.field(static=True)
    description: str = eqx.field(static=True, default="")


def r5000_curve(speed_kmh: float = 350.0, *, irregularity: Irregularity | None = None,
                length: float = 1000.0, transition: float = 600.0, start: float = 300.0,
                direction: str = "left") -> Scenario:
    """[EMU-wear]'s curving check: R = 5000 m with 110 mm cant deficiency (GB/T 5599 indices).

    The paper states only the radius and the cant deficiency.  The cant is set so
    that the deficiency is 110 mm at ``speed_kmh`` (default 350 km/h, the paper's
    highest evaluation speed): h = 1.5 v^2 / (g R) - 0.110 = 179.1 mm at
    350 km/h.  Transition 600 m, body 1000 m, tangent 300 m and a left curve are
    jaxrail's choices.
    """
    v = speed_kmh / 3.6
    tr = curve(5000.0, speed=v, cant_deficiency=0.110, length=length, transition=transition,
               direction=direction, start=start, irregularity=irregularity)
    return Scenario(tr, ConstantSpeed(v), "R5000",
                    f"[EMU-wear]: R5000 m, 110 mm cant deficiency at {speed_kmh:g} km/h")


def r300_curve(*, irregularity: Irregularity | None = None, length: float = 300.0, transition: float = 100.0,
               start: float = 100.0, direction: str = "left") -> Scenario:
    """[Li-yaw] Table 3, curved track: R = 300 m, 125 mm superelevation, 70 km/h (rail cant 1/40).

    Cant deficiency 67.7 mm, a_q = 0.443 m/s^2.  Transition 100 m, body 300 m,
    tangent 100 m and a left curve are jaxrail's choices (not in the paper).
    """
    tr = curve(300.0, 0.125, length=length, transition=transition, direction=direction, start=start,
               irregularity=irregularity)
    return Scenario(tr, ConstantSpeed(70.0 / 3.6), "R300", "[Li-yaw] Table 3: R300 m, 125 mm, 70 km/h")


def operating_scenario(name: str, *, irregularity: Irregularity | None = None,
                       duration: float = 60.0) -> Scenario:
    """One of [Bogie-GSA]'s operational scenarios OS1-OS5 (Table 2).

    Right-hand curves (the paper's vehicle runs "on a right hand curved track"
    on OS1-OS4) entered after a 300 m tangent and a 200 m clothoid
    transition; the body is long enough for ``duration`` seconds (60 s in the
    paper) at the scenario speed.  OS5 is tangent track at 300 km/h.  The
    scenarios run at a_q of about 1.0 m/s^2 (the paper: a_y,lim = 0.98 m/s^2).
    """
    if name not in OPERATING_SCENARIOS:
        raise ValueError(f"operating_scenario: name must be one of {tuple(OPERATING_SCENARIOS)}, got {name!r}")
    radius, v_kmh, cant_mm = OPERATING_SCENARIOS[name]
    v = v_kmh / 3.6
    if radius is None:
        tr = straight(irregularity)
    else:
        body = max(v * duration - 500.0, 100.0)
        tr = curve(radius, cant_mm / 1000.0, length=body, transition=200.0, direction="right", start=300.0,
                   irregularity=irregularity)
    return Scenario(tr, ConstantSpeed(v), name, f"[Bogie-GSA] Table 2 {name}")


def operating_scenarios(*, irregularity: Irregularity | None = None) -> dict[str, Scenario]:
    """All of [Bogie-GSA]'s scenarios OS1-OS5 (see `operating_scenario`)."""
    return {k: operating_scenario(k, irregularity=irregularity) for k in OPERATING_SCENARIOS}


#: DYTSI's R1600 m curve (``inputBifurcation-Cooperrider-1600m.xml``): radius [m], cant angle
#: Phi_se [rad] (0.110 m over 1.5 m) and the duration of its linear transition [s].
DYTSI_CURVE = (1600.0, 0.073399221302151, 20.0)


def dytsi_straight(speed: float, *, irregularity: Irregularity | None = None) -> Scenario:
    """DYTSI's straight-track case (``inputBifurcation-Cooperrider-straight.xml``: R = 1e99,
    Phi_se = 0) at ``speed`` [m/s] (the peer sweeps 20-160 m/s)."""
    return Scenario(straight(irregularity), ConstantSpeed(speed), "dytsi-straight",
                    "DYTSI inputBifurcation-Cooperrider-straight.xml: straight track")


def dytsi_curve(speed: float, *, body_time: float = 15.0, start: float = 0.0, direction: str = "right",
                irregularity: Irregularity | None = None) -> Scenario:
    """DYTSI's R1600 m curve with 0.0734 rad cant (110 mm over 1.5 m) at ``speed`` [m/s].

    DYTSI ramps 1/R and the cant angle linearly in time over 20 s from the start of the run
    (``TransientRadius``, ``TransientPhi_se``; MODEL.md §2.5); at constant speed that is a
    clothoid with a linear cant ramp of length 20 s x speed, here from ``start`` [m], with
    the corners rounded as `curve` rounds them.  The body lasts ``body_time`` [s] (the
    input's TSpan, jaxrail's reading).  Direction: DYTSI's centrifugal force points to +y
    (its y is jaxrail's, to the left) and its gravity component to -y, so the centre of the
    curve lies on the right: ``direction="right"``.
    """
    radius, phi, t_transition = DYTSI_CURVE
    tr = curve(radius, cant_angle=phi, length=speed * body_time, transition=speed * t_transition,
               direction=direction, start=start, irregularity=irregularity)
    return Scenario(tr, ConstantSpeed(speed), "dytsi-R1600",
                    "DYTSI inputBifurcation-Cooperrider-1600m.xml: R1600 m, 0.0734 rad, 20 s transition")


def decreasing_speed_profile(v_min_kmh: float = 100.0, *, smoothing: float = 0.5) -> LinearSpeed:
    """[Loco-hunting] §5.1: 700 km/h, deceleration 5.56 m/s^2, floored smoothly at ``v_min_kmh`` (jaxrail's choice)."""
    return LinearSpeed(700.0 / 3.6, -5.56, v_min_kmh / 3.6, smoothing=smoothing)


def decreasing_speed_irregularity(seed, *, level: str = "low", start: float = 0.0) -> Irregularity:
    """[Loco-hunting] §5.1 excitation: 2 s at 700 km/h (388.9 m), wavelengths 40-100 m, 30 harmonics.

    The spectrum is ERRI B176 (the paper's spectrum for its line); the level
    (``'low'``) is jaxrail's choice.
    """
    return irregularity(f"erri-b176-{level}", 2.0 * 700.0 / 3.6, seed, wavelengths=(40.0, 100.0),
                        n_harmonics=30, ds=0.5, start=start)


def ride_irregularity(seed, length: float = 2000.0, *, level: str = "low") -> Irregularity:
    """[Loco-hunting] ride runs: ERRI B176, wavelengths 1-139 m, 300 harmonics (level ``'low'``: jaxrail's choice)."""
    return irregularity(f"erri-b176-{level}", length, seed, wavelengths=(1.0, 139.0), n_harmonics=300, ds=0.125)


def aar5_irregularity(seed, *, start: float = 0.0) -> Irregularity:
    """[EMU-wear] constant-speed method: 200 m of AAR class 5 (= FRA class 5 here), then smooth track.

    The FFT harmonic set needs lambda_max <= 200 m, so the band is 1.524-200 m
    (the FRA default band is 1.524-304.8 m).
    """
    return irregularity("aar-5", 200.0, seed, wavelengths=(1.524, 200.0), start=start)
