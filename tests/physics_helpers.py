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
