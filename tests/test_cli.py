"""The ``jaxrail`` command line (typer's CliRunner, in process).

Each command is checked against the library functions it wraps, called here directly with
the SI values the command should derive from its mm / km/h options: the reference is the
library, the subject is the CLI's parsing, unit conversion and wiring.  Bad options exit
with a usage error that names the option.  Cost: one compilation per command (the
reference calls reuse it in the same process).
"""

from __future__ import annotations

import re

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
    """--cant 1/40, --hollow-depth/-centre in mm → hollow_wear(s1002, 0.6e-3, 0.040, 0.003)."""
    out = _run("conicity", "--wheel", "s1002", "--rail", "uic60", "--cant", "1/40", "--gauge", "1.435",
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


@pytest.mark.parametrize("args, option", [
    (("critical-speed", "--vehicle", "tram"), "vehicle"),
    (("rootlocus", "--speeds-kmh", "fast"), "fast"),
    (("conicity", "--cant", "1/0"), "1/0"),
    (("simulate", "--speed-kmh", "-5"), "--speed-kmh"),
    (("simulate", "--dt-ms", "0"), "--dt-ms"),
])
def test_bad_options_are_usage_errors_naming_the_option(args, option):
    res = RUNNER.invoke(app, list(args))
    assert res.exit_code == 2, res.output
    assert option in res.output
