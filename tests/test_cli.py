"""The ``jaxrail`` command line (typer's CliRunner, in process).

Each command is checked against the library functions it wraps, called here directly with
the SI values the command should derive from its mm / km/h options: the reference is the
library, the subject is the CLI's parsing, unit conversion and wiring.  Bad options exit
with a usage error that names the option.  Cost: one compilation per command (the
reference calls reuse it in the same process).
"""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

import jaxrail as jr
from jaxrail import stability as st
from jaxrail.cli import app
from jaxrail.contact import ContactTable

RUNNER = CliRunner()


def _run(*args: str):
    res = RUNNER.invoke(app, list(args))
    assert res.exit_code == 0, (res.output, res.exception)
    return res.output


def _numbers(line: str) -> list[float]:
    return [float(x) for x in re.findall(r"[-+]?\d+\.\d+(?:e[-+]?\d+)?", line)]


def _lateral_car(lam: float, name: str | None = "linear conicity"):
    """The model the stability / simulate commands build for ``--conicity lam``."""
    params = jr.vehicles.high_speed_car()
    kw = {} if name is None else {"name": name}
    table = ContactTable.from_conicity(lam, r0=float(params.wheelset.radius), **kw)
    return jr.VehicleModel(params, table, config="lateral")


def test_conicity_command_equals_library_with_mm_options():
    """--cant 1/40, --gauge 1435 and --hollow-depth/-centre in mm → gauge 1.435 m,
    hollow_wear(s1002, 0.6e-3, 0.040, 0.003)."""
    out = _run("conicity", "--wheel", "s1002", "--rail", "uic60", "--cant", "1/40", "--gauge", "1435",
               "--hollow-depth", "0.6", "--hollow-centre", "3")
    wheel = jr.contact.hollow_wear(jr.contact.s1002(), 0.6e-3, 0.040, 0.003)
    table = jr.contact.geometry(wheel, jr.contact.uic60(), gauge=1.435, cant=1 / 40, flange_back=1.360, r0=0.46,
                                y_max=0.010, n=401)
    amps = np.arange(0.5, 7.51, 0.5) * 1e-3
    ref = np.asarray(jr.contact.equivalent_conicity(table, jnp.asarray(amps)))
    rows = [[float(x) for x in line.split()] for line in out.splitlines()
            if re.match(r"^\s+\d+\.\d\s+[-\d.]+\s*$", line)]
    assert len(rows) == amps.size, out
    np.testing.assert_allclose([r[0] for r in rows], amps * 1e3, atol=1e-9)
    np.testing.assert_allclose([r[1] for r in rows], ref, atol=6e-5)       # printed with 4 decimals
    c3 = float(re.search(r"C3 = ([\d.]+)", out).group(1))
    assert abs(c3 - float(jr.contact.nominal_conicity(table))) < 6e-5
    assert "cant 1:40" in out and "converged: True" in out
    assert out.count("(tan γe: equivalent conicity at amplitude A (EN 15302); C3 = tan γe at 3 mm") == 1


def test_critical_speed_command_equals_library_in_kmh():
    """--bracket-kmh 72:1440 is (20, 400) m/s; the printed speed is km/h."""
    out = _run("critical-speed", "--vehicle", "high_speed_car", "--conicity", "0.18", "--bracket-kmh", "72:1440")
    model = _lateral_car(0.18)
    ref = st.critical_speed(model, bracket=(20.0, 400.0))
    assert int(ref.status) == st.CS_NEWTON
    line = next(line for line in out.splitlines() if line.startswith("critical speed"))
    v_kmh, zeta, f = _numbers(line)[:3]
    assert abs(v_kmh - 3.6 * float(ref.speed)) < 0.006, (line, float(ref.speed) * 3.6)
    assert zeta == 0.0 and abs(f - float(ref.frequency)) < 6e-4
    assert str(ref.kind) in line and "converged" in line


def test_rootlocus_command_equals_library():
    out = _run("rootlocus", "--vehicle", "high_speed_car", "--conicity", "0.18", "--speeds-kmh", "100:500:200")
    model = _lateral_car(0.18)
    speeds = np.array([100.0, 300.0, 500.0]) / 3.6
    t = st.thmm(st.root_locus(model, speeds))
    rows = [line.split() for line in out.splitlines() if re.match(r"^\s+\d+\s+[-\d.]+\s+[\d.]+\s+\w+$", line)]
    assert len(rows) == 3, out
    np.testing.assert_allclose([float(r[0]) for r in rows], [100.0, 300.0, 500.0])
    np.testing.assert_allclose([float(r[1]) for r in rows], np.asarray(t["damping_ratio"]), atol=6e-5)
    np.testing.assert_allclose([float(r[2]) for r in rows], np.asarray(t["frequency"]), atol=6e-4)
    assert [r[3] for r in rows] == [str(k) for k in np.asarray(t["kind"])]
    assert "velocity jump" in out


def test_simulate_command_writes_the_library_solution(tmp_path):
    """--speed-kmh 180 is 50 m/s; the .npz holds the same arrays as `simulate` returns."""
    path = tmp_path / "run.npz"
    out = _run("simulate", "--vehicle", "high_speed_car", "--config", "lateral", "--conicity", "0.18",
               "--speed-kmh", "180", "--track", "german-low", "--length", "200", "--t-final", "0.2",
               "--dt-ms", "1", "--out", str(path))
    assert "wrote" in out and path.is_file()
    model = _lateral_car(0.18, name=None)
    trk = jr.track.straight(irregularity=jr.track.irregularity("german-low", 200.0, seed=0))
    sol = jr.simulate(model, trk, 50.0, 0.2, s0=30.0, dt=1e-3)
    got = np.load(path)
    assert int(got["num_steps"]) == 200 == int(sol.num_steps)     # --dt-ms 1: 0.2 s in 1 ms steps
    assert int(got["status"]) == 0 == int(sol.status)
    np.testing.assert_allclose(got["ts"], np.asarray(sol.ts), rtol=0, atol=0)
    np.testing.assert_allclose(got["ys"], np.asarray(sol.ys), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got["wheelset0_y"], np.asarray(sol.signal("wheelset0_y")), rtol=1e-12, atol=1e-15)
    assert float(got["ts"][-1]) == pytest.approx(0.2)
    # the Solution's repr shows its values, for one run and for a batch
    assert repr(sol).startswith(f"Solution(status=0 (success), steps=200, t = 0 … 0.2 s ({got['ts'].size} saves), "
                                f"{model.n_states} states, {len(sol.outputs)} signals, min wheel load=")
    assert f"min wheel load={float(sol.min_wheel_load) / 1e3:.2f} kN)" in repr(sol)
    batch = jax.tree.map(lambda a: jnp.stack([a, a]), sol)
    assert repr(batch).startswith("Solution(2 runs, status=[0, 0] ([success, success]), steps=[200, 200]")


@pytest.fixture
def no_model(monkeypatch):
    """Fail the test if a command builds a model or a contact table (errors must come first)."""
    def boom(*a, **k):
        raise AssertionError("a model was built before the option error")

    monkeypatch.setattr(jr, "VehicleModel", boom)
    monkeypatch.setattr(jr.contact, "geometry", boom)


@pytest.mark.parametrize("args, option, words", [
    (("critical-speed", "--vehicle", "tram"), "--vehicle", "high_speed_car"),
    (("rootlocus", "--speeds-kmh", "fast"), "--speeds-kmh", "start:stop:step"),
    (("rootlocus", "--speeds-kmh", "100:900:0"), "--speeds-kmh", "0-5000 km/h"),
    (("rootlocus", "--speeds-kmh", "100:900"), "--speeds-kmh", "2 field(s)"),
    (("rootlocus", "--speeds-kmh", "900:100:50"), "--speeds-kmh", "e.g. 100:900:50"),
    (("critical-speed", "--bracket-kmh", "900:50"), "--bracket-kmh", "900 km/h must be below hi 50 km/h"),
    (("critical-speed", "--conicity", "0"), "--conicity", "0.005-1"),
    (("critical-speed", "--threshold", "0.7"), "--threshold", "0-0.5"),
    (("conicity", "--cant", "1/0"), "--cant", "1/0"),
    (("conicity", "--gauge", "1.435"), "--gauge", "did you mean --gauge 1435 (mm, not m)?"),
    (("conicity", "--flange-back", "1.36"), "--flange-back", "did you mean --flange-back 1360"),
    (("conicity", "--r0", "0.46"), "--r0", "did you mean --r0 460"),
    (("conicity", "--hollow-depth", "-0.5"), "--hollow-depth", "-0.5 mm is outside 0-5 mm"),
    (("conicity", "--gauge", "abc"), "--gauge", "valid number"),
    (("conicity", "--wheel-file", "/no/such/wheel.prw"), "--wheel-file", "no such file"),
    (("conicity", "--wheel", "p8"), "--wheel", "s1002"),
    (("conicity", "--no-such-option"), "--no-such-option", "No such option"),
    (("simulate", "--speed-kmh", "-5"), "--speed-kmh", "> 0"),
    (("simulate", "--dt-ms", "0"), "--dt-ms", "(0, 50]"),
    (("simulate", "--solver", "rk5"), "--solver", "tsit5"),
    (("simulate", "--track", "bumpy"), "--track", "german-low"),
])
def test_bad_options_are_one_line_usage_errors_before_any_model(args, option, words, no_model):
    res = RUNNER.invoke(app, list(args))
    assert res.exit_code == 2, res.output
    line = res.stderr.strip()
    assert "\n" not in line and line.startswith("jaxrail: error:"), res.stderr
    assert option in line and words in line, line
    assert res.stdout == "" and "Traceback" not in res.output


def test_corrupt_profile_file_is_a_one_line_error(tmp_path, no_model):
    bad = tmp_path / "bad.prw"
    bad.write_text("not a profile\n")
    res = RUNNER.invoke(app, ["conicity", "--wheel-file", str(bad)])
    assert res.exit_code == 2
    assert res.stderr.count("\n") == 1 and "cannot read the wheel profile" in res.stderr and str(bad) in res.stderr


def test_help_shows_the_units():
    """typer's rich markup would swallow "[mm]"; the help prints it."""
    out = _run("conicity", "--help")
    for text in ("track gauge [mm]", "flange-back distance [mm]", "nominal rolling radius [mm]",
                 "hollow-wear depth [mm]"):
        assert text in " ".join(out.split()), out
    out = " ".join(_run("critical-speed", "--help").split())
    assert "search bracket lo:hi [km/h]" in out and "[default: 72:1440]" in out
    out = " ".join(_run("simulate", "--help").split())
    assert "constant speed [km/h]" in out and "[ms]" in out
    out = " ".join(_run("rootlocus", "--help").split())
    assert "THMM (threatening hunting mode" in out and "VJ (velocity jump" in out


def _fake_critical_speed(statuses, calls):
    """Stand-in for `st.critical_speed` returning the given statuses in turn (records each bracket),
    so that the CLI's handling of every status is checked without compiling a search per status."""
    def fake(model, *, threshold, bracket):
        calls.append(tuple(float(b) for b in bracket))
        status = statuses[len(calls) - 1]
        speed = 97.5 if status in (st.CS_NEWTON, st.CS_FALLBACK) else bracket[1 if status == st.CS_NO_CROSSING else 0]
        f64 = jnp.float64
        return st.CriticalSpeed(speed=jnp.asarray(speed, f64), frequency=jnp.asarray(5.25, f64),
                                eigenvalue=jnp.asarray(33j), mode=jnp.ones(3, jnp.complex128),
                                kind_code=jnp.asarray(st.KINDS.index("bogie_hunting")), status=jnp.asarray(status),
                                iterations=jnp.asarray(4), bracket=jnp.asarray(bracket, f64),
                                threshold=jnp.asarray(threshold, f64), residual=jnp.asarray(0.0, f64))
    return fake


def test_critical_speed_widens_a_bracket_without_crossing(monkeypatch):
    calls = []
    monkeypatch.setattr(st, "critical_speed", _fake_critical_speed([st.CS_NO_CROSSING, st.CS_NEWTON], calls))
    res = RUNNER.invoke(app, ["critical-speed", "--conicity", "0.18", "--bracket-kmh", "72:300"])
    assert res.exit_code == 0, res.output
    assert calls == [(20.0, 300 / 3.6), (20.0, 3000 / 3.6)]
    assert "no crossing below 300 km/h: widening the bracket to 72:3000 km/h" in res.stderr
    line = next(x for x in res.stdout.splitlines() if x.startswith("critical speed"))
    assert _numbers(line)[:3] == [351.0, 0.0, 5.25] and "bogie_hunting" in line


@pytest.mark.parametrize("statuses, words", [
    ([st.CS_NO_CROSSING, st.CS_NO_CROSSING], ("no critical speed in 72-3000 km/h", "--threshold", "--conicity")),
    ([st.CS_UNSTABLE_AT_LOWER], ("ζ < 0 already at the lower bracket 72 km/h", "--bracket-kmh 36:1440")),
    ([st.CS_NOT_CONVERGED], ("not converged", "gradient is not printed")),
])
def test_critical_speed_without_crossing_says_what_to_do_and_prints_no_gradient(monkeypatch, statuses, words):
    calls = []
    monkeypatch.setattr(st, "critical_speed", _fake_critical_speed(statuses, calls))
    res = RUNNER.invoke(app, ["critical-speed", "--conicity", "0.18", "--grad"])
    assert res.exit_code == 1, res.output
    assert len(calls) == len(statuses)
    for w in words:
        assert w in res.stdout, res.stdout
    assert "elasticity" not in res.stdout and "dv/dθ" not in res.stdout


def test_result_reprs_show_values():
    r = _fake_critical_speed([st.CS_NEWTON], [])(None, threshold=0.05, bracket=(20.0, 400.0))
    assert repr(r) == ("CriticalSpeed(speed=97.50 m/s = 351.0 km/h, frequency=5.250 Hz, kind=bogie_hunting, "
                       "threshold ζ=0.05, status=0 (converged (Newton on the Hopf system)), iterations=4, "
                       "bracket=[20.00, 400.00] m/s)")
    model = jr.vehicles.single_wheelset()                 # 4 states: a quick compile
    modes = st.modes(model, 30.0)
    text = repr(modes)
    z, f, up = (np.asarray(a) for a in (modes.damping_ratio, modes.frequency, modes.upper))
    i = int(np.flatnonzero(up)[0])
    assert text.startswith(f"Modes(speed=30.00 m/s, {len(modes.states)} states, least damped first:\n"
                           f"    ζ = {z[i]:+.4f}  f = {f[i]:7.3f} Hz  {modes.kind[i]}")
    assert text.count("ζ = ") == int(up.sum())


def test_root_locus_figure_marks_the_thmm_and_explains_marker_size(tmp_path):
    """The CLI's figure: frequency axis up to the reported THMM (22 Hz here, above the old 15 Hz
    cut), black crosses at the table's rows, and a legend giving the speeds of the smallest and
    largest markers."""
    from types import SimpleNamespace

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxrail.cli import _root_locus_figure
    from jaxrail.plot import plot_root_locus

    speeds = np.array([100.0, 500.0, 900.0]) / 3.6
    rl = SimpleNamespace(damping_ratio=np.array([[0.2, 0.1, 0.3], [0.15, 0.05, 0.3], [0.1, -0.01, 0.3]]),
                         frequency=np.array([[1.0, 20.0, 3.0], [1.1, 21.0, 3.0], [1.2, 22.0, 3.0]]),
                         upper=np.ones((3, 3), bool), parameter=speeds, speed=speeds, parameter_name="speed",
                         kind=np.array([["carbody_hunting", "bogie_hunting", "carbody_lateral"]] * 3, dtype=object))
    t = {"damping_ratio": np.array([0.1, 0.05, -0.01]), "frequency": np.array([20.0, 21.0, 22.0])}
    path = tmp_path / "rl.png"
    _root_locus_figure(rl, t, path, "test")
    assert path.stat().st_size > 10_000
    fig, ax = plt.subplots()
    plot_root_locus(rl, ax=ax, f_max=None, mark=(t["damping_ratio"], t["frequency"]))
    labels = ax.get_legend_handles_labels()[1]
    assert "marker size: speed 100 km/h" in labels and "marker size: speed 900 km/h" in labels
    assert any(lb.startswith("THMM (threatening hunting mode") for lb in labels)
    assert "damping thresholds ζ = 0, 0.05" in labels
    assert ax.get_ylim()[1] == pytest.approx(1.15 * 22.0)
    cross = next(c for c in ax.collections if c.get_label().startswith("THMM"))
    np.testing.assert_allclose(cross.get_offsets(), np.c_[t["damping_ratio"], t["frequency"]])
    plt.close(fig)
