"""Contact law of the paper (Eqs. 1-3): spring-dashpot normal force without
tension, tangential spring with history and a Coulomb cap.

Forces are on body a; relative velocity is of a with respect to b at the
contact point. Energies returned are per step [J].
"""
import taichi as ti


@ti.func
def normal_force(kn, eta, delta, vn):
    """Eq. 1: F_n = k_n delta - eta V_12.n, clamped at zero (no tension).
    Returns (F_n [N], damping work dissipated this step per unit dt [W])."""
    fn = kn * delta - eta * vn
    if fn < 0.0:
        fn = 0.0
    # the dashpot's share of the force is fn - kn delta; its power is -(fn - kn delta) vn
    return fn, -(fn - kn * delta) * vn


@ti.func
def carry_history(ft_old, n):
    """Bring the stored tangential force into the current tangent plane,
    keeping its magnitude (SPEC "Contact force")."""
    ft = ft_old - ft_old.dot(n) * n
    m_new2 = ft.norm_sqr()
    if m_new2 > 0.0:
        ft = ft * ti.sqrt(ft_old.norm_sqr() / m_new2)     # one square root, not two
    return ft


@ti.func
def tangential_force(ft_old, n, vt, kt, dt, mu, fn):
    """Eqs. 2-3: F_t^n = F_t^{n-1} - k_t dt V_12t, scaled to mu F_n on slip.

    Returns (F_t [N], energy dissipated this step [J]). The dissipation is
    what the applied force takes from the relative motion and does not store
    in the spring: -F_t.V_12t dt - (|F_t^n|^2 - |F_t^{n-1}|^2) / (2 k_t).
    It is the Coulomb slip loss (plus an O(dt^2) share while sticking)."""
    ft = carry_history(ft_old, n) - kt * dt * vt
    cap = mu * fn
    m2 = ft.norm_sqr()
    if m2 > cap * cap:
        m = ti.sqrt(m2)
        scale = 0.0
        if m > 0.0:
            scale = cap / m
        ft = ft * scale
    loss = -ft.dot(vt) * dt - (ft.norm_sqr() - ft_old.norm_sqr()) / (2.0 * kt)
    return ft, loss


@ti.func
def friction_coefficient(mu_flat, mu_edge, edge_a, edge_b, rule_either: ti.template()):
    """mu_e when both sides touch on their rims (or either, with the EITHER rule),
    else mu_s (SPEC "Edge or flat")."""
    mu = mu_flat
    if ti.static(rule_either):
        if edge_a == 1 or edge_b == 1:
            mu = mu_edge
    else:
        if edge_a == 1 and edge_b == 1:
            mu = mu_edge
    return mu


@ti.func
def sphere_moment(R2, delta, lever):
    """Moment [N m] of a sphere-sphere contact force on the sphere of
    dilation radius R2 [m] about its centre, from the overlap delta [m] and
    lever = n x F_t [N] (n: the normal from the other sphere): its arm
    from the centre to the contact point, the middle of the overlap, is
    -(R2 - delta/2) n for either sphere of the pair (contact_frame)."""
    return -(R2 - 0.5 * delta) * lever
