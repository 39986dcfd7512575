"""Every README snippet and README command line runs and prints meaningful values.

The Python blocks of README.md are executed in order in one namespace (they build on each
other), at a small size: each size substitution below must match the README text, so the
test breaks when the README changes.  The bash block of the "Command line" section is run
line by line through typer's CliRunner (also at a small size), each command's printed
numbers checked against the library.  Cost: the README's own compilations, once.
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import jaxrail as jr
from jaxrail import stability as st
from jaxrail.cli import app

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()

# snippet index -> [(README text, small-size replacement)]
SMALL = {
    0: [("jax.numpy.linspace(0, 1.2e-3, 1000)", "jax.numpy.linspace(0, 1.2e-3, 4)")],
    2: [('length=2000.0, seed=0)', 'length=300.0, seed=0)'), ("300 / 3.6, 5.0)", "300 / 3.6, 0.1)")],
    3: [("population=200, generations=12", "population=8, generations=2"),
        ("population=200, iterations=12", "population=8, iterations=2"),
        ("space.sample(jax.random.key(1), 400)", "space.sample(jax.random.key(1), 8)")],
    4: [("speeds, 10.0, stacked_model", "speeds, 0.6, stacked_model")],
}
CLI_SMALL = [("100:900:50", "100:900:400"), ("--length 2000", "--length 300 --t-final 0.1"),
             ("jaxrail/data/", f"{ROOT}/jaxrail/data/")]


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README, flags=re.S)


def _small(i: int, code: str) -> str:
    for old, new in SMALL.get(i, []):
        assert old in code, f"README snippet {i} no longer contains {old!r}"
        code = code.replace(old, new)
    return code


@pytest.fixture(scope="module")
def executed():
    """(namespace after each snippet, printed lines per snippet) of every README Python block."""
    blocks = _python_blocks()
    assert len(blocks) == 5, "README has another number of Python snippets: update SMALL"
    ns: dict = {}
    after, printed = [], []
    for i, code in enumerate(blocks):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            exec(compile(_small(i, code), f"README.md snippet {i}", "exec"), ns)
        printed.append(buf.getvalue().splitlines())
        after.append(dict(ns))             # names as snippet i left them (later snippets reuse A, sol, ...)
    return after, printed


def test_contact_snippet(executed):
    ns = executed[0][0]
    _, printed = executed
    assert printed[0][0] in jr.contact.CONICITY_CLASSES
    assert 0.05 < float(ns["lam3"]) < 0.4
    assert printed[0][0] == jr.contact.characterise(ns["table"]).class_name
    grad = float(printed[0][1])
    assert np.isfinite(grad) and grad != 0.0                    # dC3/d(depth) [1/m]
    assert np.asarray(ns["tables"].y).shape[0] == 4              # the vmapped worn variants


def test_vehicle_snippet(executed):
    ns = executed[0][1]
    _, printed = executed
    assert printed[1] == ["52 ('wheelset0.y', 'wheelset0.psi', 'wheelset0.z', 'wheelset0.phi')"] or \
        printed[1][0].startswith("52 ('wheelset0.y', 'wheelset0.psi'")
    A = np.asarray(ns["A"])
    assert A.shape == (52, 52) and np.isfinite(A).all() and np.abs(A).max() > 0
    assert float(ns["faster"].params.yaw_damper.damper.damping) == 2.5e6


def test_stability_and_time_domain_snippet(executed):
    ns = executed[0][2]
    _, printed = executed
    modes, vc, sol = ns["modes"], ns["vc"], ns["sol"]
    text = "\n".join(printed[2])
    assert text.startswith(f"Modes(speed={300 / 3.6:.2f} m/s, {len(modes.states)} states, least damped first:")
    z0 = float(np.asarray(modes.damping_ratio)[np.asarray(modes.upper)][0])
    assert f"ζ = {z0:+.4f}" in text
    assert bool(vc.converged) and 20.0 < float(vc.speed) < 400.0
    assert f"CriticalSpeed(speed={float(vc.speed):.2f} m/s = {float(vc.speed) * 3.6:.1f} km/h" in text
    assert f"frequency={float(vc.frequency):.3f} Hz" in text and "status=0 (converged" in text
    assert int(sol.status) == 0 and int(sol.num_steps) == 50           # 0.1 s in the 2 ms default steps
    assert np.isfinite(float(ns["W"])) and float(ns["W"]) > 0
    assert (f"Solution(status=0 (success), steps=50, t = 0 … 0.1 s ({np.asarray(sol.ts).size} saves), "
            f"{model_states(ns)} states") in text


def model_states(ns) -> int:
    return ns["model"].n_states


def test_design_snippet(executed):
    ns = executed[0][3]
    _, _ = executed
    F = np.asarray(ns["res"].pareto_objectives)
    assert F.ndim == 2 and F.shape[1] == 2 and F.shape[0] >= 1 and np.isfinite(F).all()
    assert (F < 0).all()                                          # -ζ: both conditions damped
    assert ns["hypervolume"](F, ns["ref"]) > 0
    assert np.isfinite(float(ns["gsa"].q2))
    S = np.asarray(ns["gsa"].first_order)
    assert S.shape == (2,) and np.isfinite(S).all()


def test_population_snippet(executed):
    ns = executed[0][4]
    _, _ = executed
    sol = ns["sol"]
    assert np.asarray(sol.status).shape == (8,) and (np.asarray(sol.status) == 0).all()
    for k in ("W", "A", "HWI"):
        v = np.asarray(ns[k])
        assert v.shape == (8,) and np.isfinite(v).all(), k
    assert (np.asarray(ns["W"]) > 0).all() and (np.asarray(ns["A"]) > 0).all()


# ----------------------------------------------------------------------------- README command lines
def _cli_lines() -> list[list[str]]:
    block = README[README.index("Command line (mm and km/h"):]
    block = re.search(r"```bash\n(.*?)```", block, flags=re.S).group(1)
    lines = []
    for line in block.strip().splitlines():
        for old, new in CLI_SMALL:
            line = line.replace(old, new)
        words = shlex.split(line)
        assert words[0] == "jaxrail"
        lines.append(words[1:])
    return lines


CLI = _cli_lines()


def _command(name: str) -> list[str]:
    return next(a for a in CLI if a and a[0] == name and (name != "conicity" or "--wheel" in a))


def _invoke(args, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, (res.output, res.exception)
    assert "compilation cache:" in res.stderr
    return res.stdout


def test_readme_has_the_commands_tested_here():
    assert [a[0] if a else "--help" for a in CLI] == ["conicity", "conicity", "rootlocus", "critical-speed",
                                                       "simulate", "--help"]


def _c3(out: str) -> float:
    return float(re.search(r"C3 = ([\d.]+)", out).group(1))


def test_readme_conicity_command(tmp_path, monkeypatch):
    out = _invoke(CLI[0], tmp_path, monkeypatch)
    wheel = jr.contact.hollow_wear(jr.contact.s1002(), 0.6e-3, 0.040, 0.003)
    table = jr.contact.geometry(wheel, jr.contact.uic60(), gauge=1.435, cant=1 / 40, flange_back=1.360, r0=0.46,
                                y_max=0.010, n=401)
    assert abs(_c3(out) - float(jr.contact.nominal_conicity(table))) < 6e-5
    assert "gauge 1435.0 mm, hollow wear 0.6 mm deep" in out and (tmp_path / "out.png").stat().st_size > 10_000


def test_readme_conicity_command_with_profile_files(tmp_path, monkeypatch):
    out = _invoke(CLI[1], tmp_path, monkeypatch)
    w = jr.contact.load_profile(ROOT / "jaxrail/data/profiles/MBench_S1002_v3.prw", kind="wheel")
    r = jr.contact.load_profile(ROOT / "jaxrail/data/profiles/MBench_UIC60_v3.prr", kind="rail")
    table = jr.contact.geometry(w, r, gauge=1.435, cant=1 / 40, flange_back=1.360, r0=0.46, y_max=0.010, n=401)
    assert abs(_c3(out) - float(jr.contact.nominal_conicity(table))) < 6e-5
    assert "converged: True" in out


def _lateral(lam):
    p = jr.vehicles.high_speed_car()
    table = jr.contact.ContactTable.from_conicity(lam, r0=float(p.wheelset.radius), name="linear conicity")
    return jr.VehicleModel(p, table, config="lateral")


def test_readme_rootlocus_command(tmp_path, monkeypatch):
    out = _invoke(CLI[2], tmp_path, monkeypatch)
    t = st.thmm(st.root_locus(_lateral(0.18), np.array([100.0, 500.0, 900.0]) / 3.6))
    rows = [line.split() for line in out.splitlines() if re.match(r"^\s+\d+\s+[-\d.]+\s+[\d.]+\s+\w+$", line)]
    np.testing.assert_allclose([float(r[0]) for r in rows], [100.0, 500.0, 900.0])
    np.testing.assert_allclose([float(r[1]) for r in rows], t["damping_ratio"], atol=6e-5)
    np.testing.assert_allclose([float(r[2]) for r in rows], t["frequency"], atol=6e-4)
    assert "THMM: threatening hunting mode" in out and "velocity jump VJ" in out
    assert (tmp_path / "rl.png").stat().st_size > 10_000


def test_readme_critical_speed_command_with_gradient(tmp_path, monkeypatch):
    out = _invoke(CLI[3], tmp_path, monkeypatch)
    ref = st.critical_speed(_lateral(0.18), bracket=(20.0, 400.0))
    assert bool(ref.converged)
    line = next(x for x in out.splitlines() if x.startswith("critical speed"))
    assert abs(float(line.split()[3]) - float(ref.speed) * 3.6) < 0.006
    rows = [x.split() for x in out.splitlines() if x.startswith(".")]
    assert len(rows) == 10                                        # --top 10
    e = np.array([float(r[2]) for r in rows])
    assert (np.abs(e) > 0).all() and (np.diff(np.abs(e)) <= 1e-12).all()   # ranked by |elasticity|


def test_readme_simulate_command(tmp_path, monkeypatch):
    out = _invoke(CLI[4], tmp_path, monkeypatch)
    got = np.load(tmp_path / "run.npz")
    assert int(got["status"]) == 0 and int(got["num_steps"]) == 50       # 0.1 s in 2 ms steps
    assert "high_speed_car at 350 km/h on german-low, 0.10 s: success (50 steps)" in out
    rms = float(re.search(r"rms_carbody_front_ay\s+([\d.]+)", out).group(1))
    assert abs(rms - float(np.sqrt(np.mean(got["carbody_front_ay"] ** 2)))) < 6e-5


def test_readme_help_command():
    res = CliRunner().invoke(app, CLI[5])
    assert res.exit_code == 0
    for name in ("conicity", "rootlocus", "critical-speed", "simulate", "demo"):
        assert name in res.output
    assert "mm and km/h" in res.output
