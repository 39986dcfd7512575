"""A small composite lateral vehicle for the stability tests, benchmark and notebook
(stand-in until `jaxrail.VehicleModel` is used): 4 wheelsets (y, psi), 2 bogie frames
(y, psi), carbody (y, psi, phi) and a decoupled carbody bounce z; linear creep
(f11, f22), constant conicity; two Maxwell yaw dampers (force states in kN).

Same interface as the library models: ``rhs(t, x, args)``, ``inputs(speed)``, ``layout``,
``equilibrium_state(args)``; every number is an array leaf.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxrail  # noqa: F401
from jaxrail.vehicle import RunInputs, StateLayout

_DEFAULTS = dict(
    mw=1800.0, iw=1100.0, mf=2500.0, if_=3000.0, mc=40000.0, ic_psi=2.0e6, ic_phi=1.0e5,
    r0=0.46, l0=0.7465, conicity=0.18, f11=1.0e7, f22=1.0e7,
    a=1.25, lc=9.0, h=1.0,
    ky_p=1.0e7, kpsi_p=3.0e7, ky_s=4.0e5, cy_s=6.0e4, kpsi_s=4.0e5, k_phi=2.5e6, c_phi=5.0e4,
    c_yd=2.5e5, k_yd=1.0e7, b_yd=1.3, kz=1.6e6, cz=8.0e4,
)


class MiniCar(eqx.Module):
    mw: jax.Array; iw: jax.Array; mf: jax.Array; if_: jax.Array; mc: jax.Array
    ic_psi: jax.Array; ic_phi: jax.Array; r0: jax.Array; l0: jax.Array; conicity: jax.Array
    f11: jax.Array; f22: jax.Array; a: jax.Array; lc: jax.Array; h: jax.Array
    ky_p: jax.Array; kpsi_p: jax.Array; ky_s: jax.Array; cy_s: jax.Array; kpsi_s: jax.Array
    k_phi: jax.Array; c_phi: jax.Array; c_yd: jax.Array; k_yd: jax.Array; b_yd: jax.Array
    kz: jax.Array; cz: jax.Array

    @property
    def layout(self) -> StateLayout:
        coords = [(f"wheelset{i}", d) for i in range(4) for d in ("y", "psi")]
        coords += [(f"frame{j}", d) for j in range(2) for d in ("y", "psi")]
        coords += [("carbody", "y"), ("carbody", "psi"), ("carbody", "phi"), ("carbody", "z")]
        return StateLayout.build(coords, [("yaw_damper0", "force_kN"), ("yaw_damper1", "force_kN")])

    @property
    def n_states(self):
        return self.layout.n_states

    @property
    def state_names(self):
        return self.layout.names

    def inputs(self, speed, track=None):
        return RunInputs(speed=speed, track=track)

    def equilibrium_state(self, args=None):
        return jnp.zeros(self.n_states, jnp.result_type(self.mw))

    def coordinate_inertia(self):
        return jnp.stack([self.mw, self.iw] * 4 + [self.mf, self.if_] * 2 + [self.mc, self.ic_psi, self.ic_phi, self.mc])

    def rhs(self, t, x, args):
        """dx/dt for x = [q (16), q_dot (16), yaw-damper forces (2, kN)]; SI."""
        v = args.speed_at(t) if isinstance(args, RunInputs) else jnp.asarray(args)
        nq = 16
        q, qd, F = x[:nq], x[nq:2 * nq], x[2 * nq:] * 1e3
        yw, pw, ywd, pwd = q[0:8:2], q[1:8:2], qd[0:8:2], qd[1:8:2]
        yf, pf, yfd, pfd = q[8:12:2], q[9:12:2], qd[8:12:2], qd[9:12:2]
        yc, pc, fc, zc = q[12], q[13], q[14], q[15]
        ycd, pcd, fcd, zcd = qd[12], qd[13], qd[14], qd[15]
        bogie = jnp.asarray([0, 0, 1, 1])
        s = jnp.asarray([1.0, -1.0, 1.0, -1.0]) * self.a          # wheelset x offset in its bogie
        L = jnp.asarray([1.0, -1.0]) * self.lc                      # bogie pivot x offset
        # wheelset: creep + primary suspension
        fy_creep = -2 * self.f22 * (ywd / v - pw)
        mz_creep = -2 * self.f11 * self.l0 * (self.l0 * pwd / v + self.conicity * yw / self.r0)
        d_p = yw - yf[bogie] - s * pf[bogie]
        fy_p = -self.ky_p * d_p                                     # on the wheelset
        mz_p = -self.kpsi_p * (pw - pf[bogie])
        yw_dd = (fy_creep + fy_p) / self.mw
        pw_dd = (mz_creep + mz_p) / self.iw
        # secondary suspension (frame <-> carbody at the pivots)
        y_pt = yc + L * pc + self.h * fc
        y_ptd = ycd + L * pcd + self.h * fcd
        fy_s = -self.ky_s * (yf - y_pt) - self.cy_s * (yfd - y_ptd)   # on the frame
        t_s = -self.kpsi_s * (pf - pc) - 2 * self.b_yd * F            # yaw torque on the frame
        fy_on_f = jnp.zeros(2).at[bogie].add(-fy_p)
        mz_on_f = jnp.zeros(2).at[bogie].add(-fy_p * s - mz_p)
        yf_dd = (fy_on_f + fy_s) / self.mf
        pf_dd = (mz_on_f + t_s) / self.if_
        yc_dd = -jnp.sum(fy_s) / self.mc
        pc_dd = (-jnp.sum(fy_s * L) - jnp.sum(t_s)) / self.ic_psi
        fc_dd = (-jnp.sum(fy_s) * self.h - self.k_phi * fc - self.c_phi * fcd) / self.ic_phi
        zc_dd = (-self.kz * zc - self.cz * zcd) / self.mc
        # Maxwell yaw dampers: F' = k (b (psi_f' - psi_c') - F/c)
        Fd = self.k_yd * (self.b_yd * (pfd - pcd) - F / self.c_yd)
        qdd = jnp.concatenate([jnp.stack([yw_dd, pw_dd], 1).reshape(-1), jnp.stack([yf_dd, pf_dd], 1).reshape(-1),
                               jnp.stack([yc_dd, pc_dd, fc_dd, zc_dd])])
        return jnp.concatenate([qd, qdd, Fd * 1e-3])


def mini_car(**overrides) -> MiniCar:
    vals = dict(_DEFAULTS)
    unknown = set(overrides) - set(vals)
    if unknown:
        raise ValueError(f"mini_car: unknown fields {sorted(unknown)}")
    vals.update(overrides)
    return MiniCar(**{k: jnp.asarray(v, jnp.result_type(float)) for k, v in vals.items()})


def test_mini_car_layout_and_lateral_block():
    from jaxrail.stability import lateral_indices, linearize

    car = mini_car()
    assert car.n_states == 34
    A = np.asarray(linearize(car, 50.0))
    idx = lateral_indices(car)
    names = [car.layout.names[i] for i in idx]
    assert "carbody.z" not in names and "carbody.z_dot" not in names and len(idx) == 32
    assert "yaw_damper0.force_kN" in names
    rest = np.setdiff1d(np.arange(34), idx)
    assert np.all(A[np.ix_(idx, rest)] == 0) and np.all(A[np.ix_(rest, idx)] == 0)
    # bounce: 2x2 block with eigenvalues of m z'' + c z' + k z = 0
    lam = np.linalg.eigvals(A[np.ix_(rest, rest)])
    w0 = np.sqrt(1.6e6 / 4e4)
    np.testing.assert_allclose(np.abs(lam), w0, rtol=1e-12)
