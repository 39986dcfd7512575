"""Vehicle presets, each documented with its sources.

Values marked *filled* are documented typical engineering values where the source gives
none; everything is SI.  Every preset returns a `VehicleParams`; build a model with
``VehicleModel(params, contact)``, e.g. with `default_contact(params)` (S1002 wheels on
UIC60 rails at 1:40, gauge 1435 mm, the papers' standard pairing).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from jaxrail.vehicle.params import (BogieFrame, BumpStop, Carbody, Damper, PrimarySuspension, SecondarySuspension,
                                    VehicleParams, Wheelset, YawDamper)

__all__ = ["high_speed_car", "manchester_vehicle1", "coco_locomotive", "bobo_locomotive", "default_contact"]


def high_speed_car(*, yaw_layout: str = "OI", yaw_angle_deg: float = 0.0) -> VehicleParams:
    """CRH380A-like high-speed trailer car, REFERENCES.md §8.1 (a MATLAB implementation,
    ``Par_Vehicle_CRH380A``; a plausible CRH380A-class set, not manufacturer data).

    Sourced: masses and inertias, r0 = 0.43 m, semi-wheelbase 1.25 m, semi bogie distance
    8.75 m, primary (per axlebox) kx/ky/kz = 14.68/6.47/1.176 MN/m and its bilinear vertical
    damper 13 -> 6.5 kN s/m at 0.01 m/s, secondary (per side) kx = ky = 0.16 MN/m,
    kz = 0.19 MN/m, vertical damper 40 kN s/m, yaw damper 4.9 MN s/m unloading at
    0.015 m/s then 0.01 MN s/m, lateral damper 58.8 kN s/m unloading at 0.15 m/s then
    6.1 kN s/m, lateral semi-spacings 1.0 (primary) and 1.23 m (secondary), bump stop of
    the file's "HSR" set (free over +-20 mm, 30.1 kN at 45 mm).

    Filled: heights — frame CG 0.60 m; primary element at 0.52 m (frame CG - 0.08 m,
    sourced offset); air spring element at 1.04 m (bottom 0.89 m = frame CG + 0.29 m,
    sourced; 0.30 m spring height filled); carbody CG 1.73 m (top of air spring + 0.54 m,
    sourced); yaw-damper series stiffness 10 MN/m ([EMU-wear] range 5-15 kN/mm), lateral
    semi-spacing 1.35 m, length 0.55 m, height 0.95 m; lateral damper series stiffness
    6 MN/m at 0.90 m; bump-stop intermediate table points (progressive).
    """
    wheelset = Wheelset(mass=1850.0, roll_inertia=967.0, spin_inertia=123.0, yaw_inertia=967.0, radius=0.43)
    frame = BogieFrame(mass=2400.0, roll_inertia=1944.0, pitch_inertia=1314.0, yaw_inertia=2400.0, cg_height=0.60)
    carbody = Carbody(mass=43862.5, roll_inertia=1.094e5, pitch_inertia=1.654e6, yaw_inertia=1.561e6,
                      cg_height=1.73)
    primary = PrimarySuspension(kx=14.68e6, ky=6.47e6, kz=1.176e6, cx=0.0, cy=0.0,
                                vertical_damper=Damper(13e3, 6.5e3, 0.01, 1e9, 0.52),
                                semi_spacing=1.0, height=0.52)
    secondary = SecondarySuspension(
        kx=0.16e6, ky=0.16e6, kz=0.19e6,
        vertical_damper=Damper(40e3, 40e3, 1.0, 1e9, 1.04),
        lateral_damper=Damper(58.8e3, 6.1e3, 0.15, 6e6, 0.90),
        bump_stop=BumpStop(clearance=0.020, deflections=jnp.array([0.0, 0.010, 0.015, 0.020, 0.025]),
                           forces=jnp.array([0.0, 3.0e3, 8.0e3, 17.0e3, 30.1e3])),
        semi_spacing=1.23, height=1.04)
    yaw = YawDamper(damper=Damper(4.9e6, 0.01e6, 0.015, 10e6, 0.95), semi_spacing=1.35, length=0.55,
                    angle=math.radians(yaw_angle_deg), layout=yaw_layout)
    return VehicleParams(wheelset=wheelset, frame=frame, carbody=carbody, primary=primary, secondary=secondary,
                         yaw_damper=yaw, bogie_positions=jnp.array([8.75, -8.75]),
                         axle_positions=jnp.array([1.25, -1.25]), name="high_speed_car")


def manchester_vehicle1() -> VehicleParams:
    """Manchester Benchmark vehicle 1 (Iwnicki 1998), REFERENCES.md §8.2.

    Sourced: all masses, inertias, heights (carbody CG 1.8, secondary 0.8275, frame CG 0.6,
    axle 0.46 m), primary kx/ky/kz = 31.391/3.884/1.22 MN/m with cx/cy/cz =
    15/2/4 kN s/m, secondary kx = ky = 160 kN/m, kz = 430 kN/m, cy = 32 kN s/m,
    cz = 20 kN s/m, bending stiffness 10.5 kN m/rad, anti-roll bar 940 kN m/rad, bump stop
    free over +-25 mm then 600 N at 30 mm ... 230 kN at 65 mm (intermediate points filled,
    progressive).  The vehicle has no yaw dampers; its lateral damper is a plain damper.
    Filled: primary element at axle height 0.46 m.
    """
    wheelset = Wheelset(mass=1813.0, roll_inertia=1120.0, spin_inertia=112.0, yaw_inertia=1120.0, radius=0.46)
    frame = BogieFrame(mass=2615.0, roll_inertia=1722.0, pitch_inertia=1476.0, yaw_inertia=3067.0, cg_height=0.6)
    carbody = Carbody(mass=32000.0, roll_inertia=56800.0, pitch_inertia=1.97e6, yaw_inertia=1.97e6, cg_height=1.8)
    primary = PrimarySuspension(kx=31.391e6, ky=3.884e6, kz=1.22e6, cx=15e3, cy=2e3,
                                vertical_damper=Damper.linear(4e3, height=0.46), semi_spacing=1.0, height=0.46)
    secondary = SecondarySuspension(
        kx=160e3, ky=160e3, kz=430e3,
        vertical_damper=Damper.linear(20e3, height=0.8275),
        lateral_damper=Damper.linear(32e3, height=0.8275),
        bump_stop=BumpStop(clearance=0.025, deflections=jnp.array([0.0, 0.005, 0.015, 0.025, 0.040]),
                           forces=jnp.array([0.0, 600.0, 10e3, 50e3, 230e3])),
        semi_spacing=1.0, height=0.8275, bending_stiffness=10.5e3, antiroll_stiffness=940e3,
        lateral_damper_maxwell=False)
    return VehicleParams(wheelset=wheelset, frame=frame, carbody=carbody, primary=primary, secondary=secondary,
                         yaw_damper=None, bogie_positions=jnp.array([9.5, -9.5]),
                         axle_positions=jnp.array([1.28, -1.28]), name="manchester_vehicle1")


def coco_locomotive(*, clearance: float = 0.5e-3) -> VehicleParams:
    """Co-Co high-speed locomotive of [Loco-hunting] (Table 1).

    Sourced ([Loco-hunting]): three-axle bogies with wheelbase 1.8 m + 2.0 m, bogie centres
    10.07 m apart, r0 = 0.525 m, lateral contact distance 2 x 0.7465 m (the contact
    table's), axle load 17 t (6 axles: 102 t), bogie 21 t, carbody 60 t, axlebox lateral
    clearance 0.5 mm with 5.1 kN/mm beyond it (eq. 7).

    Filled (typical locomotive values): wheelset incl. axle-hung motor share 3.4 t; frame
    incl. suspended equipment 10.8 t (bogie total 21 t); inertias scaled from the mass
    and size; primary kx = 40 MN/m, kz = 1.6 MN/m, in-clearance lateral stiffness
    0.3 MN/m; flexicoil secondary kx = ky = 0.3 MN/m, kz = 1.0 MN/m per side; yaw dampers
    1.5 MN s/m (unloading 0.02 m/s, then 15 kN s/m) with 15 MN/m series stiffness; lateral
    damper 40 kN s/m; anti-roll bar 2 MN m/rad; bump stop +-30 mm.
    """
    wheelset = Wheelset(mass=3400.0, roll_inertia=1900.0, spin_inertia=400.0, yaw_inertia=1900.0, radius=0.525)
    frame = BogieFrame(mass=10800.0, roll_inertia=9000.0, pitch_inertia=25000.0, yaw_inertia=30000.0,
                       cg_height=0.75)
    carbody = Carbody(mass=60000.0, roll_inertia=1.2e5, pitch_inertia=1.6e6, yaw_inertia=1.6e6, cg_height=1.85)
    primary = PrimarySuspension(kx=40e6, ky=0.3e6, kz=1.6e6, cx=0.0, cy=0.0,
                                vertical_damper=Damper(30e3, 15e3, 0.1, 1e9, 0.6), semi_spacing=1.05, height=0.6,
                                lateral_clearance=clearance, clearance_stiffness=5.1e6)
    secondary = SecondarySuspension(
        kx=0.3e6, ky=0.3e6, kz=1.0e6,
        vertical_damper=Damper(40e3, 20e3, 0.1, 1e9, 1.1),
        lateral_damper=Damper(40e3, 10e3, 0.1, 8e6, 1.0),
        bump_stop=BumpStop.linear(0.030, 5e6),
        semi_spacing=1.0, height=1.1, antiroll_stiffness=2e6)
    yaw = YawDamper(damper=Damper(1.5e6, 15e3, 0.02, 15e6, 1.0), semi_spacing=1.3, length=0.6, angle=0.0)
    # axles 1.8 m and 2.0 m apart; the frame CG (bogie centre) at their centroid, so that
    # the static axle loads are equal (17 t)
    axles = jnp.array([1.8, 0.0, -2.0])
    return VehicleParams(wheelset=wheelset, frame=frame, carbody=carbody, primary=primary, secondary=secondary,
                         yaw_damper=yaw, bogie_positions=jnp.array([5.035, -5.035]),
                         axle_positions=axles - jnp.mean(axles), name="coco_locomotive")


def bobo_locomotive(layout: str = "OI", *, angle_deg: float = 4.0) -> VehicleParams:
    """Bo-Bo high-speed locomotive of [Li-yaw] with one of the four yaw-damper layouts.

    Sourced ([Li-yaw]): Bo-Bo, 200 km/h, four layouts OI/OO/SS/ASS, lateral installation
    angle A_csx default 4 deg (range 0-10), design ranges C_sx 200-2000 kN s/m,
    K_nesx 10-50 kN/mm, K_px 10-100 kN/mm, K_py 2-10 kN/mm, C_sy 10-60 kN s/m (defaults
    are mid-range: 1000 kN s/m, 25 kN/mm, 40 kN/mm, 5 kN/mm, 35 kN s/m).
    Filled: masses (axle load 21 t class: wheelset 2.6 t, frame 6.5 t, carbody 55 t),
    inertias, heights, wheelbase 2.8 m, bogie centres 11 m, r0 = 0.625 m, secondary
    flexicoil stiffnesses, yaw-damper geometry (semi-spacing 1.3 m, length 0.6 m).
    """
    wheelset = Wheelset(mass=2600.0, roll_inertia=1500.0, spin_inertia=350.0, yaw_inertia=1500.0, radius=0.625)
    frame = BogieFrame(mass=6500.0, roll_inertia=5000.0, pitch_inertia=12000.0, yaw_inertia=15000.0,
                       cg_height=0.8)
    carbody = Carbody(mass=55000.0, roll_inertia=1.1e5, pitch_inertia=1.4e6, yaw_inertia=1.4e6, cg_height=1.9)
    primary = PrimarySuspension(kx=40e6, ky=5e6, kz=1.4e6, cx=0.0, cy=0.0,
                                vertical_damper=Damper(30e3, 15e3, 0.1, 1e9, 0.7), semi_spacing=1.05, height=0.7)
    secondary = SecondarySuspension(
        kx=0.25e6, ky=0.25e6, kz=0.9e6,
        vertical_damper=Damper(40e3, 20e3, 0.1, 1e9, 1.2),
        lateral_damper=Damper(35e3, 10e3, 0.1, 8e6, 1.1),
        bump_stop=BumpStop.linear(0.030, 5e6),
        semi_spacing=1.0, height=1.2, antiroll_stiffness=1.5e6)
    yaw = YawDamper(damper=Damper(1.0e6, 15e3, 0.02, 25e6, 1.1), semi_spacing=1.3, length=0.6,
                    angle=math.radians(angle_deg), layout=layout)
    return VehicleParams(wheelset=wheelset, frame=frame, carbody=carbody, primary=primary, secondary=secondary,
                         yaw_damper=yaw, bogie_positions=jnp.array([5.5, -5.5]),
                         axle_positions=jnp.array([1.4, -1.4]), name=f"bobo_locomotive_{layout}")


def default_contact(params: VehicleParams, *, cant: float = 1 / 40, n: int = 201, y_max: float = 0.012):
    """S1002 wheels on UIC60 rails (inclination ``cant``), gauge 1435 mm, flange back 1360 mm,
    with the vehicle's wheel radius: the papers' standard new-wheel pairing."""
    from jaxrail.contact import geometry, s1002, uic60

    return geometry(s1002(), uic60(), cant=cant, r0=float(params.wheelset.radius), n=n, y_max=y_max)
