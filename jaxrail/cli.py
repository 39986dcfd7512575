"""The ``jaxrail`` command line (typer).  Units on the command line: mm and km/h; SI inside.

    jaxrail demo [--out DIR] [--quick]
    jaxrail conicity --wheel s1002 --rail uic60 --cant 1/40 --gauge 1435 [--wheel-file F] ...
    jaxrail rootlocus | critical-speed | simulate ...  (``jaxrail COMMAND --help``)

Every user error (a bad value, a missing or unreadable file) is one line on stderr with
exit code 2, checked before any model is built.  Progress lines ("compiling ...") and the
compilation-cache folder go to stderr, results to stdout.
"""

from __future__ import annotations

import sys
from fractions import Fraction
from pathlib import Path
from typing import Optional

import typer
from typer.core import TyperGroup


# typer may vendor its own copy of click: take the exception classes from typer's, not from `click`.
_ClickException = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")
_NoArgsIsHelp = getattr(sys.modules[_ClickException.__module__], "NoArgsIsHelpError", ())


class _OneLineErrors(TyperGroup):
    """Click group whose usage errors print as one line on stderr (exit code 2), no box, no traceback."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var, standalone_mode=False,
                              **extra)
        except _NoArgsIsHelp as e:
            e.show()
            sys.exit(0)
        except _ClickException as e:
            typer.echo(f"jaxrail: error: {' '.join(e.format_message().split())}", err=True)
            sys.exit(2)
        except typer.Abort:
            typer.echo("jaxrail: aborted", err=True)
            sys.exit(1)
        code = rv if isinstance(rv, int) else 0
        if standalone_mode:
            sys.exit(code)
        return code


# rich_markup_mode=None: help texts are printed as written, so units in brackets ("[mm]") survive.
app = typer.Typer(cls=_OneLineErrors, add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  pretty_exceptions_enable=False,
                  help="jaxrail — differentiable railway vehicle dynamics in JAX.  Units on the command line: "
                       "mm and km/h (SI inside).  Compiled programs are cached across runs in ~/.cache/jaxrail/xla "
                       "(JAXRAIL_CACHE_DIR moves it, JAXRAIL_CACHE=0 turns it off).")


def _fail(option: str, message: str):
    """A one-line usage error naming ``option`` (raised before any model is built)."""
    raise typer.BadParameter(message, param_hint=f"'{option}'")


def _in_range(option: str, value: float, lo: float, hi: float, unit: str, *, metres_hint: bool = False) -> float:
    """``value`` if lo ≤ value ≤ hi, else a usage error; with ``metres_hint`` a value that reads as
    metres (×1000 in range) suggests the mm value."""
    if lo <= value <= hi:
        return value
    hint = ""
    if metres_hint and lo <= value * 1e3 <= hi:
        hint = f"; did you mean {option} {value * 1e3:g} ({unit}, not m)?"
    u = f" {unit}" if unit else ""
    _fail(option, f"{value:g}{u} is outside {lo:g}-{hi:g}{u}{hint}")


def _progress(what: str) -> None:
    """One stderr line before a long first compile (no silent minute)."""
    from jaxrail._config import cache_dir

    again = ("later runs reuse it from the compilation cache" if cache_dir() is not None
             else "the compilation cache is off (JAXRAIL_CACHE=0), so every run compiles it")
    typer.echo(f"… compiling {what} (first run only: {again}; an XLA 'Very slow compile?' note here is expected)",
               err=True)


def _cache_line() -> None:
    from jaxrail._config import cache_line

    typer.echo(cache_line(), err=True)


_WHEELS = ("s1002", "mbench-s1002")
_RAILS = ("uic60", "e1_60", "mbench-uic60")


def _ratio(text: str) -> float:
    """'1/40', '0.025' or '40' (read as 1:40) → tangent."""
    try:
        value = float(Fraction(text.strip()))
    except (ValueError, ZeroDivisionError):
        _fail("--cant", f"cannot read inclination {text!r}; use e.g. 1/40")
    if not value > 0:
        _fail("--cant", f"inclination {text!r} must be > 0; use e.g. 1/40 or 1/20")
    tan = 1.0 / value if value > 1.0 else value
    if not tan <= 0.2:
        _fail("--cant", f"inclination {text!r} is steeper than 1:5; use e.g. 1/40 or 1/20")
    return tan


def _load(path: Path, kind: str, option: str):
    """A profile file, or a one-line usage error (missing, unreadable or corrupt file)."""
    from jaxrail import contact

    if not path.is_file():
        _fail(option, f"no such file: {path}")
    try:
        return contact.load_profile(path, kind=kind)
    except Exception as exc:  # any reader error is the file's fault here, not the library's
        _fail(option, f"cannot read the {kind} profile: {' '.join(str(exc).split()) or type(exc).__name__}")


def _wheel(name: str, path: Optional[Path]):
    from jaxrail import contact

    if path is not None:
        return _load(path, "wheel", "--wheel-file")
    if name == "s1002":
        return contact.s1002()
    if name == "mbench-s1002":
        return contact.mbench_s1002()
    _fail("--wheel", f"unknown wheel {name!r}; choose one of {', '.join(_WHEELS)} or pass --wheel-file")


def _rail(name: str, path: Optional[Path]):
    from jaxrail import contact

    if path is not None:
        return _load(path, "rail", "--rail-file")
    if name in ("uic60", "e1_60"):
        return contact.uic60()
    if name == "mbench-uic60":
        return contact.mbench_uic60()
    _fail("--rail", f"unknown rail {name!r}; choose one of {', '.join(_RAILS)} or pass --rail-file")


def conicity_report(wheel, rail, *, cant: float, gauge: float, flange_back: float = 1.360,
                    r0: float = 0.46, roll: bool = True) -> dict:
    """Contact table and conicity characteristics as plain numbers (used by the CLI and demo)."""
    import numpy as np

    from jaxrail import contact

    table = contact.geometry(wheel, rail, gauge=gauge, cant=cant, flange_back=flange_back, r0=r0,
                             y_max=0.010, n=401, wheelset_roll=roll)
    amps = np.round(np.arange(0.5, 7.51, 0.5), 6) * 1e-3
    lam = np.asarray(contact.conicity_function(table, amps))
    ch = contact.characterise(table)
    return {
        "table": table, "amplitudes": amps, "conicity": lam,
        "C3": float(ch.c3), "Cs3": float(ch.cs3), "Cg3": float(ch.cg3), "class": ch.class_name,
        "polach_per_mm": float(ch.polach_per_mm), "lambda_G": float(ch.lambda_g), "K": float(ch.k_std),
        "negative_slope": bool(ch.has_negative_slope), "summary": table.summary(),
    }


def _print_report(rep: dict, title: str, *, legend: bool = True) -> None:
    typer.echo(title)
    typer.echo(f"{'amplitude [mm]':>15s}  {'tan γe':>8s}")
    for a, lam in zip(rep["amplitudes"], rep["conicity"]):
        typer.echo(f"{a * 1e3:15.1f}  {lam:8.4f}")
    typer.echo(f"C3 = {rep['C3']:.4f}   Cs3 = {rep['Cs3']:.4f}   Cg3 = {rep['Cg3']:.4f}   class = {rep['class']}")
    typer.echo(f"Polach nonlinear parameter = {rep['polach_per_mm']:+.4f} /mm   "
               f"K = {rep['K']:.4f}   λG = {rep['lambda_G']:.4f}   negative slope: {rep['negative_slope']}")
    s = rep["summary"]
    typer.echo(f"contact table: {s['n']} points, {s['jumps']} contact-point jumps, "
               f"{s['two_point_nodes']} two-point nodes, converged: {s['all_converged']}")
    if legend:   # abbreviations spelled out once per output
        typer.echo("  (tan γe: equivalent conicity at amplitude A (EN 15302); C3 = tan γe at 3 mm; Cs3, Cg3: its means "
                   "over 0.5-3 mm and 3-7 mm; class: the conicity class (Cs3 vs C3, Cg3 vs C3) of 'Investigating "
                   "hunting stability failure in a high-speed locomotive'; K, λG: Zhang et al. 2025's spread of tan γe "
                   "over 1-6 mm and its corrected C3, "
                   "λG = C3 - sign(λ4 - λ2)·K; the papers are listed in docs/references.md)")


def _plot(rep: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxrail.plot import plot_conicity_function, plot_delta_r

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    plot_delta_r([rep["table"]], ax=a1)
    plot_conicity_function(rep["amplitudes"], rep["conicity"], ax=a2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@app.command()
def conicity(
    wheel: str = typer.Option("s1002", help=f"built-in wheel: {', '.join(_WHEELS)}"),
    rail: str = typer.Option("uic60", help=f"built-in rail: {', '.join(_RAILS)}"),
    cant: str = typer.Option("1/40", help="rail inclination, e.g. 1/40 or 1/20"),
    gauge: float = typer.Option(1435.0, help="track gauge [mm], 14 mm below the rail top (900-1700)"),
    flange_back: float = typer.Option(1360.0, help="flange-back distance [mm] (900-1700)"),
    r0: float = typer.Option(460.0, help="nominal rolling radius [mm] (200-700)"),
    wheel_file: Optional[Path] = typer.Option(None, help="wheel profile file (.prw, EN 15302 .dat, CSV in mm)"),
    rail_file: Optional[Path] = typer.Option(None, help="rail profile file (.prr, EN 15302 .dat, CSV in mm)"),
    hollow_depth: float = typer.Option(0.0, help="hollow-wear depth [mm] applied to the wheel (0-5; 0: unworn)"),
    hollow_width: float = typer.Option(40.0, help="hollow-wear width [mm] (5-200)"),
    hollow_centre: float = typer.Option(0.0, help="hollow-wear centre [mm] from the tape circle (-60 to 60)"),
    level: bool = typer.Option(False, help="keep the wheelset level (EN 15302 Annex E convention)"),
    plot: Optional[Path] = typer.Option(None, help="write Δr(y) (rolling-radius difference) and λ(A) "
                                        "(equivalent conicity against amplitude) to this PNG"),
):
    """Contact geometry and equivalent conicity (EN 15302) of a wheel/rail pair."""
    from jaxrail import contact

    _in_range("--gauge", gauge, 900.0, 1700.0, "mm", metres_hint=True)
    _in_range("--flange-back", flange_back, 900.0, 1700.0, "mm", metres_hint=True)
    _in_range("--r0", r0, 200.0, 700.0, "mm", metres_hint=True)
    _in_range("--hollow-depth", hollow_depth, 0.0, 5.0, "mm")
    _in_range("--hollow-width", hollow_width, 5.0, 200.0, "mm", metres_hint=True)
    _in_range("--hollow-centre", hollow_centre, -60.0, 60.0, "mm")
    if flange_back >= gauge:
        _fail("--flange-back", f"{flange_back:g} mm must be smaller than the gauge ({gauge:g} mm)")
    c = _ratio(cant)
    w = _wheel(wheel, wheel_file)
    r = _rail(rail, rail_file)
    if hollow_depth > 0:
        w = contact.hollow_wear(w, hollow_depth * 1e-3, hollow_width * 1e-3, hollow_centre * 1e-3)
    _cache_line()
    _progress("the contact-geometry search")
    rep = conicity_report(w, r, cant=c, gauge=gauge * 1e-3, flange_back=flange_back * 1e-3, r0=r0 * 1e-3,
                          roll=not level)
    _print_report(rep, f"{w.name} on {r.name}, cant 1:{1 / c:.0f}, gauge {gauge:.1f} mm"
                  + (f", hollow wear {hollow_depth:g} mm deep" if hollow_depth > 0 else ""))
    if plot is not None:
        _plot(rep, plot)
        typer.echo(f"figure: {plot}")


@app.command()
def demo(
    out: Path = typer.Option(Path("demo_output"), help="folder for the figures and the summary"),
    quick: bool = typer.Option(False, help="smaller sizes"),
):
    """Built-in study: S1002/UIC60 at 1:40 and 1:20, the hollow-wear series W1–W5 of Zhang et al. (2025),
    the gradient of C3 with respect to hollow-wear depth, a short irregular-track run, and the
    root locus and critical speed of the high-speed car on S1002/UIC60; writes figures and a
    JSON summary."""
    import json

    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from jaxrail import contact
    from jaxrail.plot import plot_conicity_function, plot_delta_r

    out.mkdir(parents=True, exist_ok=True)
    _cache_line()
    wheel, rail = contact.s1002(), contact.uic60()
    _progress("the contact-geometry search of S1002 on UIC60")
    summary = {}
    reps = {}
    for label, cant in (("1:40", 1 / 40), ("1:20", 1 / 20)):
        rep = conicity_report(wheel, rail, cant=cant, gauge=1.435)
        reps[label] = rep
        _print_report(rep, f"\nS1002 on UIC60, cant {label}, gauge 1435 mm", legend=label == "1:40")
        summary[f"S1002/UIC60 {label}"] = {k: rep[k] for k in ("C3", "Cs3", "Cg3", "class", "lambda_G")}
    worn = contact.hollow_wear_series(profiles=True)
    _progress("the contact tables of the five worn wheels (Zhang et al. 2025, hollow wear)")
    tables = [contact.geometry(p, rail, n=201 if quick else 401) for p in worn]
    amps = np.round(np.arange(0.5, 7.51, 0.25), 6) * 1e-3
    lams = np.stack([np.asarray(contact.conicity_function(t, amps)) for t in tables])
    typer.echo("\nhollow-wear series W1-W5 of Zhang et al. 2025, 'The Impact of Hollow Wear on the Stability of "
               "High-Speed Railway Vehicles', on UIC60 1:40 (C3: equivalent conicity at 3 mm, λG: their "
               "corrected conicity, negative slope: conicity falling with amplitude):")
    for lbl, t in zip(("W1", "W2", "W3", "W4", "W5"), tables):
        ch = contact.characterise(t)
        typer.echo(f"  {lbl}: C3 = {float(ch.c3):.3f}  λG = {float(ch.lambda_g):.3f}  "
                   f"negative slope: {bool(ch.has_negative_slope)}")
        summary[f"Zhang2025 {lbl}"] = {"C3": float(ch.c3), "lambda_G": float(ch.lambda_g),
                                     "negative_slope": bool(ch.has_negative_slope)}

    def c3_of_depth(depth):
        t = contact.geometry(contact.hollow_wear(wheel, depth, 0.04, 0.003), rail, n=121, y_max=0.008)
        return contact.nominal_conicity(t)

    d0 = 0.5e-3
    _progress("the gradient of C3 through the contact search")
    c3, dc3 = jax.jit(jax.value_and_grad(c3_of_depth))(d0)   # jitted: one compilation, not op by op
    typer.echo(f"\nC3 at hollow depth 0.5 mm = {float(c3):.4f};  dC3/d(depth) = {float(dc3) * 1e-3:+.4f} per mm "
               "(exact gradient through the contact search)")
    summary["dC3_ddepth_per_mm"] = float(dc3) * 1e-3

    fig, axs = plt.subplots(1, 3, figsize=(15, 4))
    plot_delta_r([reps["1:40"]["table"], reps["1:20"]["table"]], labels=["UIC60 1:40", "UIC60 1:20"], ax=axs[0])
    plot_conicity_function(reps["1:40"]["amplitudes"], [reps["1:40"]["conicity"], reps["1:20"]["conicity"]],
                           labels=["UIC60 1:40", "UIC60 1:20"], ax=axs[1])
    plot_conicity_function(amps, lams, labels=["W1", "W2", "W3", "W4", "W5"], ax=axs[2])
    axs[2].set_title("hollow-wear series (Zhang et al. 2025)")
    fig.tight_layout()
    fig.savefig(out / "contact_conicity.png", dpi=110)
    plt.close(fig)
    _progress("a 1-3 s time-domain run of the high-speed car")
    summary["time_domain"] = _demo_time_domain(out, quick)  # issue 5: short irregular-track run
    _progress("the root locus and critical speed of the high-speed car")
    summary["linear_stability"] = _demo_stability(out, quick)  # issue 6: root locus, critical speed
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    typer.echo(f"\nwrote {out / 'contact_conicity.png'}, {out / 'time_domain.png'}, {out / 'root_locus.png'} "
               f"and {out / 'summary.json'}")


# ----------------------------------------------------------------------------- linear stability (issue 6)
_VEHICLES = ("high_speed_car", "manchester_vehicle1", "coco_locomotive", "bobo_locomotive")


def _kmh_parts(text: str, option: str, n: int, form: str) -> list[float]:
    """``n`` colon-separated km/h numbers, each > 0 and ≤ 5000, or a usage error."""
    try:
        parts = [float(x) for x in text.split(":")]
    except ValueError:
        _fail(option, f"cannot read {text!r}; use {form} in km/h")
    if len(parts) != n:
        _fail(option, f"{text!r} has {len(parts)} field(s); use {form} in km/h")
    if not all(0.0 < p <= 5000.0 for p in parts):
        _fail(option, f"{text!r}: every value must lie in 0-5000 km/h (exclusive of 0); use {form}")
    return parts


def _speeds_kmh(text: str, option: str = "--speeds-kmh"):
    """'100:900:50' → speeds [m/s] at 100, 150, ... 900 km/h (start < stop, step > 0, at most 400 points)."""
    import numpy as np

    lo, hi, step = _kmh_parts(text, option, 3, "start:stop:step, e.g. 100:900:50")
    if not lo < hi:
        _fail(option, f"{text!r}: start {lo:g} km/h must be below stop {hi:g} km/h, e.g. {hi:g}:{lo:g}:{step:g}")
    count = int(np.floor((hi - lo) / step + 1e-9)) + 1
    if count > 400:
        _fail(option, f"{text!r} gives {count} speeds (at most 400); use a larger step")
    return (lo + step * np.arange(count)) / 3.6


def _bracket_kmh(text: str, option: str = "--bracket-kmh"):
    """'72:1440' → (lo, hi) [m/s] = (20, 400) with lo < hi."""
    lo, hi = _kmh_parts(text, option, 2, "lo:hi, e.g. 72:1440")
    if not lo < hi:
        _fail(option, f"{text!r}: lo {lo:g} km/h must be below hi {hi:g} km/h, e.g. {hi:g}:{lo:g}")
    return lo / 3.6, hi / 3.6


def _check_vehicle(vehicle: str) -> None:
    if vehicle not in _VEHICLES:
        _fail("--vehicle", f"unknown vehicle {vehicle!r}; choose one of {', '.join(_VEHICLES)}")


def _check_conicity(conicity: Optional[float]) -> None:
    if conicity is not None and not 0.005 <= conicity <= 1.0:
        _fail("--conicity", f"{conicity:g} is outside 0.005-1 (a linear contact needs a positive equivalent "
                            "conicity, e.g. 0.05-0.4); leave it out for the preset's S1002/UIC60 table")


def _stability_model(vehicle: str, conicity: Optional[float]):
    from jaxrail import VehicleModel, vehicles
    from jaxrail.contact import ContactTable

    _check_vehicle(vehicle)
    _check_conicity(conicity)
    params = getattr(vehicles, vehicle)()
    table = (ContactTable.from_conicity(conicity, r0=float(params.wheelset.radius), name="linear conicity")
             if conicity is not None else vehicles.default_contact(params))
    return VehicleModel(params, table, config="lateral")


def _root_locus_figure(rl, t, path: Path, title: str) -> None:
    """Root locus with the table's threatening hunting modes marked, speeds in the legend."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxrail.plot import plot_root_locus

    f_thmm = np.asarray(t["frequency"], dtype=float)
    f_max = max(15.0, 1.15 * float(np.nanmax(np.where(np.isfinite(f_thmm), f_thmm, 0.0))))
    fig, ax = plt.subplots(figsize=(7, 5))
    plot_root_locus(rl, ax=ax, f_max=f_max, mark=(t["damping_ratio"], t["frequency"]))
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@app.command()
def rootlocus(
    vehicle: str = typer.Option("high_speed_car", help=f"preset: {', '.join(_VEHICLES)}"),
    conicity: Optional[float] = typer.Option(None, help="linear contact of this equivalent conicity (0.005-1; "
                                             "default: the preset's S1002/UIC60 table)"),
    speeds_kmh: str = typer.Option("100:900:50", help="start:stop:step [km/h]"),
    plot: Optional[Path] = typer.Option(None, help="write the root locus (damping ratio ζ against frequency f) "
                                        "to this PNG"),
):
    """Root locus over speed (lateral model): per speed the THMM (threatening hunting mode: the
    least-damped hunting mode) and the VJ (velocity jump: the speed where the THMM changes from
    carbody to bogie hunting)."""
    import numpy as np

    from jaxrail import stability as st

    speeds = np.asarray(_speeds_kmh(speeds_kmh))          # bad options fail before any model is built
    _check_vehicle(vehicle)
    _check_conicity(conicity)
    _cache_line()
    model = _stability_model(vehicle, conicity)
    _progress(f"the eigen-analysis of the {model.n_states}-state lateral model")
    rl = st.root_locus(model, speeds)
    t = st.thmm(rl)
    typer.echo("THMM: threatening hunting mode (the least-damped hunting mode), ζ: its damping ratio, f: its "
               "frequency")
    typer.echo(f"{'speed [km/h]':>12s} {'THMM ζ':>8s} {'f [Hz]':>7s}  kind")
    for v, z, f, k in zip(np.asarray(rl.speed) * 3.6, t["damping_ratio"], t["frequency"], t["kind"]):
        typer.echo(f"{v:12.0f} {z:8.4f} {f:7.3f}  {k}")
    vj = st.velocity_jump(rl)
    typer.echo(f"velocity jump VJ (THMM changes from carbody to bogie hunting): "
               f"{'none in sweep' if np.isinf(vj) else f'{vj * 3.6:.0f} km/h'}")
    if plot is not None:
        _root_locus_figure(rl, t, plot, f"{vehicle}, {speeds[0] * 3.6:.0f}-{speeds[-1] * 3.6:.0f} km/h "
                           f"({'conicity ' + format(conicity, 'g') if conicity else 'S1002/UIC60'})")
        typer.echo(f"figure: {plot}")


_WIDEN_KMH = 3000.0    # critical-speed: an upper bracket that finds no crossing is widened once, to this


@app.command("critical-speed")
def critical_speed_cmd(
    vehicle: str = typer.Option("high_speed_car", help=f"preset: {', '.join(_VEHICLES)}"),
    conicity: Optional[float] = typer.Option(None, help="linear contact of this equivalent conicity (0.005-1)"),
    threshold: float = typer.Option(0.0, help="damping-ratio threshold ζ (0: Hopf point, the linear stability "
                                    "limit; the locomotive hunting paper uses 0.05) (0-0.5)"),
    bracket_kmh: str = typer.Option("72:1440", help="search bracket lo:hi [km/h] (default 20-400 m/s); without a "
                                    f"crossing the upper end is widened once to {_WIDEN_KMH:.0f} km/h"),
    grad: bool = typer.Option(False, help="also print dv_crit/dθ for every parameter, ranked by elasticity "
                              "(only for a converged crossing)"),
    top: int = typer.Option(20, help="rows of the ranked gradient (1-1000)"),
):
    """Linear critical speed (sweep + Newton on the Hopf system) and, with --grad, its exact gradient.

    Exit code 0 for a converged crossing, 1 when none was found (the message says what to try)."""
    import jax
    import numpy as np

    from jaxrail import stability as st

    lo, hi = _bracket_kmh(bracket_kmh)
    _check_vehicle(vehicle)
    _check_conicity(conicity)
    _in_range("--threshold", threshold, 0.0, 0.5, "")
    if not 1 <= top <= 1000:
        _fail("--top", f"{top} is outside 1-1000")
    _cache_line()
    model = _stability_model(vehicle, conicity)

    _progress("the critical-speed search (sweep and Newton)")
    r = st.critical_speed(model, threshold=threshold, bracket=(lo, hi))
    if int(r.status) == st.CS_NO_CROSSING and hi * 3.6 < _WIDEN_KMH:
        typer.echo(f"no crossing below {hi * 3.6:.0f} km/h: widening the bracket to "
                   f"{lo * 3.6:.0f}:{_WIDEN_KMH:.0f} km/h", err=True)
        hi = _WIDEN_KMH / 3.6
        r = st.critical_speed(model, threshold=threshold, bracket=(lo, hi))
    status = int(r.status)
    if status == st.CS_NO_CROSSING:
        typer.echo(f"no critical speed in {lo * 3.6:.0f}-{hi * 3.6:.0f} km/h: the least-damped mode keeps ζ > "
                   f"{threshold:g} at every sweep speed (stable in the bracket). Try a higher --threshold "
                   f"(e.g. 0.05) or a larger --conicity.")
        raise typer.Exit(1)
    if status == st.CS_UNSTABLE_AT_LOWER:
        typer.echo(f"no critical speed found: ζ < {threshold:g} already at the lower bracket {lo * 3.6:.0f} km/h. "
                   f"Try a lower start, e.g. --bracket-kmh {max(lo * 3.6 / 2, 1.0):.0f}:{hi * 3.6:.0f}.")
        raise typer.Exit(1)
    typer.echo(f"critical speed = {float(r.speed) * 3.6:.2f} km/h  (ζ = {threshold}),  f = {float(r.frequency):.3f} Hz, "
               f"mode {r.kind},  status: {r.message}")
    if not bool(r.converged):
        typer.echo("not converged: the speed is a best estimate and its gradient is not printed; try "
                   "another --bracket-kmh")
        raise typer.Exit(1)
    if grad:
        _progress("the exact gradient of the critical speed (second derivatives of the model)")
        # the library's one program for value and gradient: shared (persistent cache) with every
        # other caller of the same model and options
        g = st.critical_speed_gradient(model, threshold=threshold, bracket=(lo, hi))[1].params
        rows = []
        none_leaf = lambda v: v is None  # noqa: E731  (keeps g's and params' leaves aligned)
        for (path, gi), (_, x) in zip(jax.tree_util.tree_flatten_with_path(g, is_leaf=none_leaf)[0],
                                      jax.tree_util.tree_flatten_with_path(model.params, is_leaf=none_leaf)[0]):
            if gi is None or x is None:
                continue
            gi, x = np.ravel(np.asarray(gi)), np.ravel(np.asarray(x))
            for k in range(gi.size):
                name = jax.tree_util.keystr(path) + (f"[{k}]" if gi.size > 1 else "")
                rows.append((name, float(gi[k]), float(gi[k] * x[k] / float(r.speed))))
        if not any(gi != 0.0 for _, gi, _ in rows):
            typer.echo("the gradient is zero for every parameter (no ranking printed): the speed does not "
                       "depend on them here")
            raise typer.Exit(1)
        rows.sort(key=lambda t: -abs(t[2]))
        typer.echo("elasticity: (θ / v_crit)·dv_crit/dθ, the % change of the critical speed per % of the parameter")
        typer.echo(f"{'parameter':50s} {'dv/dθ [SI]':>13s} {'elasticity':>11s}")
        for name, gi, e in rows[:top]:
            typer.echo(f"{name:50s} {gi:13.4e} {e:11.4f}")


def _demo_stability(out: Path, quick: bool) -> dict:
    """The demo's linear stability of the high-speed car on S1002/UIC60 1:40 (lateral model).

    On S1002/UIC60 1:40 the contact points jump at y = ±0.18 mm (Δr steps by 0.48 mm), so
    the linearisation at y = 0 sees the slope between the jumps (the "local conicity"
    Δr'(0)/2, about 0.11), not the equivalent conicity of a hunting amplitude.  Both are
    reported: (1) the exact linearisation of the S1002/UIC60 table at y = 0 and (2) the
    same car on a linear table with the EN 15302 equivalent conicity at 3 mm (C3).
    """
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from jaxrail import VehicleModel, contact, vehicles
    from jaxrail import stability as st
    from jaxrail.contact import ContactTable
    from jaxrail.plot import plot_root_locus

    params = vehicles.high_speed_car()
    table = vehicles.default_contact(params)
    # local conicity at the centre, Δr'(0)/2: what the linearisation at y = 0 sees
    lam_local = float(jax.grad(lambda y_: table.at(y_).delta_r)(jnp.asarray(0.0, jnp.result_type(float)))) / 2
    c3 = float(contact.nominal_conicity(table))
    y = np.asarray(table.y)
    lin = ContactTable.from_conicity(c3, r0=float(params.wheelset.radius), n=y.size, y_max=float(np.max(np.abs(y))))
    # same leaf shapes and static fields as the S1002 table, so both models share compiled code
    lin = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(table), jax.tree_util.tree_leaves(lin))
    models = {"S1002/UIC60 at y = 0": VehicleModel(params, table, config="lateral")}
    models[f"linear, C3 = {c3:.3f}"] = eqx.tree_at(lambda m: m.contact, models["S1002/UIC60 at y = 0"], lin)
    typer.echo(f"\nlinear stability: high-speed car (lateral model, {models['S1002/UIC60 at y = 0'].n_states} states) "
               f"on S1002/UIC60 1:40: local conicity at y = 0: {lam_local:.3f}; equivalent conicity C3: {c3:.3f}")
    if not 0.01 <= lam_local <= 1.0:
        typer.echo("  the local conicity at y = 0 is outside 0.01-1 (the table's near-jump): the linearisation "
                   "at y = 0 is not representative; read the C3 line")
    speeds = np.linspace(100, 900, 9 if quick else 17) / 3.6
    cs = eqx.filter_jit(lambda m: st.critical_speed(m, bracket=(20.0, 400.0), n_sweep=8))
    res = {"local_conicity_y0": lam_local, "C3": c3}
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, (label, model) in zip(axs, models.items()):
        rl = st.root_locus(model, speeds)
        t = st.thmm(rl)
        r = cs(model)
        plot_root_locus(rl, ax=ax, f_max=None,   # up to the highest hunting mode (this car's critical one ~22 Hz)
                        mark=(t["damping_ratio"], t["frequency"]))
        ax.set_title(f"{label}: critical speed {float(r.speed) * 3.6:.0f} km/h, "
                     f"{speeds[0] * 3.6:.0f}-{speeds[-1] * 3.6:.0f} km/h", fontsize=9)
        typer.echo(f"  {label:24s} THMM ζ at 100/500/900 km/h: {t['damping_ratio'][0]:.4f} / "
                   f"{t['damping_ratio'][len(speeds) // 2]:.4f} / {t['damping_ratio'][-1]:.4f};  critical speed "
                   f"{float(r.speed) * 3.6:.1f} km/h, f = {float(r.frequency):.2f} Hz, {r.kind} ({r.message})")
        res[label] = {"critical_speed_kmh": float(r.speed) * 3.6, "frequency_hz": float(r.frequency),
                      "kind": str(r.kind), "status": int(r.status),
                      "thmm_damping_ratio": [float(z) for z in t["damping_ratio"]],
                      "speeds_kmh": [float(v) * 3.6 for v in speeds]}
    fig.tight_layout()
    fig.savefig(out / "root_locus.png", dpi=110)
    plt.close(fig)
    return res



# ----------------------------------------------------------------------------- time domain (issue 5)
def _simulation_setup(vehicle: str, track: str, length: float, seed: int, conicity: Optional[float], config: str):
    import jaxrail as jr
    from jaxrail import VehicleModel, vehicles
    from jaxrail.contact import ContactTable

    _check_vehicle(vehicle)
    _check_track(track)
    params = getattr(vehicles, vehicle)()
    table = (ContactTable.from_conicity(conicity, r0=float(params.wheelset.radius)) if conicity is not None
             else vehicles.default_contact(params))
    model = VehicleModel(params, table, config=config)
    if track == "smooth":
        trk = jr.track.straight()
    else:
        trk = jr.track.straight(irregularity=jr.track.irregularity(track, length, seed=seed))
    return model, trk


def _check_track(track: str) -> None:
    from jaxrail.track import spectra_names

    if track != "smooth" and track not in spectra_names():
        _fail("--track", f"unknown track {track!r}; 'smooth' or one of {', '.join(spectra_names())}")


def _plot_run(sol, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    t = np.asarray(sol.ts)
    fig, axs = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for n in ("carbody_front_ay", "carbody_front_az"):
        if n in sol.outputs:
            axs[0].plot(t, np.asarray(sol.signal(n)), lw=0.7, label=n)
    axs[0].set_ylabel("carbody [m/s²]")
    axs[1].plot(t, np.asarray(sol.signal("frame0_ay_axle0")), lw=0.5, label="frame0_ay_axle0")
    axs[1].set_ylabel("frame [m/s²]")
    axs[2].plot(t, 1e3 * np.asarray(sol.signal("wheelset0_y")), lw=0.7, label="wheelset0_y")
    axs[2].set_ylabel("wheelset y [mm]")
    axs[2].set_xlabel("t [s]")
    for a in axs:
        a.legend(loc="upper right", fontsize=8)
    axs[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _run_summary(sol) -> dict:
    import numpy as np

    rms = lambda n: float(np.sqrt(np.mean(np.asarray(sol.signal(n)) ** 2)))  # noqa: E731
    out = {"status": int(sol.status), "message": str(sol.message), "steps": int(sol.num_steps),
           "min_wheel_load_kN": float(sol.min_wheel_load) / 1e3}
    for n in ("carbody_front_ay", "carbody_front_az", "frame0_ay_axle0"):
        if n in sol.outputs:
            out[f"rms_{n}"] = rms(n)
    out["max_abs_wheelset0_y_mm"] = float(np.max(np.abs(np.asarray(sol.signal("wheelset0_y"))))) * 1e3
    out["max_abs_sum_Y_kN"] = max(float(np.max(np.abs(np.asarray(v)))) for k, v in sol.outputs.items()
                                  if k.endswith("_sum_Y")) / 1e3
    return out


@app.command("simulate")
def simulate_cmd(
    vehicle: str = typer.Option("high_speed_car", help=f"preset: {', '.join(_VEHICLES)}"),
    speed_kmh: float = typer.Option(300.0, help="constant speed [km/h]"),
    track: str = typer.Option("german-low", help="irregularity spectrum (e.g. german-low, chinese, fra-5) or smooth"),
    length: float = typer.Option(2000.0, help="irregular track length [m]"),
    seed: int = typer.Option(0, help="irregularity seed"),
    t_final: Optional[float] = typer.Option(None, help="simulated time [s] (default: to the end of the track)"),
    conicity: Optional[float] = typer.Option(None, help="linear contact of this conicity instead of S1002/UIC60"),
    config: str = typer.Option("full", help="model config: full or lateral"),
    solver: str = typer.Option("rk4", help="rk4 (fixed step, the library default), tsit5, dopri5, kvaerno5"),
    dt_ms: Optional[float] = typer.Option(None, help="rk4 step (adaptive solvers: initial step) [ms]; default: "
                                          "the library's 2 ms, which keeps the indices within 0.15 %; use 1 "
                                          "for unfiltered frame accelerations on real profiles or above "
                                          "350 km/h (docs/simulate.md)"),
    out: Path = typer.Option(Path("run.npz"), help="output .npz (ts, ys, status and every signal, SI)"),
    plot: bool = typer.Option(False, help="also write <out>.png (carbody, frame, wheelset signals)"),
):
    """Time-domain run on an irregular straight track; writes every signal to an .npz."""
    import numpy as np

    from jaxrail.simulate import simulate

    if not speed_kmh > 0:
        _fail("--speed-kmh", f"{speed_kmh:g} km/h must be > 0")
    _in_range("--speed-kmh", speed_kmh, 0.0, 1000.0, "km/h")
    if dt_ms is not None and not 0 < dt_ms <= 50:
        _fail("--dt-ms", f"{dt_ms:g} ms must lie in (0, 50] ms, e.g. 1 or 2")
    _in_range("--length", length, 100.0, 100_000.0, "m")
    if t_final is not None and not 0 < t_final <= 3600:
        _fail("--t-final", f"{t_final:g} s must lie in (0, 3600] s")
    if config not in ("full", "lateral"):
        _fail("--config", f"unknown config {config!r}; choose full or lateral")
    from jaxrail.simulate.solve import SOLVERS

    if solver not in SOLVERS:
        _fail("--solver", f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    _check_vehicle(vehicle)
    _check_conicity(conicity)
    _check_track(track)
    v = speed_kmh / 3.6
    _cache_line()
    model, trk = _simulation_setup(vehicle, track, length, seed, conicity, config)
    _progress(f"the {solver} time-domain run of the {model.n_states}-state model")
    T = t_final if t_final is not None else max((length - 60.0) / v, 0.5)
    step = {} if dt_ms is None else {"dt": dt_ms * 1e-3}
    sol = simulate(model, trk, v, T, s0=30.0, solver=solver, **step)
    np.savez(out, **sol.to_numpy())
    rep = _run_summary(sol)
    typer.echo(f"{vehicle} at {speed_kmh:.0f} km/h on {track}, {T:.2f} s: {rep['message']} ({rep['steps']} steps)")
    for k, val in rep.items():
        if k not in ("message", "steps", "status"):
            typer.echo(f"  {k:28s} {val:10.4f}")
    typer.echo(f"wrote {out}")
    if plot:
        png = out.with_suffix(".png")
        _plot_run(sol, png, f"{vehicle}, {speed_kmh:.0f} km/h, {track}")
        typer.echo(f"figure: {png}")


def _demo_time_domain(out: Path, quick: bool) -> dict:
    """The demo's short irregular-track run (high-speed car, German low, 300 km/h)."""
    from jaxrail.simulate import simulate

    model, trk = _simulation_setup("high_speed_car", "german-low", 600.0, 0, 0.18 if quick else None, "full")
    T = 1.0 if quick else 3.0
    sol = simulate(model, trk, 300 / 3.6, T, s0=30.0)
    rep = _run_summary(sol)
    typer.echo(f"\ntime domain: high-speed car, 300 km/h, German low, {T} s: {rep['message']}; "
               f"carbody ay RMS {rep['rms_carbody_front_ay']:.3f} m/s², frame ay RMS "
               f"{rep['rms_frame0_ay_axle0']:.3f} m/s², max |y| {rep['max_abs_wheelset0_y_mm']:.2f} mm")
    _plot_run(sol, out / "time_domain.png", "high-speed car, 300 km/h, German low")
    return rep


def main():  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    app()
