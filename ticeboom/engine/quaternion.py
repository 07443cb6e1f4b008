"""Unit quaternions q = (w, x, y, z) rotating body-frame vectors to the world."""
import taichi as ti


@ti.func
def rotate(q, v):
    """R(q) v for a unit quaternion q."""
    u = ti.math.vec3(q[1], q[2], q[3])
    t = 2.0 * u.cross(v)
    return v + q[0] * t + u.cross(t)


@ti.func
def rotate_inv(q, v):
    """R(q)^T v (world to body frame)."""
    u = ti.math.vec3(-q[1], -q[2], -q[3])
    t = 2.0 * u.cross(v)
    return v + q[0] * t + u.cross(t)


@ti.func
def mul(a, b):
    """Hamilton product a (x) b."""
    return ti.math.vec4(
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


@ti.func
def derivative(q, w_body):
    """dq/dt = 1/2 q (x) (0, w_body) (Evans & Murad 1977)."""
    return 0.5 * mul(q, ti.math.vec4(0.0, w_body[0], w_body[1], w_body[2]))


@ti.func
def exp_step(q, w_body, dt):
    """q (x) exp(dt w_body / 2): exact rotation by |w| dt about w (body frame),
    written as cos(a/2) q + 2 sin(a/2)/|w| dq/dt with a = |w| dt."""
    wn = w_body.norm()
    half = 0.5 * wn * dt
    k = dt   # limit of 2 sin(a/2)/|w| as |w| -> 0
    if half > 1e-8:
        k = 2.0 * ti.sin(half) / wn
    return ti.cos(half) * q + k * derivative(q, w_body)
