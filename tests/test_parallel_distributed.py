"""Populations across processes (issue 25): two local JAX processes on the loopback
address, one CPU device each, gloo collectives, joined by `jaxrail.parallel.initialize`
from the environment (JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID).

The processes run tests/_distributed_worker.py; every spawn has a timeout, so a hang
fails the test instead of stalling the suite.  The one-process references run in this
process (the XLA flags and the compilation cache directory are the same, inherited
through the environment).
"""

from __future__ import annotations

import importlib.util
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxrail.parallel import initialize, plan_chunks, population_map

ROOT = Path(__file__).resolve().parents[1]
WORKER_PATH = Path(__file__).with_name("_distributed_worker.py")
_spec = importlib.util.spec_from_file_location("_distributed_worker", WORKER_PATH)
worker = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(worker)

#: Seconds a spawn may take before it is killed and the test fails (each is 5-50 s on the
#: loaded 2-core machine, mostly start-up and compilation).
SPAWN_TIMEOUT = 150


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(process_id: int, n_processes: int, port: int, **extra) -> dict:
    env = dict(os.environ, JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES=str(n_processes),
               JAX_PROCESS_ID=str(process_id), JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]), **extra)
    flags = [f for f in env.get("XLA_FLAGS", "").split() if "xla_force_host_platform_device_count" not in f]
    env["XLA_FLAGS"] = " ".join(flags)       # one CPU device per process
    return env


def _spawn(scenario: str, n_processes: int, *args, **extra) -> list[subprocess.Popen]:
    port = _free_port()
    return [subprocess.Popen([sys.executable, str(WORKER_PATH), scenario, *map(str, args)],
                             env=_env(i, n_processes, port, **extra), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
            for i in range(n_processes)]


def _wait(procs, timeout: float = SPAWN_TIMEOUT) -> list[tuple[int, str, str, float]]:
    """(return code, stdout, stderr, seconds since this call) of each process; kills them
    all and fails when one outlives ``timeout``."""
    t0 = time.perf_counter()
    out = []
    for p in procs:
        try:
            so, se = p.communicate(timeout=max(1.0, timeout - (time.perf_counter() - t0)))
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            logs = [q.communicate() for q in procs]
            pytest.fail(f"a worker process outlived {timeout} s (hang): {[lg[1][-2000:] for lg in logs]}")
        out.append((p.returncode, so, se, time.perf_counter() - t0))
    return out


def _assert_same(got: dict, ref: dict, tol: float = 1e-12):
    assert sorted(got) == sorted(ref)
    for k in ref:
        a, b = np.asarray(got[k]), np.asarray(ref[k])
        assert a.shape == b.shape and a.dtype == b.dtype, k
        if np.issubdtype(b.dtype, np.floating):
            assert np.array_equal(np.isnan(a), np.isnan(b)), k
            assert float(np.nanmax(np.abs(a - b), initial=0.0)) <= tol, (k, np.nanmax(np.abs(a - b)))
        else:
            np.testing.assert_array_equal(a, b, err_msg=k)


def test_two_processes_equal_one_process(tmp_path):
    """population_map, simulate_batch and critical_speed_batch over 2 processes x 1 device:
    every process returns the whole population, equal to the one-process run; processes
    given their own devices only are refused (in each of them), and a checkpoint refused
    in process 1 only is reported in process 0 as a PeerError naming it."""
    procs = _spawn("equal", 2, tmp_path)
    ref = worker.run_equal()          # meanwhile, in this process (one process)
    res = _wait(procs)
    for i, (rc, so, se, _) in enumerate(res):
        assert rc == 0, se[-3000:]
        assert f"LAYOUT jaxrail: process {i}/2 on " in so and "1 cpu device(s) here" in so and "2 in all" in so
        with np.load(tmp_path / f"equal_{i}.npz") as z:
            _assert_same(dict(z), ref)
        assert "DEVICES-ERROR population_map: the processes were given different devices" in so
        ck_line = [ln for ln in so.splitlines() if ln.startswith("CK-ERROR")][0]
        assert "holds chunk files but no manifest.json" in ck_line
        assert ck_line.startswith(["CK-ERROR PeerError population_map: process 1 of 2 failed: ValueError",
                                   "CK-ERROR ValueError population_map: checkpoint directory"][i])
    assert ref["pm_y"].shape == (worker.CHEAP_N, 3) and ref["pm_status"].tolist() == [0] * 7 + [1] * 4
    assert ref["sim_ys"].shape[0] == 5 and ref["sim_status"].tolist() == [0] * 5
    assert ref["cs_speed"].shape == (5,) and np.all(np.isfinite(ref["cs_speed"]))


def _progress(stderr: str, what: str) -> list[int]:
    """Chunk numbers (1-based) of the progress lines of run "ckrun" that say ``what``."""
    out = []
    for ln in stderr.splitlines():
        if ln.startswith("ckrun") and what in ln:
            out.append(int(ln.split("chunk ", 1)[1].split("/", 1)[0]))
    return out


def test_kill_and_resume_across_processes(tmp_path):
    """A checkpointed run whose process 1 dies mid-run: process 0 keeps its chunks and is
    stopped by JAX's heartbeat check within bounded time; a resume with 2 processes
    evaluates only the missing chunks, one per process; a resume with 1 process after a
    chunk file is deleted evaluates only that chunk; every result equals the plain run."""
    ck = tmp_path / "ck"
    shared, members = worker.cheap_members(worker.CK_N)
    ref = population_map(worker.cheap, shared, members, chunk_size=worker.CK_CHUNK, devices=jax.devices()[:1])

    hb = 12      # seconds; process 0 must finish its three chunks (well under 1 s) before it is stopped
    (rc0, _, se0, t_0), (rc1, _, se1, _) = _wait(_spawn("checkpoint", 2, tmp_path, ck, JAXRAIL_TEST_DIE_IN="1",
                                                        JAXRAIL_TEST_HEARTBEAT=str(hb)))
    assert rc1 == 17 and f"dying at member {worker.DIE_AT}" in se1
    assert rc0 != 0 and ("heartbeat" in se0 or "another task died" in se0), se0[-2000:]
    assert t_0 < 60 + hb
    # round robin over 6 chunks: process 0 evaluates 1, 3, 5 and process 1 2, 4, 6 (1-based);
    # process 1 died inside its second chunk (4)
    assert _progress(se0, "evaluated") == [1, 3, 5] and _progress(se1, "evaluated") == [2]
    assert sorted(p.name for p in ck.glob("chunk_*.npz")) == [f"chunk_{k:05d}.npz" for k in (0, 1, 2, 4)]

    res = _wait(_spawn("checkpoint", 2, tmp_path, ck))
    for i, (rc, _, se, _) in enumerate(res):
        assert rc == 0, se[-3000:]
        assert _progress(se, "loaded") == [1, 2, 3, 5]
        assert _progress(se, "evaluated") == [[4], [6]][i]      # the missing chunks, one per process
        with np.load(tmp_path / f"checkpoint_{i}.npz") as z:
            _assert_same(dict(z), ref, tol=0.0)
    assert len(list(ck.glob("chunk_*.npz"))) == 6

    (ck / "chunk_00002.npz").unlink()
    ((rc, so, se, _),) = _wait(_spawn("checkpoint", 1, tmp_path, ck))
    assert rc == 0, se[-3000:]
    assert "process 0/1" in so
    assert _progress(se, "loaded") == [1, 2, 4, 5, 6] and _progress(se, ", 6/12 members") == [3]
    with np.load(tmp_path / "checkpoint_0.npz") as z:
        _assert_same(dict(z), ref, tol=0.0)


def test_process_that_exits_early_is_reported_by_the_other(tmp_path):
    """Process 1 exits before the population: process 0 raises PeerError naming it within
    seconds (not the heartbeat timeout), and both processes end."""
    (rc0, so0, se0, t0), (rc1, _, se1, _) = _wait(_spawn("early", 2, tmp_path), timeout=120)
    assert rc1 == 3, se1[-2000:]
    assert rc0 == 0, se0[-3000:]
    line = [ln for ln in so0.splitlines() if ln.startswith("PEERERROR")][0]
    seconds, msg = float(line.split()[1]), line.split(maxsplit=2)[2]
    assert seconds < 10.0
    assert "process(es) [1] of 2 exited" in msg and "'start'" in msg


def test_plan_chunks_shares_missing_chunks_round_robin():
    everywhere, source = plan_chunks(6, {0: {0, 1}, 1: {1, 4}}, [0, 1])
    assert everywhere == {1}
    assert source == {0: 0, 4: 1, 2: 0, 3: 1, 5: 0}
    everywhere, source = plan_chunks(5, {0: set(), 1: set(), 2: set()}, [0, 2])   # process 1 holds no device
    assert everywhere == set() and source == {0: 0, 1: 2, 2: 0, 3: 2, 4: 0}
    assert plan_chunks(3, {0: {0, 1, 2}, 1: {0, 1, 2}}, [0, 1]) == ({0, 1, 2}, {})


def test_initialize_alone_is_a_no_op_and_bad_environment_is_named(monkeypatch):
    for v in ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID", "SLURM_JOB_ID",
              "OMPI_COMM_WORLD_SIZE"):
        monkeypatch.delenv(v, raising=False)
    line = initialize(quiet=True)
    assert line.startswith("jaxrail: process 0/1 on ") and f"{len(jax.devices())} in all" in line
    monkeypatch.setenv("JAX_NUM_PROCESSES", "1")
    assert initialize(quiet=True) == line
    monkeypatch.setenv("JAX_NUM_PROCESSES", "two")
    with pytest.raises(ValueError, match="JAX_NUM_PROCESSES must be an integer >= 1, got 'two'"):
        initialize(quiet=True)
    monkeypatch.setenv("JAX_NUM_PROCESSES", "2")
    with pytest.raises(ValueError, match="no coordinator address: set JAX_COORDINATOR_ADDRESS"):
        initialize(quiet=True)
    monkeypatch.setenv("JAX_COORDINATOR_ADDRESS", "127.0.0.1")
    with pytest.raises(ValueError, match="JAX_COORDINATOR_ADDRESS must be 'host:port'"):
        initialize(quiet=True)
    monkeypatch.setenv("JAX_COORDINATOR_ADDRESS", "127.0.0.1:1234")
    with pytest.raises(ValueError, match="no process id: set JAX_PROCESS_ID"):
        initialize(quiet=True)
    monkeypatch.setenv("JAX_PROCESS_ID", "2")
    with pytest.raises(ValueError, match="JAX_PROCESS_ID = 2 must be below the number of processes"):
        initialize(quiet=True)
    monkeypatch.setenv("JAX_PROCESS_ID", "-1")
    with pytest.raises(ValueError, match="JAX_PROCESS_ID must be an integer >= 0"):
        initialize(quiet=True)
    monkeypatch.delenv("JAX_NUM_PROCESSES")
    monkeypatch.setenv("JAX_PROCESS_ID", "0")
    with pytest.raises(ValueError, match="JAX_COORDINATOR_ADDRESS is set .* set JAX_NUM_PROCESSES"):
        initialize(quiet=True)


class _RacingStore:
    """A key-value store in which process 1 publishes its error and then its exit mark
    right after the ``at``-th directory read of process 0 (the order a failing peer
    follows), to replay every interleaving of process 0's polling loop with that peer."""

    def __init__(self, at: int, prefix: str):
        self.at, self.prefix, self.reads, self.kv = at, prefix, 0, {}

    def key_value_set(self, key, value):
        self.kv[key] = value

    def key_value_dir_get(self, key):
        self.reads += 1
        out = [(k, v) for k, v in self.kv.items() if k.startswith(key)]
        if self.reads == self.at:
            self.kv[f"{self.prefix}/error/1"] = "ValueError: bad checkpoint"
            self.kv["jaxrail/exited/1"] = "exited"
        return out


@pytest.mark.parametrize("at", range(1, 8))
def test_a_peer_that_fails_then_exits_is_reported_as_failed_at_any_interleaving(monkeypatch, at):
    """Regression (fresh-clone CI under load): process 0 polled the errors, process 1 then
    published its error and exited, and process 0 reported 'exited' instead of the error.
    The exit marks are now read before the errors."""
    import types

    import jaxrail.parallel as par

    monkeypatch.setattr(jax, "process_index", lambda: 0)
    monkeypatch.setattr(jax, "process_count", lambda: 2)
    holder = types.SimpleNamespace(client=None)
    monkeypatch.setattr(par, "_distributed_state", lambda: holder)
    holder.client = _RacingStore(0, "")
    rv = par._Rendezvous("population_map")
    rv.client = _RacingStore(at, rv.prefix)
    with pytest.raises(par.PeerError, match="process 1 of 2 failed: ValueError: bad checkpoint"):
        rv.exchange("start", "{}")
