"""Energy terms of a simulation and the closed balance of stored energy,
dissipation and work (docs/physics.md, "Energy balance")."""
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from .readback import rotate_z


@dataclass(frozen=True)
class EnergyReport:
    """Energy terms at the time of the last force evaluation [J].

    kinetic_translation, kinetic_rotation, potential (gravity, -m g.x),
    buoyancy (hydrostatic, -rho_w g int_sub z dV), elastic_normal
    (k_n delta^2/2), elastic_tangential (|F_t|^2/(2 k_t)): stored terms.
    damping, slip: cumulative dissipation (>= 0); drag_work: cumulative
    signed work of the water drag on the ice (drag both drives and brakes).
    balance_error: |E(t) - E(0) + D(t) - W(t)| / (D(t) + |W|(t) + max KE),
    E the stored total, D the dissipation, W the drag work and |W| the
    sum of its absolute increments (docs/physics.md, "Energy balance").
    elastic_tether: energy stored in stretched tethers (the boom cable);
    exchanged: stored energy brought in by activated bodies minus that taken
    out by deactivated ones (a feed), counted as work in the balance.
    """
    time: float
    kinetic_translation: float
    kinetic_rotation: float
    potential: float
    buoyancy: float
    elastic_normal: float
    elastic_tangential: float
    damping: float
    slip: float
    drag_work: float
    balance_error: float
    elastic_tether: float = 0.0
    exchanged: float = 0.0
    residual: float = 0.0          # E(t) - E(0) + D(t) - W(t) [J], the numerator of balance_error

    @property
    def stored(self) -> float:
        return (self.kinetic_translation + self.kinetic_rotation + self.potential + self.buoyancy
                + self.elastic_normal + self.elastic_tangential + self.elastic_tether)

    @property
    def dissipated(self) -> float:
        return self.damping + self.slip


class Energy:
    """The energy terms and balance (a part of Simulation)."""

    _E_COLS = 18     # columns of _energy_rows

    @ti.kernel
    def _energy_rows(self, out: ti.types.ndarray()):
        """Per body, at the time of the last force evaluation: m|v|^2,
        I.w^2, -m g.x, sum |F_t|^2 and sum delta^2 over its contact slots
        (pairs and static segments; planes if active), its buoyancy
        potential, damping, slip, drag work and |drag work| accumulators,
        active flag, position (3) and orientation (4)."""
        dt = self.dt[None]
        g = self.gravity[None]
        for i in range(self.n):
            v = self.body_v[i] - 0.5 * dt * self.body_a[i]
            x = self.body_x[i] - dt * self.body_v[i]
            w = self.body_w[i] - 0.5 * dt * self.body_alpha[i]
            I = self.body_inertia[i]
            m = self.body_mass[i]
            ft2 = 0.0
            d2 = 0.0
            for k in range(self.pair_count[i]):
                ft2 += self.pair_ft[i, k].norm_sqr()
                d2 += self.pair_delta[i, k] ** 2
            for k in range(self.spair_count[i]):
                ft2 += self.spair_ft[i, k].norm_sqr()
                d2 += self.spair_delta[i, k] ** 2
            if self.body_active[i] == 1:
                for p in range(self.n_planes):
                    ft2 += self.plane_ft[i, p].norm_sqr()
                    d2 += self.plane_delta[i, p] ** 2
            out[i, 0] = m * v.dot(v)
            out[i, 1] = I[0] * w[0] * w[0] + I[1] * w[1] * w[1] + I[2] * w[2] * w[2]
            out[i, 2] = -m * x.dot(g)
            out[i, 3] = ft2
            out[i, 4] = d2
            out[i, 5] = self.body_e_buoy[i]
            out[i, 6] = self.body_e_damp[i]
            out[i, 7] = self.body_e_slip[i]
            out[i, 8] = self.body_e_drag[i]
            out[i, 9] = self.body_e_drag_abs[i]
            out[i, 10] = ti.cast(self.body_active[i], ti.f64)
            for c in ti.static(range(3)):
                out[i, 11 + c] = x[c]
            for c in ti.static(range(4)):
                out[i, 14 + c] = self.body_q[i][c]

    def _energy_terms(self):
        """The energy terms from one kernel pass over the bodies (_energy_rows)."""
        s = self.scene
        r = np.empty((self.n, self._E_COLS), np.float64)
        self._energy_rows(r)
        act = r[:, 10] == 1.0
        e_teth = 0.0
        if self.n_tethers:
            x_all, q = r[:, 11:14], r[:, 14:18]
            ends = []
            for e in range(2):
                b = s.tether_body[:, e]
                p = s.tether_anchor[:, e].copy()
                on = b >= 0
                p[on] = x_all[b[on]] + (s.tether_s[on, e] * s.R1[b[on]])[:, None] * rotate_z(q[b[on]])
                ends.append(p)
            stretch = np.maximum(0.0, np.linalg.norm(ends[1] - ends[0], axis=1) - s.tether_rest)
            e_teth = float(0.5 * np.sum(s.tether_k * stretch ** 2))
        kt = self.kt[None]
        kn = self.kn[None]
        return dict(
            kinetic_translation=float(0.5 * np.sum(r[act, 0])),
            kinetic_rotation=float(0.5 * np.sum(r[act, 1])),
            potential=float(np.sum(r[act, 2])),
            elastic_normal=float(0.5 * kn * np.sum(r[:, 4])),
            elastic_tangential=float(np.sum(r[:, 3]) / (2 * kt)),
            buoyancy=float(np.sum(r[:, 5])),
            damping=float(np.sum(r[:, 6])),
            slip=float(np.sum(r[:, 7])),
            drag_work=float(np.sum(r[:, 8])),
            drag_work_abs=float(np.sum(r[:, 9])),
            elastic_tether=e_teth, exchanged=self._exchanged)

    def energy(self) -> EnergyReport:
        """Energy terms and the balance error (see EnergyReport). Built with
        Numerics.energy_bookkeeping = False, damping, slip, drag_work,
        balance_error and residual are NaN after the first step: they are
        not recorded."""
        if self.step_count == 0:      # nothing evaluated yet: the initial state, no contacts counted
            e = dict(kinetic_translation=float(0.5 * np.sum(self.scene.mass * np.sum(self.scene.v ** 2, 1))),
                     kinetic_rotation=float(0.5 * np.sum(self.scene.inertia * self.scene.w ** 2)),
                     potential=float(-np.sum(self.scene.mass * (self.scene.x @ self.scene.gravity))),
                     elastic_normal=0.0, elastic_tangential=0.0, damping=0.0, slip=0.0)
            return EnergyReport(time=0.0, balance_error=0.0, buoyancy=0.0, drag_work=0.0, **e)
        e = self._energy_terms()
        stored = lambda d: sum(d[k] for k in ("kinetic_translation", "kinetic_rotation", "potential",  # noqa: E731
                                             "buoyancy", "elastic_normal", "elastic_tangential",
                                             "elastic_tether"))
        e0 = self._E0
        diss = e["damping"] + e["slip"] - e0["damping"] - e0["slip"]
        work = e["drag_work"] - e0["drag_work"] + e["exchanged"] - e0["exchanged"]
        work_abs = e["drag_work_abs"] - e0["drag_work_abs"] + abs(e["exchanged"] - e0["exchanged"])
        self._ke_max = max(self._ke_max, e["kinetic_translation"] + e["kinetic_rotation"],
                           e0["kinetic_translation"] + e0["kinetic_rotation"])
        resid = stored(e) - stored(e0) + diss - work
        scale = diss + work_abs + self._ke_max
        err = abs(resid) / scale if scale > 0 else 0.0
        del e["drag_work_abs"]
        if not self.energy_bookkeeping:       # not recorded (Numerics.energy_bookkeeping)
            e.update(damping=math.nan, slip=math.nan, drag_work=math.nan)
            err = resid = math.nan
        return EnergyReport(time=self.time - self.dt[None], balance_error=err, residual=resid, **e)
