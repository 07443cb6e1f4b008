"""Small builders shared by the physics tests."""
import numpy as np

import ticeboom as tb

R1, R2 = 0.0625, 0.0075


def builder(dt=1e-3, eta=5.15, kn=2000.0, gravity=(0, 0, 0), mu_ice=(0.35, 0.9), mu_wall=0.1,
            edge_rule=tb.EdgeRule.BOTH, **num):
    sb = tb.SceneBuilder(contact=tb.ContactParams(kn=kn, eta=eta, edge_rule=edge_rule),
                         numerics=tb.Numerics(dt=dt, **num), gravity=gravity)
    sb.add_material("ice", 920.0)
    sb.add_material("wall")
    sb.set_friction("ice", "ice", mu_ice[0], mu_edge=mu_ice[1])
    sb.set_friction("ice", "wall", mu_wall)
    return sb


def tilt_q(angle, axis=(1.0, 0.0, 0.0)):
    """Quaternion of a rotation by angle [rad] about axis."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.array([np.cos(angle / 2), *(np.sin(angle / 2) * a)])


def linear_spring_dashpot(m_eff, kn, eta):
    """Closed form of m x'' + eta x' + k x = 0 allowed to go tensile:
    zeta = eta / (2 sqrt(k m)), e = exp(-zeta pi / sqrt(1 - zeta^2)), t_c = pi / w_d."""
    zeta = eta / (2 * np.sqrt(kn * m_eff))
    wd = np.sqrt(kn / m_eff) * np.sqrt(1 - zeta**2)
    return zeta, np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), np.pi / wd


def clamped_spring_dashpot(m_eff, kn, eta, v0=0.1):
    """Same ODE with F = max(0, k x + eta x') (no tension), integrated finely
    (independent of the engine): returns (restitution, contact duration)."""
    from scipy.integrate import solve_ivp

    def rhs(t, y):
        return [y[1], -max(0.0, kn * y[0] + eta * y[1]) / m_eff]

    def end(t, y):
        return kn * y[0] + eta * y[1] if t > 1e-6 else 1.0
    end.terminal, end.direction = True, -1
    sol = solve_ivp(rhs, (0, 1.0), [0.0, v0], events=end, rtol=1e-11, atol=1e-14, max_step=1e-5)
    return -sol.y_events[0][0][1] / v0, sol.t_events[0][0]


# A 4 m flume, 0.6 m wide, two logs, a few dozen floes: the scene of the
# reliability and sweep tests (each changes a few keys).
TINY_FLUME = {
    "name": "tiny", "seed": 3,
    "channel": {"length": 4.0, "width": 0.6, "boom_x": 3.3, "barrier_upstream": 0.8, "cover_upstream": 2.6},
    "water": {"cd1": 0.03, "vw1": 0.14, "cd2": 0.05, "vw2": 0.15},
    "ice": {"max_floes": 120},
    "boom": {"segments": 2, "sag": 0.2},
    "feed": {"start": "prefill"},
    "run": {"phase1_max": 3.0, "phase2_max": 3.0, "rest_speed": 0.003, "rest_hold": 0.5, "average": 0.5,
            "settle": 0.3},
    "numerics": {"skin": 0.008},
    "output": {"snapshot_interval": 1.0, "probes": 50, "checkpoint_interval": 1.0},
}


def tiny_flume_toml(**changes) -> str:
    """TINY_FLUME as scene-file text, with changes {"table.key": value} or {"key": value}."""
    import json
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in TINY_FLUME.items()}
    for key, value in changes.items():
        table, _, name = key.rpartition(".")
        (d.setdefault(table, {}) if table else d)[name] = value
    lines = [f"{k} = {json.dumps(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for table, values in d.items():
        if isinstance(values, dict):
            lines.append(f"[{table}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def counting_clock(monkeypatch):
    """Make the flume run's wall clock read 0, 1, 2, ... s, one second a
    reading, so that a `wall_limit` stops a run after the same row on any
    machine (a real clock stops a tiny run at a row that depends on the
    machine's speed, or not at all on a fast one)."""
    import types
    calls = iter(range(10**9))
    monkeypatch.setattr("ticeboom.flume.run.time", types.SimpleNamespace(perf_counter=lambda: float(next(calls))))
