"""One contact of stage 1, from the closest core points to the force: the
bodies' motion at the force time, the face blend, the normal, overlap and
contact point, the overlap guard, and the contact law (Eqs. 1-3,
contact_law) applied there (resolve). Used by every kind of contact
(contacts.body_contacts, spheres.sphere_pairs).
"""
import taichi as ti

from . import contact_law as law

vec3 = ti.math.vec3


@ti.func
def predicted_motion(s: ti.template(), i):
    """Velocity and world angular velocity of body i at the force time n
    (motion.predict, stored by the previous step's stage 2)."""
    return s.body_vp[i], s.body_wp[i]


@ti.func
def face_blend(gap, pa, face, pc, sn, gap_c, tau):
    """Near-parallel face contact (docs/physics.md, "Face contacts"), as a C1 blend.

    With u = sn / tau < 1 (sn: sine of the angle between the faces), the gap
    goes from the value at the lens centre (u = 0: a floe lying flat feels no
    torque) to the true closest distance (u >= 1, the paper's closest point):
        gap_eff = gap + (gap_c - gap) (1 - u)^2,
    and the force acts on the line from the lens centre pc towards the closest
    point pa with lever fraction dgap_eff/dgap-slope w = 4u - 3u^2. The
    potential stays continuous, so a flat floe does not chatter on the kink of
    the closest-point distance. Returns (gap_eff, base point on A's core)."""
    g = gap
    base = pa
    if face == 1 and sn < tau:
        u = sn / tau
        g = gap + (gap_c - gap) * (1.0 - u) ** 2
        base = pc + (4.0 * u - 3.0 * u * u) * (pa - pc)
    return g, base


@ti.func
def contact_frame(pa, pb, ra2, rb2, fallback, face, pc, sn, gap_c, tau):
    """Normal (from b to a), overlap and contact point (middle of the
    overlap) from the closest core points and the dilation radii. Where the
    core points coincide, the normal is along `fallback` (normalised here,
    only then)."""
    d = pa - pb
    dist = d.norm()
    n = d / dist
    if not dist > 1e-12 * (ra2 + rb2):
        n = fallback.normalized()
    gap, base = face_blend(dist, pa, face, pc, sn, gap_c, tau)
    delta = ra2 + rb2 - gap
    cp = base - (ra2 - 0.5 * delta) * n
    return n, delta, cp


@ti.func
def guard_overlap(s: ti.template(), i, delta, reach):
    """Flag an overlap beyond max_overlap x (sum of the dilation radii): the
    cores are (nearly) through each other, which no physical case reaches."""
    if delta > s.max_overlap[None] * reach:
        ti.atomic_or(s.status[None], 4)
        ti.atomic_max(s.bad_body[None], i)


@ti.func
def resolve(s: ti.template(), n, delta, cp, xa, va, wa, xb, vb, wb, ft_old, mu_f, mu_e, ea, eb):
    """Apply Eqs. 1-3 at a contact. Returns (in_contact, force on a, overlap,
    new history, damping power, slip energy)."""
    f = vec3(0.0)
    ft = vec3(0.0)
    p_damp = 0.0
    slip = 0.0
    touching = 0
    if delta > 0.0:
        touching = 1
        vrel = (va + wa.cross(cp - xa)) - (vb + wb.cross(cp - xb))
        vn = vrel.dot(n)
        fn, p_damp = law.normal_force(s.kn[None], s.eta[None], delta, vn)          # Eq. 1
        mu = law.friction_coefficient(mu_f, mu_e, ea, eb, s.edge_either)
        ft, slip = law.tangential_force(ft_old, n, vrel - vn * n, s.kt[None],      # Eqs. 2-3
                                        s.dt[None], mu, fn)
        f = fn * n + ft
    else:
        delta = 0.0
    return touching, f, delta, ft, p_damp, slip
