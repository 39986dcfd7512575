"""jaxrail.metrics.evaluate on a tiny fake Solution (batch axes in front, time last)."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail  # noqa: F401
import jaxrail.metrics as M

DT = 1 / 400.0
NT = 4000
V, Q0, MB, F0 = 300 / 3.6, 65e3, 2400.0, 3.5


class FakeSolution:
    """What evaluate needs: .ts and .signal(name) -> (*batch, n_t)."""

    def __init__(self, batch=(3, 2), seed=0, names=None):
        rng = np.random.default_rng(seed)
        self.ts = np.arange(NT) * DT
        t = self.ts
        self.calls = []
        names = names or self.standard_names()
        self._data = {}
        amp = rng.uniform(0, 12, batch + (1,))
        for name in names:
            base = rng.normal(0, 1, batch + (NT,))
            hunt = amp * np.sin(2 * np.pi * 5.0 * t) * np.exp(-((t - 5) / 2) ** 2)
            if name.endswith("_Q"):
                x = Q0 + 3e3 * base
            elif "sum_Y" in name or name.endswith("_Y"):
                x = 2e3 * base + 1e3 * hunt
            elif name.startswith("wheelset") and name.endswith("_y"):
                x = 1e-3 * base
            elif name.startswith("frame"):
                x = 0.5 * base + hunt
            else:
                x = 0.3 * base
            self._data[name] = x

    @staticmethod
    def standard_names():
        names = [M.carbody_signal(p, a) for p in ("front", "middle", "rear") for a in ("y", "z")]
        names += [M.frame_signal(i, j) for i in (1, 2) for j in (1, 2)]
        names += [M.wheelset_signal(k, q) for k in range(1, 5) for q in ("sum_Y", "y")]
        names += [M.wheel_signal(k, s, q) for k in range(1, 5) for s in ("left", "right") for q in ("Y", "Q")]
        return names

    def signal(self, name):
        self.calls.append(name)
        return self._data[name]


def spec():
    return M.default_spec(speed=V, static_wheel_load=Q0, bogie_mass=MB, f0=F0)


def test_signal_names():
    assert M.carbody_signal("front", "y") == "carbody_front_ay"
    assert M.frame_signal(2, 1) == "frame2_ay_axle1"
    assert M.wheelset_signal(3, "sum_Y") == "wheelset3_sum_Y" and M.wheelset_signal(3, "y") == "wheelset3_y"
    assert M.wheel_signal(4, "right", "Q") == "wheel4_right_Q"
    with pytest.raises(ValueError):
        M.carbody_signal("roof", "y")
    s = spec()
    used = {n for ix in s.values() for n in ix.signals if n is not None}
    assert used == set(FakeSolution.standard_names())


def test_evaluate_matches_direct_calls():
    sol = FakeSolution()
    out = M.evaluate(sol, spec())
    assert set(out) == set(spec())
    assert out["sperling_lateral_front"].shape == (3, 2)
    assert out["gbt5599"].value.shape == (3, 2) and out["gbt5599"].ap.shape == (3, 2, NT)
    assert 0 < np.mean(np.asarray(out["gbt5599"].passed)) < 1
    assert out["en14363_force"].series.ndim == 3
    assert len(sol.calls) == len(set(sol.calls))  # each signal fetched once
    d = sol._data
    for i, j in ((2, 1),):
        np.testing.assert_allclose(float(out["sperling_vertical_rear"][i, j]),
                                   float(M.sperling(d["carbody_rear_az"][i, j], DT, "vertical")), rtol=1e-12)
        nm = [float(M.nmv(None, d[f"carbody_{p}_ay"][i, j], d[f"carbody_{p}_az"][i, j], DT))
              for p in ("front", "middle", "rear")]
        np.testing.assert_allclose(float(out["nmv_middle"][i, j]), nm[1], rtol=1e-12)
        np.testing.assert_allclose(float(out["comfort_norm"][i, j]), np.sqrt(np.sum(np.square(nm))), rtol=1e-12)
        frames = [d[M.frame_signal(a, b)][i, j] for a in (1, 2) for b in (1, 2)]
        g = [float(M.gbt5599_stability(x, DT).value) for x in frames]
        np.testing.assert_allclose(float(out["gbt5599"].value[i, j]), max(g), rtol=1e-12)
        assert bool(out["gbt5599"].passed[i, j]) == (max(g) < 8.0)
        e = [float(M.en14363_stability(d[M.wheelset_signal(k, "sum_Y")][i, j], DT, speed=V, f0=F0,
                                       static_wheel_load=Q0).value) for k in range(1, 5)]
        np.testing.assert_allclose(float(out["en14363_force"].value[i, j]), max(e), rtol=1e-12)
        np.testing.assert_allclose(float(out["en14363_force"].limit[i, j]), 0.5 * (10e3 + 2 * Q0 / 3))
        yq = [float(M.derailment_coefficient(d[M.wheel_signal(k, s, "Y")][i, j], d[M.wheel_signal(k, s, "Q")][i, j],
                                             DT, speed=V).value) for k in range(1, 5) for s in ("left", "right")]
        np.testing.assert_allclose(float(out["derailment"].value[i, j]), max(yq), rtol=1e-12)
        ya = max(np.max(np.abs(d[M.wheelset_signal(k, "y")][i, j])) for k in range(1, 5))
        np.testing.assert_allclose(float(out["wheelset_y_max"][i, j]), ya, rtol=1e-14)
        np.testing.assert_allclose(float(out["wheelset_lateral_force"].limit[i, j]), 10e3 + 2 * Q0 / 3)


def test_evaluate_unbatched_subset_rename_custom():
    sol = FakeSolution(batch=())
    sub = M.evaluate(sol, spec(), names=["a_high", "track_shift_force"], jit=False)
    assert set(sub) == {"a_high", "track_shift_force"} and sub["a_high"].shape == ()
    renamed = FakeSolution(batch=(2,), names=[n.replace("carbody", "cb") for n in FakeSolution.standard_names()])
    s2 = M.rename_signals(spec(), lambda n: n.replace("carbody", "cb"))
    out = M.evaluate(renamed, s2, names=["sperling_lateral_front"])
    np.testing.assert_allclose(np.asarray(out["sperling_lateral_front"]),
                               [float(M.sperling(renamed._data["cb_front_ay"][b], DT, "lateral")) for b in range(2)],
                               rtol=1e-12)
    custom = {"rms_front": M.Index(lambda x, dt: jnp.sqrt(jnp.mean(x ** 2)), ("carbody_front_ay",))}
    res = M.evaluate(FakeSolution(batch=(4,)), custom)
    assert res["rms_front"].shape == (4,)
    windowed = M.default_spec(speed=V, static_wheel_load=Q0, bogie_mass=MB, f0=F0, sperling_window=5.0)
    w = M.evaluate(sol, windowed, names=["sperling_lateral_rear"])["sperling_lateral_rear"]
    np.testing.assert_allclose(float(w), float(jnp.max(M.sperling(sol._data["carbody_rear_ay"], DT, "lateral",
                                                                  window=5.0))), rtol=1e-12)


def test_evaluate_errors():
    sol = FakeSolution(batch=(2,))
    sol.ts = sol.ts ** 1.01
    with pytest.raises(ValueError, match="uniformly spaced"):
        M.evaluate(sol, spec(), names=["a_high"])
    sol = FakeSolution(batch=(2,))
    sol._data["frame1_ay_axle1"] = sol._data["frame1_ay_axle1"][..., :100]
    with pytest.raises(ValueError, match="last axis"):
        M.evaluate(sol, spec(), names=["a_high"])
    sol = FakeSolution(batch=(2,))
    sol._data["frame1_ay_axle2"] = sol._data["frame1_ay_axle2"][:1]
    with pytest.raises(ValueError, match="batch shape"):
        M.evaluate(sol, spec(), names=["a_high"])
    with pytest.raises(KeyError):
        M.evaluate(FakeSolution(batch=(2,), names=["carbody_front_ay"]), spec(), names=["nmv_front"])


def test_import_is_self_contained():
    """jaxrail.metrics depends only on jax/numpy/equinox and jaxrail's base modules."""
    import ast
    import pathlib

    root = pathlib.Path(M.__file__).parent
    for f in root.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("jaxrail"):
                assert node.module.startswith(("jaxrail.metrics", "jaxrail._")), (f.name, node.module)
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                for m in mods:
                    assert m.split(".")[0] in {"jax", "numpy", "equinox", "jaxtyping", "jaxrail", "math",
                                               "collections", "typing", "__future__"}, (f.name, m)
