"""One process of the two-process tests in tests/test_parallel_distributed.py (and the
reference computations they compare against, imported from there).

    python tests/_distributed_worker.py SCENARIO OUT_DIR [CHECKPOINT_DIR]

The process joins its peers through `jaxrail.parallel.initialize()`, which reads
JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and JAX_PROCESS_ID from the environment (with
JAX_NUM_PROCESSES=1 it runs alone).  Scenarios:

* ``equal``: `population_map` of a cheap function, `simulate_batch` of a single wheelset
  and `critical_speed_batch` of a restrained bogie; every process writes what it got to
  ``OUT_DIR/equal_<process>.npz``; then `population_map` with each process's own
  devices only, which prints ``DEVICES-ERROR <message>``; then one with a checkpoint
  directory per process, process 1's refused (chunk files without a manifest): it prints
  ``CK-ERROR ValueError ...`` and process 0 ``CK-ERROR PeerError ...``.
* ``checkpoint``: `population_map` of the cheap function with ``checkpoint=``, progress
  lines on stderr; the process whose id is in JAXRAIL_TEST_DIE_IN dies (``os._exit``,
  no clean-up) while it evaluates member `DIE_AT`; results in
  ``OUT_DIR/checkpoint_<process>.npz``.
* ``early``: process 1 exits at once (``sys.exit``); process 0 calls `population_map`
  and prints ``PEERERROR <seconds> <message>`` when it is told.
"""

from __future__ import annotations

import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

#: Population of the cheap function: 11 members in chunks of 3 (4 chunks, the last padded).
CHEAP_N, CHEAP_CHUNK = 11, 3
#: Checkpoint run: 12 members in chunks of 2 (6 chunks); member DIE_AT is in chunk 3, the
#: second chunk process 1 evaluates when two processes share the 6 chunks round robin.
CK_N, CK_CHUNK, DIE_AT = 12, 2, 6


def cheap(shared, member):
    """A cheap member function with a status field and a pytree output."""
    y = jnp.sin(member["x"] * shared["a"]) + member["k"] ** 2
    return {"y": y, "sum": jnp.sum(y), "status": (member["k"] > 3.0).astype(jnp.int32)}


def cheap_members(n: int):
    x = jnp.linspace(0.0, 1.0, n * 3).reshape(n, 3)
    return {"a": jnp.asarray(1.7)}, {"x": x, "k": jnp.arange(n, dtype=jnp.float64) * 0.5}


def _die_if_told(k):
    if str(jax.process_index()) == os.environ.get("JAXRAIL_TEST_DIE_IN") and np.any(np.asarray(k) == DIE_AT * 0.5):
        sys.stderr.write(f"worker {jax.process_index()}: dying at member {DIE_AT}\n")
        sys.stderr.flush()
        os._exit(17)
    return np.asarray(k)


def cheap_checkpointed(shared, member):
    """`cheap`, through a host callback that can kill the process (the callback reads the
    environment when it runs, so the run fingerprint is the same in every run)."""
    k = jax.pure_callback(_die_if_told, jax.ShapeDtypeStruct((), jnp.float64), member["k"],
                          vmap_method="broadcast_all")
    return cheap(shared, {"x": member["x"], "k": k})


def run_equal():
    """The three populations of the ``equal`` scenario, flattened into a dict of arrays."""
    import jaxrail as jr
    from jaxrail import stability as st
    from jaxrail.parallel import population_map
    from jaxrail.simulate import simulate_batch

    out = {}
    shared, members = cheap_members(CHEAP_N)
    pm = population_map(cheap, shared, members, chunk_size=CHEAP_CHUNK)
    out.update({f"pm_{k}": v for k, v in pm.items()})
    m = jr.vehicle.single_wheelset()
    sol = simulate_batch(m, None, 50.0, 0.2, x0=jnp.array([0.003, 0.0, 0.0, 0.0]), where=lambda m: m.ky,
                         values=jnp.linspace(0.5e6, 1.5e6, 5), chunk_size=2, outputs=None)
    out.update(sim_ys=sol.ys, sim_ts=sol.ts, sim_status=sol.status, sim_steps=sol.num_steps)
    bogie = jr.vehicles.restrained_bogie()
    cs = st.critical_speed_batch(bogie, where=lambda m: m.kpsi, values=jnp.linspace(2e6, 2e7, 5),
                                 bracket=(5.0, 400.0), chunk_size=2)
    out.update(cs_speed=cs.speed, cs_status=cs.status)
    return out


def run_checkpoint(ck_dir: str):
    from jaxrail.parallel import population_map

    shared, members = cheap_members(CK_N)
    return population_map(cheap_checkpointed, shared, members, chunk_size=CK_CHUNK, checkpoint=ck_dir,
                          progress=True, label="ckrun")


def main(argv):
    from jaxrail.parallel import PeerError, initialize, population_map

    scenario, out_dir = argv[0], argv[1]
    line = initialize(heartbeat_timeout_seconds=int(os.environ.get("JAXRAIL_TEST_HEARTBEAT", "100")),
                      initialization_timeout=60, shutdown_timeout_seconds=30)
    me = jax.process_index()
    print("LAYOUT", line, flush=True)
    if scenario == "equal":
        np.savez(os.path.join(out_dir, f"equal_{me}.npz"), **run_equal())
        shared, members = cheap_members(CHEAP_N)
        try:      # each process's own devices only: refused in every process
            population_map(cheap, shared, members, chunk_size=CHEAP_CHUNK, devices=jax.local_devices())
        except ValueError as e:
            print("DEVICES-ERROR", e, flush=True)
        ck_dir = os.path.join(out_dir, f"ck_{me}")      # process 1's directory holds a stray chunk file
        if me == 1:
            os.makedirs(ck_dir)
            with open(os.path.join(ck_dir, "chunk_00000.npz"), "wb") as f:
                f.write(b"not a chunk")
        try:
            population_map(cheap, shared, members, chunk_size=CHEAP_CHUNK, checkpoint=ck_dir)
        except (ValueError, PeerError) as e:
            print("CK-ERROR", type(e).__name__, e, flush=True)
    elif scenario == "checkpoint":
        np.savez(os.path.join(out_dir, f"checkpoint_{me}.npz"), **run_checkpoint(argv[2]))
    elif scenario == "early":
        if me == 1:
            sys.exit(3)
        shared, members = cheap_members(CHEAP_N)
        t0 = time.perf_counter()
        try:
            population_map(cheap, shared, members, chunk_size=CHEAP_CHUNK)
        except PeerError as e:
            print(f"PEERERROR {time.perf_counter() - t0:.3f} {e}", flush=True)
    else:
        raise SystemExit(f"unknown scenario {scenario!r}")
    print("DONE", me, flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
