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


# x = cos^2 of the angle between the stored tangential force and the new
# normal below which carry_history scales by its series (normal turned by
# less than 0.01 rad in a step); the series' truncation error there is
# below 35/128 x^4 < 3e-17 relative, under the rounding of the exact form
CARRY_SERIES_MAX = 1e-4


@ti.func
def carry_history(ft_old, n):
    """Bring the stored tangential force into the current tangent plane,
    keeping its magnitude (docs/physics.md, "Contact law"): the projection
    p = ft_old - (ft_old.n) n scaled by |ft_old| / |p| = (1 - x)^(-1/2),
    x = (ft_old.n)^2 / |ft_old|^2 (n a unit vector). Where x < CARRY_SERIES_MAX
    (every contact of a settled pack or a drifting cover) the scale is the
    series 1 + x/2 + 3x^2/8 + 5x^3/16; elsewhere sqrt(|ft_old|^2 / |p|^2).
    The series keeps a quotient and a square root, about 30 cycles, off
    the chain of dependent operations that bounds a pair's cost: a settled
    4,000-sphere stage 1 took 0.80-0.81 ms against 0.93-0.94
    (docs/performance.md). The quotient 1 / |ft_old|^2 depends
    on the stored force alone, so it is formed while the geometry is."""
    c = ft_old.dot(n)
    ft = ft_old - c * n
    m_old2 = ft_old.norm_sqr()
    if m_old2 > 0.0:
        x = c * c * (1.0 / m_old2)
        if x < CARRY_SERIES_MAX:
            ft = ft * (1.0 + x * (0.5 + x * (0.375 + x * 0.3125)))
        else:
            m_new2 = ft.norm_sqr()
            if m_new2 > 0.0:
                ft = ft * ti.sqrt(m_old2 / m_new2)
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
    else mu_s (docs/physics.md, "Edge or flat")."""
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
