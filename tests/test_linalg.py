"""jaxrail._linalg (batch-safe LAPACK on XLA:CPU), jaxrail.parallel.population_map and
jaxrail.stability.critical_speed_batch.

References: NumPy/LAPACK results for the same matrices, central finite differences, the
analytic critical speed of the restrained rigid bogie (REFERENCES.md §5.3), and a
single-device run for the sharded path.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail as jr
from jaxrail import _linalg as la
from jaxrail import stability as st
from jaxrail.parallel import leading_size, population_map

RNG = np.random.default_rng(7)
A5 = jnp.asarray(RNG.standard_normal((6, 5, 5)))
B5 = jnp.asarray(RNG.standard_normal((6, 5)))


def test_solve_small_pivoting_and_gradient():
    # needs pivoting (zero leading entry) and a permutation
    P = jnp.array([[0.0, 2.0, 1.0], [1.0, 0.0, 0.0], [3.0, 1.0, 4.0]])
    b = jnp.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(la.solve_small(P, b), np.linalg.solve(np.asarray(P), np.asarray(b)), rtol=1e-13)
    x = jax.vmap(la.solve_small)(A5, B5)
    np.testing.assert_allclose(x, np.linalg.solve(np.asarray(A5), np.asarray(B5)[..., None])[..., 0],
                               rtol=1e-10, atol=1e-12)
    f = lambda a: jnp.sum(la.solve_small(a, B5[0]) ** 2)  # noqa: E731
    g = jax.grad(f)(A5[0])
    eps = 1e-6
    for (i, j) in [(0, 0), (1, 3), (4, 2)]:
        E = jnp.zeros((5, 5)).at[i, j].set(eps)
        fd = (f(A5[0] + E) - f(A5[0] - E)) / (2 * eps)
        assert abs(float(g[i, j]) - float(fd)) <= 1e-6 * max(1.0, abs(float(fd)))
    with pytest.raises(ValueError, match="n <= 8"):
        la.solve_small(jnp.eye(9), jnp.ones(9))


def test_sequential_lapack_equals_batched_and_masks():
    ev = jax.vmap(jax.vmap(la.eigvals))(A5.reshape(2, 3, 5, 5)).reshape(6, 5)
    ref = np.linalg.eigvals(np.asarray(A5))
    for e, r in zip(np.asarray(ev), ref):
        np.testing.assert_allclose(np.sort_complex(e), np.sort_complex(r), rtol=1e-10, atol=1e-12)
    x = jax.vmap(la.solve)(A5, B5)
    np.testing.assert_allclose(x, np.linalg.solve(np.asarray(A5), np.asarray(B5)[..., None])[..., 0], rtol=1e-10)
    lu = jax.vmap(la.lu_factor)(A5)
    y = jax.vmap(lambda l, p, b: la.lu_solve((l, p), b, trans=2))(lu[0], lu[1], B5)
    np.testing.assert_allclose(y, np.linalg.solve(np.swapaxes(np.asarray(A5), 1, 2).conj(),
                                                  np.asarray(B5)[..., None])[..., 0], rtol=1e-10)
    # several right-hand sides per member (m, k)
    Bm = jnp.stack([B5, 2.0 * B5 + 1.0, -B5], axis=-1)
    ym = jax.vmap(lambda l, p, b: la.lu_solve((l, p), b))(lu[0], lu[1], Bm)
    np.testing.assert_allclose(ym, np.linalg.solve(np.asarray(A5), np.asarray(Bm)), rtol=1e-10)
    with pytest.raises(ValueError, match="lu_solve"):
        la.lu_solve((lu[0][0], lu[1][0]), jnp.ones((5, 2, 2)))
    Ainv = jax.vmap(la.inv)(A5)
    np.testing.assert_allclose(Ainv, np.linalg.inv(np.asarray(A5)), rtol=1e-10, atol=1e-12)
    mask = jnp.array([True, False, True, False, True, True])
    xm = jax.vmap(lambda a, b, m: la.solve(a, b, where=m))(A5, B5, mask)
    np.testing.assert_allclose(xm[np.asarray(mask)], np.asarray(x)[np.asarray(mask)], rtol=1e-12)
    assert float(jnp.max(jnp.abs(xm[~np.asarray(mask)]))) == 0.0


def test_modes_eig_gradient_through_sequential_primal():
    # stability.modes.eig: primal from the sequential kernel, eigenvalue tangent wᴴ dA v
    f = lambda a: jnp.sum(jnp.real(st.eig(a)[0]) ** 2 + jnp.imag(st.eig(a)[0]) ** 2)  # noqa: E731
    g = jax.vmap(jax.grad(f))(A5)
    eps = 1e-6
    E = jnp.zeros((5, 5)).at[1, 2].set(eps)
    fd = (f(A5[3] + E) - f(A5[3] - E)) / (2 * eps)
    assert abs(float(g[3, 1, 2]) - float(fd)) <= 1e-6 * max(1.0, abs(float(fd)))


def test_population_map_chunks_and_padding_equal_vmap(monkeypatch):
    fn = lambda shared, m: {"y": shared["a"] * m["x"] ** 2, "s": jnp.sum(m["v"])}  # noqa: E731
    members = {"x": jnp.arange(7.0), "v": jnp.ones((7, 3)) * jnp.arange(7.0)[:, None]}
    out = population_map(fn, {"a": jnp.asarray(2.0)}, members, chunk_size=3)
    np.testing.assert_array_equal(out["y"], 2.0 * np.arange(7.0) ** 2)
    np.testing.assert_array_equal(out["s"], 3.0 * np.arange(7.0))
    assert leading_size(members) == 7
    with pytest.raises(ValueError, match="same leading population axis"):
        leading_size({"x": jnp.ones(3), "y": jnp.ones(4)})
    with pytest.raises(ValueError, match="chunk_size"):
        population_map(fn, {"a": 1.0}, members, chunk_size=0)
    # pad_to_chunk: a population smaller than the chunk runs in the chunk's shape
    import jaxrail.parallel as par

    sizes = []
    run = par._run_vmap
    monkeypatch.setattr(par, "_run_vmap", lambda f, sh, m: (sizes.append(leading_size(m)), run(f, sh, m))[1])
    small = jax.tree.map(lambda x: x[:2], members)
    one = jax.devices()[:1]
    out = population_map(fn, {"a": jnp.asarray(2.0)}, small, chunk_size=5, pad_to_chunk=True, devices=one)
    population_map(fn, {"a": jnp.asarray(2.0)}, small, chunk_size=5, devices=one)
    np.testing.assert_array_equal(out["y"], 2.0 * np.arange(2.0) ** 2)
    assert sizes == [5, 2]


def test_population_map_checkpoint_resumes_an_interrupted_run(tmp_path, monkeypatch):
    """A run interrupted after two of four chunks resumes from its checkpoint: only the
    missing chunks are evaluated, the result equals the uninterrupted run (an equinox
    module with a static field round-trips); a different population in the same directory
    is refused."""
    import equinox as eqx

    import jaxrail.parallel as par

    class Out(eqx.Module):
        speed: jax.Array
        status: jax.Array
        unit: str = eqx.field(static=True)

    fn = lambda shared, m: {"y": shared["a"] * m["x"] ** 2,  # noqa: E731
                            "r": Out(speed=m["x"] + 1.0, status=jnp.int32(3) * m["k"], unit="m/s")}
    members = {"x": jnp.arange(10.0), "k": jnp.arange(10, dtype=jnp.int32)}
    shared = {"a": jnp.asarray(2.0)}
    one = jax.devices()[:1]
    ref = population_map(fn, shared, members, chunk_size=3, devices=one)
    ck = tmp_path / "study"
    evaluated = []
    to_host = par._to_host

    def flaky(tree):
        evaluated.append(1)
        if len(evaluated) == 3:
            raise KeyboardInterrupt("stopped by the user")
        return to_host(tree)

    monkeypatch.setattr(par, "_to_host", flaky)
    with pytest.raises(KeyboardInterrupt):
        population_map(fn, shared, members, chunk_size=3, devices=one, checkpoint=ck)
    assert sorted(p.name for p in ck.glob("chunk_*.npz")) == ["chunk_00000.npz", "chunk_00001.npz"]
    evaluated.clear()
    monkeypatch.setattr(par, "_to_host", lambda t: (evaluated.append(1), to_host(t))[1])
    out = population_map(fn, shared, members, chunk_size=3, devices=one, checkpoint=ck)
    assert len(evaluated) == 2                                   # chunks 3 and 4 only
    for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(ref)):
        np.testing.assert_array_equal(a, b)
        assert a.dtype == b.dtype
    assert isinstance(out["r"], Out) and out["r"].unit == "m/s"
    evaluated.clear()
    again = population_map(fn, shared, members, chunk_size=3, devices=one, checkpoint=ck)
    assert not evaluated                                         # everything loaded
    np.testing.assert_array_equal(again["y"], ref["y"])
    with pytest.raises(ValueError, match="checkpoint directory .* holds a different run"):
        population_map(fn, shared, {"x": members["x"] + 1.0, "k": members["k"]}, chunk_size=3, devices=one,
                       checkpoint=ck)


def test_critical_speed_batch_equals_analytic_and_vmap(tmp_path):
    bogie = jr.vehicles.restrained_bogie()
    kpsi = jnp.linspace(2e6, 2e7, 5)
    where = lambda m: m.kpsi  # noqa: E731
    r = st.critical_speed_batch(bogie, where=where, values=kpsi, bracket=(5.0, 400.0), chunk_size=2)
    assert r.speed.shape == (5,) and np.all(np.isin(r.status, [st.CS_NEWTON, st.CS_FALLBACK]))
    for k, v in zip(np.asarray(kpsi), r.speed):
        m = jr.vehicles.restrained_bogie(kpsi=float(k))
        vc = float(m.analytic_critical_speed())
        assert abs(float(v) - vc) / vc < 1e-9
    with pytest.raises(ValueError, match="where=/values= or stacked_model"):
        st.critical_speed_batch(bogie, bracket=(5.0, 400.0))
    # resumable: a checkpointed run equals it, a repeated one loads it (and another
    # threshold is a different run)
    ck = tmp_path / "cs"
    r1 = st.critical_speed_batch(bogie, where=where, values=kpsi, bracket=(5.0, 400.0), chunk_size=2, checkpoint=ck)
    r2 = st.critical_speed_batch(bogie, where=where, values=kpsi, bracket=(5.0, 400.0), chunk_size=2, checkpoint=ck)
    assert len(list(ck.glob("chunk_*.npz"))) == 3
    for a, b, c in zip(jax.tree.leaves(r), jax.tree.leaves(r1), jax.tree.leaves(r2)):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    with pytest.raises(ValueError, match="different run"):
        st.critical_speed_batch(bogie, where=where, values=kpsi, bracket=(5.0, 400.0), chunk_size=2, checkpoint=ck,
                                threshold=0.05)


def test_two_cpu_devices_batched_eig_and_critical_speed_batch_no_deadlock():
    """Regression: plain batched ``jnp.linalg.eigvals`` under shard_map on 2 CPU devices
    deadlocked (jaxlib ParallelBatchMap, see jaxrail/_linalg.py); the sequential kernel
    and the sharded critical_speed_batch run through and equal the 1-device result."""
    code = textwrap.dedent("""
        import jax, jax.numpy as jnp, numpy as np
        from jax.sharding import NamedSharding, PartitionSpec as P
        import jaxrail as jr
        from jaxrail import _linalg as la, stability as st
        assert len(jax.devices()) == 2, jax.devices()
        mesh = jax.make_mesh((2,), ("b",))
        A = jnp.asarray(np.random.default_rng(0).standard_normal((400, 40, 40)))
        A = jax.device_put(A, NamedSharding(mesh, P("b")))
        f = jax.jit(jax.shard_map(jax.vmap(la.eigvals), mesh=mesh, in_specs=P("b"), out_specs=P("b")))
        for _ in range(3):
            ev = f(A).block_until_ready()
        ref = np.linalg.eigvals(np.asarray(A)[:3])
        d_eig = max(float(np.max(np.abs(np.sort_complex(e) - np.sort_complex(r)))) for e, r in zip(np.asarray(ev)[:3], ref))
        bogie = jr.vehicles.restrained_bogie()
        kpsi = jnp.linspace(2e6, 2e7, 7)
        kw = dict(where=lambda m: m.kpsi, values=kpsi, bracket=(5.0, 400.0))
        sh = st.critical_speed_batch(bogie, chunk_size=4, **kw)
        un = st.critical_speed_batch(bogie, devices=jax.devices()[:1], **kw)
        print("RESULT", d_eig, float(np.max(np.abs(sh.speed - un.speed))), sh.status.tolist())
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")][0].split(maxsplit=3)
    assert float(line[1]) < 1e-10
    assert float(line[2]) <= 1e-12
    assert line[3] == "[0, 0, 0, 0, 0, 0, 0]"


def test_leading_batch_axes_loop_too():
    # an unbatched call on a stack of matrices must not reach the batched LAPACK kernel
    ev = la.eigvals(A5.reshape(2, 3, 5, 5))
    ref = np.linalg.eigvals(np.asarray(A5)).reshape(2, 3, 5)
    np.testing.assert_allclose(np.sort_complex(np.asarray(ev).reshape(6, 5)), np.sort_complex(ref.reshape(6, 5)),
                               rtol=1e-10, atol=1e-12)
    jaxpr = str(jax.make_jaxpr(la.eigvals)(A5))
    assert "custom_vmap" in jaxpr or "scan" in jaxpr or jax.default_backend() != "cpu"
    x = la.solve(A5, B5, where=jnp.arange(6) % 2 == 0)
    ref_x = np.linalg.solve(np.asarray(A5), np.asarray(B5)[..., None])[..., 0]
    np.testing.assert_allclose(np.asarray(x)[::2], ref_x[::2], rtol=1e-10)
    assert float(jnp.max(jnp.abs(x[1::2]))) == 0.0
    with pytest.raises(ValueError, match="batch shape"):
        la.solve(A5, B5[:3])
