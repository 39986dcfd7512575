"""jaxrail's persistent compilation cache (jaxrail/_config.py).

The folder rules are checked as a pure function; the cache itself in fresh processes: a
first process compiles and writes entries under ``$XDG_CACHE_HOME/jaxrail/xla`` (the
library's default, no JAX_COMPILATION_CACHE_DIR), a second one reads them and gives
bitwise the same numbers without writing any, and a third with another XLA flag (part of
JAX's cache key) writes new entries instead of reusing the old ones.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from jaxrail._config import cache_line, default_cache_dir

ROOT = Path(__file__).resolve().parents[1]

# A lateral high-speed car on a linear table: its rhs compiles in about a second, and the
# minimum compile time is set to 0 so that every program is written.  The short simulation
# checks that `simulate`'s program is written too (JAX skips programs with host callbacks,
# which diffrax's argument checks were before jaxrail._host_free).
_PROGRAM = r"""
import json, sys
import jax, jax.numpy as jnp
import jaxrail as jr
from jaxrail._config import cache_dir
p = jr.vehicles.high_speed_car()
m = jr.VehicleModel(p, jr.contact.ContactTable.from_conicity(0.18, r0=float(p.wheelset.radius)), config="lateral")
args = m.inputs(300 / 3.6)
x = jnp.linspace(-1e-3, 1e-3, m.n_states)
f = jax.jit(lambda x: m.rhs(0.0, x, args))
sol = jr.simulate(m, None, 300 / 3.6, 0.05, x0=x, saveat=0.01)
print(json.dumps({"cache_dir": cache_dir(), "rhs": f(x).tobytes().hex(),
                  "simulate": b"".join([sol.ys.tobytes()] + [v.tobytes() for _, v in sorted(sol.outputs.items())]).hex(),
                  "min_s": jax.config.jax_persistent_cache_min_compile_time_secs}))
"""

# For the folder checks: one small jitted program (written, as the minimum compile time is 0).
_TINY = r"""
import json
import jax, jax.numpy as jnp
import jaxrail
from jaxrail._config import cache_dir
x = jnp.linspace(0.0, 1.0, 8)
print(json.dumps({"cache_dir": cache_dir(), "rhs": jax.jit(lambda x: jnp.sin(x) @ x)(x).tobytes().hex()}))
"""


def test_default_cache_dir_follows_xdg_and_the_two_variables(tmp_path):
    home = Path.home()
    assert default_cache_dir({}) == home / ".cache" / "jaxrail" / "xla"
    assert default_cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "jaxrail" / "xla"
    assert default_cache_dir({"XDG_CACHE_HOME": str(tmp_path), "JAXRAIL_CACHE_DIR": "/x/y"}) == Path("/x/y")
    for off in ("0", "false", "off", "no"):
        assert default_cache_dir({"JAXRAIL_CACHE": off, "JAXRAIL_CACHE_DIR": "/x/y"}) is None
    assert default_cache_dir({"JAXRAIL_CACHE": "1"}) == home / ".cache" / "jaxrail" / "xla"


def test_cache_line_names_the_folder_and_the_variables():
    line = cache_line()
    assert os.environ["JAX_COMPILATION_CACHE_DIR"] in line       # the suite's own folder (conftest.py)
    assert "JAXRAIL_CACHE_DIR" in line and "JAXRAIL_CACHE=0" in line


def _fresh_process(env_extra: dict, tmp_path: Path, program: str = _PROGRAM) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "JAXRAIL_CACHE_DIR")}
    env.update({"PYTHONPATH": str(ROOT), "XDG_CACHE_HOME": str(tmp_path / "xdg"),
                "JAXRAIL_CACHE_MIN_COMPILE_S": "0", **env_extra})
    res = subprocess.run([sys.executable, "-c", program], env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def _entries(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()} if folder.is_dir() else set()


def test_cached_program_is_bitwise_identical_and_another_flag_is_not_reused(tmp_path):
    folder = tmp_path / "xdg" / "jaxrail" / "xla"
    flags = os.environ.get("XLA_FLAGS", "")
    first = _fresh_process({}, tmp_path)
    assert first["cache_dir"] == str(folder) and first["min_s"] == 0.0
    written = _entries(folder)
    assert len(written) >= 1                                     # the rhs (and its helpers) were written
    assert any(name.startswith("jit__solve-") for name in written)   # the simulation program too
    second = _fresh_process({}, tmp_path)
    assert second["rhs"] == first["rhs"]                         # bitwise the same float64 bytes
    assert second["simulate"] == first["simulate"]
    assert _entries(folder) == written                           # read, nothing compiled again
    other = flags.replace("--xla_backend_optimization_level=1", "") + " --xla_backend_optimization_level=0"
    third = _fresh_process({"XLA_FLAGS": other.strip()}, tmp_path)
    assert len(_entries(folder) - written) >= 1                  # another flag: new entries, not the old ones
    assert third["cache_dir"] == str(folder)


def test_jaxrail_cache_0_turns_the_cache_off(tmp_path):
    out = _fresh_process({"JAXRAIL_CACHE": "0"}, tmp_path, _TINY)
    assert out["cache_dir"] is None
    assert not (tmp_path / "xdg" / "jaxrail").exists()


def test_jaxrail_cache_dir_moves_it(tmp_path):
    out = _fresh_process({"JAXRAIL_CACHE_DIR": str(tmp_path / "elsewhere")}, tmp_path, _TINY)
    assert out["cache_dir"] == str(tmp_path / "elsewhere") and len(_entries(tmp_path / "elsewhere")) >= 1
    assert not (tmp_path / "xdg" / "jaxrail").exists()
