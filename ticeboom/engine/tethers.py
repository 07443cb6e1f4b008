"""Elastic, tension-only tethers: the boom's span cable and its anchors.

A tether joins two ends; an end is a point of a body (x + s R1 axis: for a
boom log s = -1 and +1 are the ends of its core) or a fixed anchor (a load
cell at a wall). Force along the tether (docs/physics.md, "The boom and its cable"):

    F = max(0, k (L - L0) + c dL/dt)   if L > L0,   else 0

so the cable pulls but never pushes, and its damping cannot push either.
Each body evaluates its own tethers in stage 1 (a log has at most two), so
both ends compute the same force from the same data: action and reaction
are exact and no float atomics are needed. The force on an anchor is the
load its load cell measures (recorded like a static body's load).
"""
import taichi as ti

vec3 = ti.math.vec3


@ti.func
def end_state(s: ti.template(), t, side, predicted: ti.template()):
    """World point and velocity of end `side` of tether t at the force time."""
    b = s.teth_body[t, side]
    p = s.teth_anchor[t, side]
    v = vec3(0.0)
    if b >= 0:
        xb = s.body_x[b]
        p = xb + s.teth_s[t, side] * s.body_R1[b] * s.body_n[b]
        vb, wb = predicted(s, b)
        v = vb + wb.cross(p - xb)
    return p, v


@ti.func
def tether_force(s: ti.template(), t, predicted: ti.template()):
    """(points of both ends, force on end 0 (end 1 gets minus it), dissipated
    power [W]) of tether t."""
    p0, v0 = end_state(s, t, 0, predicted)
    p1, v1 = end_state(s, t, 1, predicted)
    d = p1 - p0
    L = d.norm()
    f = vec3(0.0)
    p_diss = 0.0
    stretch = L - s.teth_rest[t]
    if stretch > 0.0 and L > 0.0:
        u = d / L
        rate = (v1 - v0).dot(u)
        fe = s.teth_k[t] * stretch
        fm = ti.max(0.0, fe + s.teth_c[t] * rate)
        f = fm * u
        p_diss = (fm - fe) * rate       # the non-elastic part of the power the cable absorbs
    return p0, p1, f, p_diss
