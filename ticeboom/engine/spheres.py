"""Stage 1 for a scene of spheres (Simulation.spheres_only): body i's pairs
in three passes (sphere_pairs), in place of the general pair loop of
contacts.body_contacts.
"""
import taichi as ti

from . import contact_law as law
from .contact_point import contact_frame, guard_overlap, predicted_motion, resolve
from .pair_sums import add_pair_sums

vec3 = ti.math.vec3
SPHERE_CHUNK = 8     # slots per round of sphere_pairs' three passes, with local buffers


@ti.func
def sphere_pairs(s: ti.template(), i, hi, keep, xi, vi, wi, R2i, mi, scale, half_inv_kt):
    """Body i's pairs in a scene of spheres (Simulation.spheres_only), as
    the general loop of body_contacts evaluates them, in three passes: the
    normal and overlap of each pair, the law (Eqs. 1-3), then the sums in
    fixed point (add_pair_sums). A pair's law is one long chain of
    dependent operations (distance, normal, relative velocity, forces), and
    the CPU overlaps one pair's chain with the next pair's only where the
    loop is short enough for both to be in flight: on a settled
    4,000-sphere pack one thread's stage 1 took 0.68-0.69 ms in three
    passes, 0.75-0.76 in two (law, then sums) and 0.80-0.82 in one
    (docs/performance.md, "Where a step's time goes").

    The passes hand each other the normal, overlap, force and n x F_t in
    the pair's slot (pair_force, pair_delta, pair_lever), or, where
    Simulation.slot_buffers (runtime.slot_buffers: large scenes), in local
    buffers on the stack for rounds of up to SPHERE_CHUNK slots; then the
    slots get them only where something reads them: the gather of stage 2
    (j >= hi, a partner in a later member's share: motion.gather_forces)
    and the host after a launch's last step (keep = 1). The history F_t
    goes to its slot every step either way, and the run is the same bit for
    bit. From n x F_t the sums and the gather form both moments ((cp - x) x
    F = -(R2 - delta/2) n x F_t for either sphere, contact_frame). Returns
    i's share (f_own, t_own), the damping and slip energies [J] and the
    pairs evaluated."""
    dt = s.dt[None]
    f_own = ti.Vector([0, 0, 0], ti.i64)
    t_own = ti.Vector([0, 0, 0], ti.i64)
    e_damp = 0.0
    e_slip = 0.0
    n_fresh = 0
    cnt = s.pair_count[i]
    if ti.static(s.slot_buffers):
        C = ti.static(SPHERE_CHUNK)
        for c in range((cnt + C - 1) // C):
            k0 = c * C
            m = ti.min(C, cnt - k0)
            jb = ti.Vector.zero(ti.i32, C)
            db = ti.Vector.zero(ti.f64, C)
            nb = ti.Matrix.zero(ti.f64, C, 3)     # the normal, then the force
            lb = ti.Matrix.zero(ti.f64, C, 3)     # n x F_t
            for u in range(m):
                j = s.pair_j[i, k0 + u]
                n, delta, fresh = _sphere_normal(s, i, j, xi, R2i)
                n_fresh += fresh
                jb[u] = j
                db[u] = delta
                for d in ti.static(range(3)):
                    nb[u, d] = n[d]
            for u in range(m):
                k = k0 + u
                j = jb[u]
                f, lever, delta, p_damp, slip = _sphere_law(s, i, k, j, db[u], ti.Vector([nb[u, 0], nb[u, 1], nb[u, 2]]),
                                                            False, xi, vi, wi, R2i, mi, half_inv_kt)
                if keep == 1 or j >= hi:
                    s.pair_force[i, k] = f
                    s.pair_lever[i, k] = lever
                    s.pair_delta[i, k] = delta
                db[u] = delta
                for d in ti.static(range(3)):
                    nb[u, d] = f[d]
                    lb[u, d] = lever[d]
                e_damp += p_damp * dt
                e_slip += slip
            for u in range(m):
                if db[u] > 0.0:                               # (apart, the pair adds zeros)
                    f_own, t_own = _sphere_sums(s, jb[u], hi, scale, db[u], ti.Vector([nb[u, 0], nb[u, 1], nb[u, 2]]),
                                                ti.Vector([lb[u, 0], lb[u, 1], lb[u, 2]]), R2i, f_own, t_own)
    else:
        for k in range(cnt):
            n, delta, fresh = _sphere_normal(s, i, s.pair_j[i, k], xi, R2i)
            n_fresh += fresh
            s.pair_force[i, k] = n
            s.pair_delta[i, k] = delta
        for k in range(cnt):
            f, lever, delta, p_damp, slip = _sphere_law(s, i, k, 0, s.pair_delta[i, k], vec3(0.0), True,
                                                        xi, vi, wi, R2i, mi, half_inv_kt)
            s.pair_force[i, k] = f
            s.pair_lever[i, k] = lever
            s.pair_delta[i, k] = delta
            e_damp += p_damp * dt
            e_slip += slip
        for k in range(cnt):
            delta = s.pair_delta[i, k]
            if delta > 0.0:                               # (apart, the pair adds zeros)
                f_own, t_own = _sphere_sums(s, s.pair_j[i, k], hi, scale, delta, s.pair_force[i, k], s.pair_lever[i, k],
                                            R2i, f_own, t_own)
    return f_own, t_own, e_damp, e_slip, n_fresh


@ti.func
def _sphere_normal(s: ti.template(), i, j, xi, R2i):
    """sphere_pairs' first pass for the pair (i, j): the normal n (from j
    to i) and overlap delta [m] where the spheres may touch (else zeros),
    and 1 if they may."""
    xj = s.body_x[j]
    reach = R2i + s.body_R2[j]
    n = vec3(0.0)
    delta = 0.0
    fresh = 0
    if (xj - xi).norm_sqr() < reach * reach:   # neighbours.may_touch
        fresh = 1
        n, delta, cp = contact_frame(xi, xj, R2i, s.body_R2[j], xi - xj, 0, xi, 0.0, 0.0, 1.0)
        guard_overlap(s, i, delta, reach)
    return n, delta, fresh


@ti.func
def _sphere_law(s: ti.template(), i, k, j, delta, n, from_slot: ti.template(), xi, vi, wi, R2i, mi, half_inv_kt):
    """sphere_pairs' second pass for slot k of body i (partner j, overlap
    delta [m], normal n; from_slot: j and n read from the slot, where the
    first pass left them, only if the pair touches): the law of Eqs. 1-3
    (resolve), the new history F_t stored in the slot. Returns the force
    on i [N], n x F_t [N], the overlap (0 if apart), the damping power [W]
    and the slip energy [J]."""
    ft_old = s.pair_ft[i, k]
    f = vec3(0.0)
    ft = vec3(0.0)
    lever = vec3(0.0)
    p_damp = 0.0
    slip = ft_old.norm_sqr() * half_inv_kt        # released if the pair is apart
    d = delta
    if d > 0.0:
        if ti.static(from_slot):
            j = s.pair_j[i, k]
            n = s.pair_force[i, k]
        vj, wj = predicted_motion(s, j)
        mj = s.body_material[j]
        touching, f, d, ft, p_damp, slip = resolve(
            s, n, d, xi - (R2i - 0.5 * d) * n, xi, vi, wi, s.body_x[j], vj, wj,
            ft_old, s.mu_flat[mi, mj], s.mu_edge[mi, mj], 1, 1)
        lever = n.cross(ft)
    else:
        d = 0.0
    s.pair_ft[i, k] = ft
    return f, lever, d, p_damp, slip


@ti.func
def _sphere_sums(s: ti.template(), j, hi, scale, delta, f, lever, R2i, f_own, t_own):
    """sphere_pairs' third pass for a touching pair: its force and both
    moments into the fixed-point sums (add_pair_sums)."""
    return add_pair_sums(s, j, hi, scale, f, law.sphere_moment(R2i, delta, lever),
                         law.sphere_moment(s.body_R2[j], delta, lever), f_own, t_own)
