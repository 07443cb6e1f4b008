"""Integration of one body over one step.

Translation: central differences (leapfrog): v^{n+1/2} = v^{n-1/2} + dt F^n/m,
x^{n+1} = x^n + dt v^{n+1/2}. The first step uses a half kick so that the
initial velocities are at t = 0.

Rotation: Euler's equations in the principal body frame,
I dw/dt = T - w x (I w), by the predictor-corrector of Walton & Braun (1993),
and the unit quaternion advanced by central differences (Evans & Murad 1977):
q^{n+1} = q^n + dt qdot(q^{n+1/2}, w^{n+1/2}), renormalised. The EXPONENTIAL
scheme replaces the quaternion step by the exact map q^n (x) exp(dt w/2).
A roll-locked body (a boom log held by its cable connections) keeps zero
spin about its own axis (body z): a kinematic constraint that does no work.
A scene of spheres with Numerics.sphere_orientation = False keeps q fixed:
for isotropic inertia Euler's equations hold in any fixed frame, so the
angular velocity is integrated in the initial body frame.
"""
import taichi as ti

from . import contact_law as law
from . import quaternion as quat
from .pair_sums import fix


@ti.func
def euler_rhs(w, T, I, inv_I):
    """dw/dt in the body frame for principal inertia I (vector of the three;
    inv_I its reciprocals)."""
    return (T - w.cross(I * w)) * inv_I


@ti.func
def walton_braun(w_half, T_body, I, dt, kick, isotropic: ti.template()):
    """Advance the body-frame angular velocity from n-1/2 to n+1/2.
    kick = 1 (0.5 on the first step). Returns (w^{n+1/2}, dw/dt at n).
    For isotropic inertia (a scene of spheres) w x (I w) = 0, so dw/dt =
    T / I and the predictor-corrector reduces to that one kick."""
    inv_I = 1.0 / I
    al = T_body * inv_I
    if ti.static(not isotropic):
        w_n = w_half + (kick - 0.5) * dt * euler_rhs(w_half, T_body, I, inv_I)     # predictor
        w_new = w_half + kick * dt * euler_rhs(w_n, T_body, I, inv_I)
        w_n = w_half + ((kick - 0.5) / kick) * (w_new - w_half)                    # corrector
        al = euler_rhs(w_n, T_body, I, inv_I)
    return w_half + kick * dt * al, al


@ti.func
def advance_quaternion(q, w_new, dt, exponential: ti.template()):
    """q^{n+1} from q^n and the body-frame w^{n+1/2} over dt [s].

    Central differences (Evans & Murad 1977): q_mid = q + (dt/2) qdot(q, w)
    normalised, q^{n+1} = q + dt qdot(q_mid, w) normalised, with
    qdot(q, w) = q (x) (0, w) / 2. Evaluated in closed form with one
    quaternion product P = q (x) (0, w) = 2 qdot(q, w): (0, w) (x) (0, w) =
    (-|w|^2, 0) and q . P = 0 for any q (P is q times a pure quaternion), so
    with s = dt^2 |w|^2 / 16 and L = |q| sqrt(1 + s) = |q + (dt/4) P|,
        q + dt qdot(q_mid, w) = a q + b P,  a = 1 - 2 s / L,  b = dt / (2 L),
    whose norm is |q| sqrt(a^2 + b^2 |w|^2). The same scheme to rounding;
    the two normalisations are scalars, off the chain of the second
    product (stage 2 alone on the settled 4,000-disk pack, one thread:
    445-462 against 515-537 us a step for the form with two products)."""
    qn = q
    if ti.static(exponential):
        qn = quat.exp_step(q, w_new, dt).normalized()
    else:
        qd = quat.derivative(q, w_new)        # P / 2
        q2 = q.norm_sqr()
        w2 = w_new.norm_sqr()
        sq = dt * dt * w2 / 16.0
        inv_l = 1.0 / ti.sqrt(q2 * (1.0 + sq))
        a = 1.0 - 2.0 * sq * inv_l
        b = 0.5 * dt * inv_l
        inv_n = 1.0 / ti.sqrt(q2 * (a * a + b * b * w2))
        qn = (a * inv_n) * q + (2.0 * b * inv_n) * qd       # b P = 2 b qd exactly (powers of 2)
    return qn


@ti.func
def gather_forces(s: ti.template(), i, scatter: ti.template()):
    """Total force and moment (world) on body i: the pair forces and moments
    in fixed point (pair_sums.fix), whose sum is the same in any order, then
    the static contacts and water (stage 1's sum), then gravity. Stage 1
    left in body_f_pair[i] i's share of its own pairs and the reactions its
    task could add itself; the reverse pairs whose owner lies before i's
    task's range (o < body_lo[i]) are read here from the owner's slot.
    With scatter (the serial fused step) there are none. The accumulators
    are emptied for the next step."""
    fi = s.body_f_pair[i]
    mi = s.body_t_pair[i]
    s.body_f_pair[i] = ti.Vector([0, 0, 0], ti.i64)
    s.body_t_pair[i] = ti.Vector([0, 0, 0], ti.i64)
    if ti.static(not scatter):
        scale = s.pair_fix[None]
        lo = s.body_lo[i]
        R2 = s.body_R2[i]
        for r in range(s.rev_count[i]):
            ref = s.rev_ref[i, r]
            o = ref // s.max_pairs
            if o < lo:
                k = ref - o * s.max_pairs
                fk = s.pair_force[o, k]
                fi -= fix(fk, scale)
                if ti.static(s.spheres_only):
                    mi += fix(law.sphere_moment(R2, s.pair_delta[o, k], s.pair_lever[o, k]), scale)
                else:          # as contacts.body_contacts forms the moment on j
                    mi += fix(-s.pair_arm_b[o, k].cross(fk), scale)
    unscale = s.pair_unfix[None]
    f = ti.cast(fi, ti.f64) * unscale
    t = ti.cast(mi, ti.f64) * unscale
    f += s.body_f_static[i]
    t += s.body_t_static[i]
    f += s.body_mass[i] * s.gravity[None]
    return f, t


@ti.func
def fixed_identity(s: ti.template(), q) -> ti.i32:
    """1 where a scene of spheres keeps its frames fixed
    (Numerics.sphere_orientation = False) and this body's is the world's
    (q = 1 exactly): R(q) v = v there to the bit (quaternion.rotate with a
    zero vector part), so the two rotations of a step are skipped (about
    3 % of a settled 4,000-sphere step on one thread)."""
    same = 0
    if ti.static(s.spheres_only and not s.orientation):
        if q[0] == 1.0 and q[1] == 0.0 and q[2] == 0.0 and q[3] == 0.0:
            same = 1
    return same


@ti.func
def predict(s: ti.template(), i):
    """Velocity and world angular velocity at the next force time, predicted
    from the half-step values and this step's accelerations:
    v^{n+1/2} + dt a^n / 2 and R(q^{n+1}) (w^{n+1/2} + dt alpha^n / 2)."""
    dt = s.dt[None]
    v = s.body_v[i] + 0.5 * dt * s.body_a[i]
    q = s.body_q[i]
    w = s.body_w[i] + 0.5 * dt * s.body_alpha[i]
    if fixed_identity(s, q) == 0:
        w = quat.rotate(q, w)
    return v, w


@ti.func
def rim_chord(s: ti.template(), i, q0):
    """Largest displacement of a core point of body i by its rotation since
    orientation q0: the chord 2 R1 sin(theta/2) [m]."""
    c = ti.abs(s.body_q[i].dot(q0))
    return 2.0 * s.body_R1[i] * ti.sqrt(ti.max(0.0, 1.0 - ti.min(c, 1.0) ** 2))


@ti.func
def implicit_drag(s: ti.template(), i, f, v, a, dt, kick):
    """Eq. 4's share with drag_scheme "implicit" (docs/physics.md, "Water"):
    stage 1 took the share D at the section's mean x-velocity of the last
    step, to which this floe gave u0 (body_drag_vref), and its slope
    c = dD/du <= 0 (body_drag_c); the force here is D + c (u - u0) with u
    the new x-velocity, solved with the kick:
        u = (v_x + kick dt (F_x - c u0) / m) / (1 - kick dt c / m).
    Returns the new velocity and acceleration; the added force's work is
    booked as drag work at the force-time velocity, as stage 1 books D's."""
    c = s.body_drag_c[i]
    if c != 0.0:
        m = s.body_mass[i]
        u0 = s.body_drag_vref[i]
        u = (s.body_v[i][0] + kick * dt * (f[0] - c * u0) / m) / (1.0 - kick * dt * c / m)
        fe = c * (u - u0)
        v[0] = u
        a[0] = (f[0] + fe) / m
        s.body_f_drag[i] = s.body_f_drag[i] + ti.math.vec3(fe, 0.0, 0.0)
        if ti.static(s.energy_bookkeeping):
            pw = fe * s.body_vp[i][0] * dt
            s.body_e_drag[i] = s.body_e_drag[i] + pw
            s.body_e_drag_abs[i] = s.body_e_drag_abs[i] + ti.abs(pw)
    return v, a


@ti.func
def move_body(s: ti.template(), i, scatter: ti.template()):
    """Stage 2: integrate body i; flag a list rebuild or an instability."""
    dt = s.dt[None]
    kick = s.kick[None]
    f, t = gather_forces(s, i, scatter)
    a = f / s.body_mass[i]
    v = s.body_v[i] + kick * dt * a
    if ti.static(s.has_water and s.drag_implicit):
        v, a = implicit_drag(s, i, f, v, a, dt, kick)
    s.body_a[i] = a
    s.body_v[i] = v
    s.body_x[i] = s.body_x[i] + dt * v        # not +=: that is an atomic in a parallel loop
    if ti.static(s.rotation):
        q = s.body_q[i]
        t_body = t
        if fixed_identity(s, q) == 0:
            t_body = quat.rotate_inv(q, t)
        w, al = walton_braun(s.body_w[i], t_body, s.body_inertia[i], dt, kick, s.isotropic)
        if s.body_roll_lock[i] == 1:        # held by its connections: no spin about its own axis
            w[2] = 0.0
            al[2] = 0.0
        s.body_w[i] = w
        s.body_alpha[i] = al
        if ti.static(s.orientation):
            q_new = advance_quaternion(q, w, dt, s.exponential)
            s.body_q[i] = q_new
            s.body_n[i] = quat.rotate(q_new, ti.math.vec3(0.0, 0.0, 1.0))
    s.body_vp[i], s.body_wp[i] = predict(s, i)
    # lists stay valid while no core point has moved by more than the skin
    # relative to any other body's: each body's translation from a common
    # drift c (any c will do; the lists' velocity midrange since the build,
    # so a cover drifting as a whole keeps its lists) plus the rim chord of
    # its rotation within half the skin. A static segment or a listed plane
    # (neighbours.planes_within_reach) does not drift: there each body's own
    # displacement must stay within the skin.
    d = s.body_x[i] - s.body_x_ref[i]
    chord = 0.0                          # a sphere's rotation moves no core point
    if ti.static(not s.spheres_only):
        chord = rim_chord(s, i, s.body_q_ref[i])
    c = s.drift_v[None] * (dt * (s.since_build[None] + 1))
    if not ((d - c).norm() + chord <= 0.5 * s.skin[None]):
        ti.atomic_or(s.status[None], 1)
    if ti.static(s.n_segs > 0 or s.plane_lists):
        if not (d.norm() + chord <= s.skin[None]):
            ti.atomic_or(s.status[None], 1)
    if not (v.norm_sqr() <= s.max_speed[None] ** 2):      # also true for NaN
        ti.atomic_or(s.status[None], 2)
        ti.atomic_max(s.bad_body[None], i)
