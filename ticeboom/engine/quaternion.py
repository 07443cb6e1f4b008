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
def exp_body(w_body, dt):
    """exp(1/2 dt w_body) as a unit quaternion (rotation by |w| dt about w)."""
    ang = w_body.norm() * dt
    r = ti.math.vec4(1.0, 0.0, 0.0, 0.0)
    if ang > 1e-300:
        ax = w_body.normalized()
        s = ti.sin(0.5 * ang)
        r = ti.math.vec4(ti.cos(0.5 * ang), s * ax[0], s * ax[1], s * ax[2])
    return r
