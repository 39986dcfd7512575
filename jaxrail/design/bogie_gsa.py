"""The global sensitivity study of [Bogie-GSA] (*Global sensitivity analysis of bogie dynamics
with respect to suspension components*) as a reusable setup: lognormal suspension inputs, the
operational scenarios OS1–OS5 as one population, and the wear, comfort and safety indices.

    space, cut = lognormal_space(params)                      # u ~ N(1/2, σ²) -> lognormal θ
    study = BogieGSAStudy(model, space)                       # 5 scenarios per design
    res = mdrm(study, space, n_points=12, distribution="normal", sigma=study.sigma, cut=cut)
    res.total[:, k, INDICES.index("wear")]                    # S_iᵀ of Γ_W on scenario k

Used by ``notebooks/11_global_sensitivity.ipynb`` and ``benchmarks/bench_studies.py``.
Choices that the paper does not fix (record lengths, the shortened tangent and transitions,
the synthetic irregularity, the filled values of the base vehicle) are keyword arguments and
are listed in the notebook.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxrail import metrics as M
from jaxrail.design.space import DesignSpace, Parameter
from jaxrail.track.layout import curve, straight
from jaxrail.track.scenarios import OPERATING_SCENARIOS
from jaxrail.track.synthesis import irregularity as synth_irregularity

__all__ = ["SuspensionParameter", "SYMMETRIC_PARAMETERS", "lognormal_bounds", "lognormal_space", "gsa_vehicle",
           "BogieGSAStudy", "INDICES", "RUN_IN"]


class SuspensionParameter(NamedTuple):
    """One row of [Bogie-GSA] Table 5: symbol, meaning, coefficient of variation, and the leaves
    of a `VehicleModel` it scales (``None``: not in jaxrail's model)."""

    name: str
    meaning: str
    cov: float
    leaves: Callable | None


def _damper(d):
    return lambda m: (d(m).damping, d(m).unloaded_damping)   # the whole bilinear curve scales


#: [Bogie-GSA] Table 5, the 14 parameters of the symmetric vehicle, with their COV.  A damper
#: scales its whole (bilinear) force curve; k_TR (traction rod) acts on the longitudinal body
#: motions, which the model does not have, so it is listed with ``leaves=None``.
SYMMETRIC_PARAMETERS = (
    SuspensionParameter("k_px", "primary longitudinal stiffness", 0.5, lambda m: m.params.primary.kx),
    SuspensionParameter("c_px", "primary longitudinal damping", 0.5, lambda m: m.params.primary.cx),
    SuspensionParameter("k_py", "primary lateral stiffness", 0.3, lambda m: m.params.primary.ky),
    SuspensionParameter("c_py", "primary lateral damping", 0.5, lambda m: m.params.primary.cy),
    SuspensionParameter("k_pz", "primary vertical stiffness", 0.5, lambda m: m.params.primary.kz),
    SuspensionParameter("c_pz", "primary vertical damper", 0.5, _damper(lambda m: m.params.primary.vertical_damper)),
    SuspensionParameter("k_sx", "secondary longitudinal stiffness", 0.5, lambda m: m.params.secondary.kx),
    SuspensionParameter("c_sx", "yaw damper", 0.5, _damper(lambda m: m.params.yaw_damper.damper)),
    SuspensionParameter("k_sy", "secondary lateral stiffness", 0.5, lambda m: m.params.secondary.ky),
    SuspensionParameter("c_sy", "secondary lateral damper", 0.5, _damper(lambda m: m.params.secondary.lateral_damper)),
    SuspensionParameter("k_sz", "secondary vertical stiffness", 0.5, lambda m: m.params.secondary.kz),
    SuspensionParameter("c_sz", "secondary vertical damper", 0.5,
                        _damper(lambda m: m.params.secondary.vertical_damper)),
    SuspensionParameter("k_AR", "anti-roll bar", 0.08, lambda m: m.params.secondary.antiroll_stiffness),
    SuspensionParameter("k_TR", "traction rod", 0.05, None),
)

#: the run-in modes of `BogieGSAStudy` (``run_in``)
RUN_IN = ("nominal", "full")

#: the indices `BogieGSAStudy` returns, in order (last axis of its output)
INDICES = ("wear", "T_gamma", "sperling_y", "nmv", "sum_Y", "Y/Q", "dQ/Q")


def lognormal_bounds(mean: float, cov: float, sigma: float = 1.0 / 6.0) -> tuple[float, float, float]:
    """Bounds (low, high) of a ``log=True`` `Parameter` and the unit-cube point of its mean, such
    that u ~ N(1/2, σ²) (``mdrm(..., distribution="normal", sigma=σ)``) makes θ lognormal with
    the given ``mean`` and coefficient of variation ``cov``.

    ln θ = ln low + u ln(high/low) is normal with standard deviation s = sqrt(ln(1 + cov²)) when
    ln(high/low) = s/σ, and its median exp(E ln θ) = mean / sqrt(1 + cov²) sits at u = 1/2; the
    mean sits at u = 1/2 + σ s / 2.  Returns (low, high, u_mean)."""
    if not (mean > 0 and cov > 0 and sigma > 0):
        raise ValueError(f"lognormal_bounds: mean, cov and sigma must be > 0, got {mean}, {cov}, {sigma}")
    s = math.sqrt(math.log1p(cov * cov))
    span = s / sigma
    median = mean / math.sqrt(1.0 + cov * cov)
    return median * math.exp(-0.5 * span), median * math.exp(0.5 * span), 0.5 + 0.5 * sigma * s


def _nominal(model, leaves):
    vals = leaves(model)
    return float(jnp.mean(jnp.asarray(vals[0] if isinstance(vals, tuple) else vals)))


def lognormal_space(model, parameters=SYMMETRIC_PARAMETERS, *, sigma: float = 1.0 / 6.0
                    ) -> tuple[DesignSpace, np.ndarray]:
    """`DesignSpace` of the modelled ``parameters`` (``leaves`` not None) with lognormal inputs
    of mean = the model's value and the parameter's COV (`lognormal_bounds`), and the cut centre
    at the means (unit-cube coordinates), as [Bogie-GSA] §5.2 sets μ = c*.

    Each `Parameter` addresses the first leaf of its group; `BogieGSAStudy` scales the whole
    group by θ / θ_nominal."""
    params, cut = [], []
    for p in parameters:
        if p.leaves is None:
            continue
        mean = _nominal(model, p.leaves)
        if not mean > 0:
            raise ValueError(f"lognormal_space: {p.name} ({p.meaning}) is {mean} in the model; a lognormal input "
                             "needs a positive mean (fill a value first, see gsa_vehicle)")
        lo, hi, uc = lognormal_bounds(mean, p.cov, sigma)
        first = p.leaves
        params.append(Parameter(p.name, (lambda f: lambda m: (f(m)[0] if isinstance(f(m), tuple) else f(m)))(first),
                                lo, hi, log=True))
        cut.append(uc)
    return DesignSpace(params), np.asarray(cut)


def gsa_vehicle(*, primary_cx: float = 15e3, primary_cy: float = 2e3, antiroll: float = 2.0e6):
    """`high_speed_car` with the three elements it lacks and [Bogie-GSA] varies: primary
    longitudinal and lateral dampers (default 15 and 2 kN s/m per axlebox, Manchester benchmark
    vehicle 1's values) and an anti-roll bar (2 MN m/rad per bogie, a typical value)."""
    from jaxrail.vehicle.presets import high_speed_car

    p = high_speed_car()
    return eqx.tree_at(lambda p: (p.primary.cx, p.primary.cy, p.secondary.antiroll_stiffness), p,
                       tuple(jnp.asarray(x, float) for x in (primary_cx, primary_cy, antiroll)))


def _signals(n_wheelsets):
    car = tuple(f"carbody_{pos}_a{a}" for pos in ("front", "middle", "rear") for a in "yz")
    sum_y = tuple(f"wheelset{i}_sum_Y" for i in range(n_wheelsets))
    yq = tuple(f"wheel{i}_{s}_{q}" for i in range(n_wheelsets) for s in ("left", "right") for q in "YQ")
    wear = tuple(f"wheel0_{s}_{q}" for s in ("left", "right")
                 for q in ("Fx", "Fy", "Mz", "xi", "eta", "spin", "wear_number"))
    return car + sum_y + yq + wear


class BogieGSAStudy:
    """[Bogie-GSA]'s study of one design population on the five operational scenarios.

    ``study(u)`` (unit-cube designs (n, d) of ``space``) runs the n × 5 members (design-major)
    as **one** `simulate_batch` population (one compilation; speeds and tracks batched) and
    returns the indices (n, 5, len(INDICES)):

    - ``wear``: Γ_W ([Bogie-GSA] eq. 12, `metrics.energy_wear_index` [N]), the larger of the two
      wheels of the leading wheelset; ``T_gamma``: the larger mean wear number Tγ of those wheels;
    - ``sperling_y``: the largest lateral Sperling index of the carbody front/middle/rear floor;
      ``nmv``: Γ_C ([Bogie-GSA] eq. 9, `metrics.comfort_norm` of N_MV front/middle/rear; y and
      z, the model has no x);
    - ``sum_Y``: track shift force (ΣY)2m [N], worst wheelset; ``Y/Q``: derailment coefficient,
      worst wheel; ``dQ/Q``: wheel unloading, worst wheel (EN 14363 processing, `jaxrail.metrics`).

    Each scenario: ``start`` m of tangent, a clothoid transition of ``transition`` m, then
    the circular body; the indices are evaluated on ``t_body`` s once the whole vehicle is
    ``settle`` s into the body (OS5: the same window of tangent track).  RK4 at ``dt`` = 1 ms
    (at 2 ms the flange contact of OS1, R300 m at 88 km/h, loses the wheel loads; so does a
    50 m transition there, 3 mm/m of twist).  The paper runs 300 m of tangent and 200 m of
    transition; shorter ones keep the records short.
    ``chunk_size`` with ``pad_to_chunk`` makes populations of any size share one compilation.
    After a call, ``last_status`` holds the members' status codes (n, len(scenarios)).  Curves to the right
    (the paper's), cant from Table 2, a ``spectrum`` irregularity (default "german-high") from
    PRNG seed ``irregularity_seed``.

    The run-in to the evaluation window (``run_in``; OS1 needs 5.3 s to reach it):

    - ``"full"`` (default) and ``"nominal"`` (warm start, opt in), described below.  The warm
      start is validated for designs within about ±1σ of the cut centre (docs/design.md, "Warm
      start"); at the outer Gauss–Hermite nodes of the paper's N = 12 rule the stiff yaw
      dampers need up to ~13 s to forget the nominal's state, so the paper-size study keeps
      ``"full"``.
    - ``"nominal"`` (warm start): the nominal design (the model's values, ``nominal``:
      the cut centre of `lognormal_space`) runs the run-in once per scenario (`warm_states`)
      up to ``t_start = t_eval - settle_warm``; every design then starts from that state at
      ``t_start``, on the same track shifted by v t_start [m] (`Track.shifted`: the same
      absolute positions; the model's state holds no distance, it is v t on a constant-speed
      run), with the forces of its Maxwell dampers scaled to its own force curves, and runs
      ``settle_warm`` + ``t_body`` s.  The evaluation window lies at the same track positions
      as with ``"full"``; ``settle_warm`` [s] (default 1.0) is the time the transient of a
      design started from the nominal's state has to decay before it.
    - ``"full"`` (default): every design runs from the start of the track (t_eval + t_body s), on the
      same tracks as before the warm start; its record now ends on the save grid (it ended at
      the unrounded t_eval + t_body, 6.2913 s in the QUICK study, and `simulate` spread its
      saves evenly over that: 5.0011 ms apart, the window up to 1.3 ms late).

    Attributes (times [s], per scenario): ``t_eval``, the absolute time (from the start of the
    track) of the evaluation window's start, on the ``saveat`` grid, the same in both modes;
    ``t_start``, the absolute time at which the designs' runs start (0 with ``"full"``);
    ``t_final``, the length of a design's run; ``n_eval``, the window's saved points.
    """

    def __init__(self, model, space: DesignSpace, parameters=SYMMETRIC_PARAMETERS, *, transition: float = 100.0,
                 t_body: float = 5.0, settle: float = 0.3, start: float = 12.0, dt: float = 1e-3,
                 saveat: float = 0.005, spectrum: str = "german-high", irregularity_seed: int = 0,
                 sigma: float = 1.0 / 6.0, scenarios=tuple(OPERATING_SCENARIOS), chunk_size: int | None = None,
                 pad_to_chunk: bool = False, run_in: str = "full", settle_warm: float = 1.0):
        if run_in not in RUN_IN:
            raise ValueError(f"BogieGSAStudy: run_in must be one of {RUN_IN}, got {run_in!r}")
        if run_in == "nominal" and getattr(model, "speed_state", False):
            raise ValueError("BogieGSAStudy: run_in='nominal' needs a constant-speed model (speed_state=False): "
                             "with the distance as a state the warm state would not match the shifted track")
        self.model, self.space, self.sigma, self.dt, self.saveat = model, space, sigma, dt, saveat
        self.scenarios = tuple(scenarios)
        self.groups = [p.leaves for p in parameters if p.leaves is not None]
        if len(self.groups) != space.dimension:
            raise ValueError("BogieGSAStudy: the space must hold the modelled parameters in order (lognormal_space)")
        self.nominal = np.array([_nominal(model, g) for g in self.groups])
        self.speeds = np.array([OPERATING_SCENARIOS[k][1] / 3.6 for k in self.scenarios])
        half = float(jnp.max(jnp.abs(model.params.bogie_positions)) + jnp.max(jnp.abs(model.params.axle_positions)))
        # time at which the rear wheelset has entered the body, plus the settling time; on the save grid
        t_eval = np.array([(start + half + transition) / v + settle for v in self.speeds])
        i_eval = np.rint(t_eval / saveat).astype(int)
        self.t_eval = i_eval * saveat
        t_final_full = float(t_eval.max() + t_body)       # the record of run_in="full" (sets the track lengths)
        self.run_in, self.settle_warm = run_in, float(settle_warm)
        if run_in == "nominal":
            n_warm = int(round(self.settle_warm / saveat))
            if not (n_warm >= 1 and n_warm < i_eval.min()):
                raise ValueError(f"BogieGSAStudy: settle_warm must lie in [{saveat}, {self.t_eval.min()}) s "
                                 f"(the earliest evaluation start), got {settle_warm}")
            self.t_start = (i_eval - n_warm) * saveat
        else:
            self.t_start = np.zeros(len(self.scenarios))
        # on the save grid in both modes (simulate spreads its saves evenly over [0, t_final])
        self.t_final = float((self.t_eval - self.t_start).max() + t_body)
        self.n_eval = int(round(t_body / saveat))
        # the same tracks (irregularity realisation and lengths) in both modes
        length = float(self.speeds.max() * t_final_full + 2 * half + 10.0)
        irr = synth_irregularity(spectrum, length, irregularity_seed)
        tracks = []
        for k, v in zip(self.scenarios, self.speeds):
            radius, _, cant_mm = OPERATING_SCENARIOS[k]
            tracks.append(straight(irr) if radius is None else
                          curve(radius, cant_mm / 1000.0, length=v * t_final_full + 2 * half, transition=transition,
                                direction="right", start=start, irregularity=irr))
        from jaxrail.simulate import stack

        self.tracks = stack(tracks)                    # from the start of the track (run-in, run_in="full")
        self.tracks_warm = stack([tr.shifted(v * t0) for tr, v, t0 in zip(tracks, self.speeds, self.t_start)])
        self._x0 = None
        self.outputs = _signals(model.params.n_wheelsets)
        p = model.params
        n_axles = p.n_wheelsets
        mass = (p.carbody.mass + p.n_bogies * p.frame.mass + n_axles * p.wheelset.mass)
        self.static_wheel_load = float(mass * p.gravity / (2 * n_axles))
        self.chunk_size, self.pad_to_chunk = chunk_size, pad_to_chunk
        self.last_status = None
        self._members = jax.jit(jax.vmap(self._member))
        self._index_fns = [jax.jit(jax.vmap(lambda sig, v=float(v): self._indices(sig, v))) for v in self.speeds]

    # ------------------------------------------------------------------ designs
    def apply(self, model, theta):
        """``model`` with every group of leaves scaled by θᵢ / θᵢ,nominal (one design)."""
        for g, th, nom in zip(self.groups, theta, self.nominal):
            model = eqx.tree_at(g, model, jax.tree.map(lambda leaf: leaf * (th / nom), g(model)))
        return model

    def _member(self, theta):
        return self.apply(self.model, theta)

    # ------------------------------------------------------------------ indices
    def _indices(self, sig, v):
        dt, n_w = self.saveat, self.model.params.n_wheelsets
        q0 = self.static_wheel_load
        wear, tg = [], []
        for s in ("left", "right"):
            f = [sig[f"wheel0_{s}_{q}"] for q in ("Fx", "Fy", "Mz", "xi", "eta", "spin")]
            wear.append(M.energy_wear_index(*f, dt))
            tg.append(jnp.mean(sig[f"wheel0_{s}_wear_number"]))
        pos = ("front", "middle", "rear")
        w_y = jnp.max(jnp.stack([M.sperling(sig[f"carbody_{p}_ay"], dt, "lateral") for p in pos]))
        window = min(5.0, self.n_eval * dt)
        nmv = M.comfort_norm(*[M.nmv(None, sig[f"carbody_{p}_ay"], sig[f"carbody_{p}_az"], dt, window=window)
                               for p in pos])
        sum_y = jnp.max(jnp.stack([M.track_shift_force(sig[f"wheelset{i}_sum_Y"], dt, speed=v,
                                                       static_wheel_load=q0).value for i in range(n_w)]))
        wheels = [(i, s) for i in range(n_w) for s in ("left", "right")]
        yq = jnp.max(jnp.stack([M.derailment_coefficient(sig[f"wheel{i}_{s}_Y"], sig[f"wheel{i}_{s}_Q"], dt,
                                                         speed=v).value for i, s in wheels]))
        dq = jnp.max(jnp.stack([M.wheel_unloading(sig[f"wheel{i}_{s}_Q"], dt, static_load=q0).value
                                for i, s in wheels]))
        return jnp.stack([jnp.maximum(*wear), jnp.maximum(*tg), w_y, nmv, sum_y, yq, dq])

    # ------------------------------------------------------------------ runs
    def warm_states(self) -> np.ndarray:
        """States (len(scenarios), n_states) of the nominal design at ``t_start`` (``run_in=
        "nominal"``): one `simulate_batch` of the nominal on each scenario from the start of
        the track, computed on the first call and kept.  RuntimeError if a nominal run fails."""
        if self._x0 is None:
            from jaxrail.simulate import simulate_batch

            k = len(self.scenarios)
            models = self._members(jnp.repeat(jnp.asarray(self.nominal, float)[None], k, axis=0))
            sol = simulate_batch(models, self.tracks, jnp.asarray(self.speeds), float(self.t_start.max()),
                                 stacked_model=True, track_batched=True, speed_batched=True, outputs=None,
                                 saveat=self.saveat, save_states=True, dt=self.dt)
            status = np.asarray(sol.status)
            if np.any(status != 0):
                raise RuntimeError("BogieGSAStudy: the nominal run-in failed on " + ", ".join(
                    f"{sc} ({m})" for sc, st, m in zip(self.scenarios, status, np.atleast_1d(sol.message)) if st))
            i0 = np.rint(self.t_start / self.saveat).astype(int)
            self._x0 = np.asarray(sol.ys)[np.arange(k), i0]
        return self._x0

    def _member_states(self, models, x0):
        """The nominal states ``x0`` (N, n_states) as starting states of the stacked ``models``:
        the forces of the Maxwell (yaw, lateral) dampers, internal states, are scaled like the
        members' force curves (damping / nominal damping), so that each damper starts at the
        nominal's dashpot velocity on its own curve.  (The unscaled nominal force can lie
        beyond a soft design's unloading force, on the branch of the unloaded damping, where
        the relaxation rate series_stiffness / unloaded_damping is beyond RK4's limit at 1 ms:
        the warm runs of c_sx and c_sy at u = 0 diverged that way.)  Displacements and
        velocities are kept: the springs and plain dampers act on them directly."""
        x0 = jnp.asarray(x0, float)
        names, p0, p = self.model.state_names, self.model.params, models.params
        for prefix, new, nom in (("yaw_damper", lambda: p.yaw_damper.damper.damping,
                                  lambda: p0.yaw_damper.damper.damping),
                                 ("lateral_damper", lambda: p.secondary.lateral_damper.damping,
                                  lambda: p0.secondary.lateral_damper.damping)):
            cols = [i for i, nm in enumerate(names) if nm.startswith(prefix) and nm.endswith(".force_kN")]
            if cols:
                ratio = jnp.broadcast_to(new() / nom(), (x0.shape[0],))
                x0 = x0.at[:, jnp.asarray(cols)].multiply(ratio[:, None])
        return x0

    def simulate(self, theta):
        """The n × len(scenarios) members of physical designs θ (n, d), design-major, as one
        population: `Solution` with the leading population axis; time 0 of member (i, j) is
        the absolute time ``t_start[j]`` of scenario j (0 with ``run_in="full"``)."""
        from jaxrail.simulate import simulate_batch

        theta = jnp.asarray(theta, float)
        n, k = theta.shape[0], len(self.scenarios)
        models = self._members(jnp.repeat(theta, k, axis=0))
        warm = self.run_in == "nominal"
        tracks = jax.tree.map(lambda x: jnp.tile(x, (n,) + (1,) * (x.ndim - 1)),
                              self.tracks_warm if warm else self.tracks)
        speeds = jnp.asarray(np.tile(self.speeds, n))
        x0 = dict(x0=self._member_states(models, np.tile(self.warm_states(), (n, 1))), x0_batched=True) if warm else {}
        return simulate_batch(models, tracks, speeds, self.t_final, stacked_model=True, track_batched=True,
                              speed_batched=True, outputs=self.outputs, saveat=self.saveat, save_states=False,
                              dt=self.dt, chunk_size=self.chunk_size, pad_to_chunk=self.pad_to_chunk, **x0)

    def indices(self, sol, n: int) -> np.ndarray:
        """Indices (n, len(scenarios), len(INDICES)) of a `simulate` solution; NaN for a failed
        member (status ≠ 0)."""
        k = len(self.scenarios)
        status = np.asarray(sol.status).reshape(n, k)
        self.last_status = status
        out = np.empty((n, k, len(INDICES)))
        for j, fn in enumerate(self._index_fns):
            i0 = int(round((self.t_eval[j] - self.t_start[j]) / self.saveat))
            sig = {s: jnp.asarray(np.asarray(sol.signal(s)).reshape(n, k, -1)[:, j, i0:i0 + self.n_eval])
                   for s in self.outputs}
            out[:, j] = np.asarray(fn(sig))
        return np.where((status == 0)[..., None], out, np.nan)

    def __call__(self, u):
        theta = self.space.values(jnp.asarray(u))
        return self.indices(self.simulate(theta), theta.shape[0])
