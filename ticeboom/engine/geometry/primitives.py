"""Closed forms and one-dimensional searches on single cores.

Points, flat disks, segments and planes: the closest point of a disk to a
point (point_disk), the rim test, the Newton step with a bracket that every
refinement of the narrow phase takes (_newton_bracket_step), the turn of a
rim angle by polynomials (turn_to), and the pairs that need no rim search:
disk to segment (convex along the segment: bracketed Newton), segment to
segment (Ericson 2005, 5.1.9), disk and segment to plane. Lengths in m,
angles in rad (docs/physics.md, "Contact detection").
"""
import taichi as ti

vec3 = ti.math.vec3
vec2 = ti.math.vec2
SEG_ITERS = 100      # along a segment (slopes can be nearly flat over a face)
EDGE_FRAC = 1.0 - 1e-9
SMALL_TURN = 1e-2    # rad: a smaller change of a rim angle turns its cos, sin by polynomials (turn_to)


@ti.func
def perpendicular_basis(n):
    """Two unit vectors u, v with (u, v, n) right-handed and orthonormal."""
    a = vec3(1.0, 0.0, 0.0)
    if ti.abs(n[0]) > 0.6:
        a = vec3(0.0, 1.0, 0.0)
    u = (a - a.dot(n) * n).normalized()
    v = n.cross(u)
    return u, v


@ti.func
def point_disk(p, c, n, R):
    """Closest point of the flat disk (centre c, unit normal n, radius R >= 0)
    to p, and 1 if it lies on the rim."""
    d = p - c
    t = d - d.dot(n) * n
    t2 = t.norm_sqr()
    q = c + t
    if t2 > R * R:
        q = c + t * (R / ti.sqrt(t2))
    edge = 0
    r = R * EDGE_FRAC
    if t2 >= r * r:
        edge = 1
    return q, edge


@ti.func
def on_rim(p, c, R) -> ti.i32:
    edge = 0
    r = R * EDGE_FRAC
    if (p - c).norm_sqr() >= r * r:        # |p - c| >= R EDGE_FRAC, without the square root
        edge = 1
    return edge


@ti.func
def turn_to(th, ct, st, t):
    """cos t and sin t from ct = cos th, st = sin th. Where the turn h = t - th
    is below SMALL_TURN, as the rotation of (ct, st) by h with cos h and sin h
    from their Taylor polynomials (truncation below h^8/8! and h^7/7!, 2e-18
    of sin h at most: under an ulp), which costs a few multiplications where
    the library's cos and sin cost far more; a Newton iteration on a rim
    turns by less than that from its second step on. Else cos t, sin t."""
    h = t - th
    c = 0.0
    sn = 0.0
    if ti.abs(h) < SMALL_TURN:
        h2 = h * h
        ch = 1.0 - h2 * (0.5 - h2 * (1.0 / 24.0 - h2 * (1.0 / 720.0)))
        sh = h * (1.0 - h2 * (1.0 / 6.0 - h2 * (1.0 / 120.0)))
        c = ct * ch - st * sh
        sn = st * ch + ct * sh
    else:
        c = ti.cos(t)
        sn = ti.sin(t)
    return c, sn


@ti.func
def _disk_residual(w, n, R, d):
    """For a point at offset w from the centre of the disk (n, R): the
    residual r = p - P(p) of its projection P onto the disk, and d . (I - J) d
    for a direction d, J the Jacobian of P: over the face J = I - n n^T, so
    d . (I - J) d = (n . d)^2; beyond the rim (in-plane offset |t| > R)
    J = (R/|t|) (I - n n^T - t^ t^T)."""
    z = w.dot(n)
    t = w - z * n
    t2 = t.norm_sqr()
    dn = n.dot(d)
    r = z * n
    h = dn * dn
    if t2 > R * R:
        tl = ti.sqrt(t2)
        k = R / tl
        r = r + (1.0 - k) * t
        dt = t.dot(d) / tl
        dd = d.norm_sqr()
        h = dd - k * (dd - dn * dn - dt * dt)
    return r, h


@ti.func
def _newton_bracket_step(lo, hi, x, d, dd, tol):
    """One step of safeguarded Newton for a root of d(x) in [lo, hi] (d < 0
    at lo, > 0 at hi), from x with slope d and curvature dd: the bracket
    shrinks by the sign of d; a Newton step that leaves it, or dd <= 0,
    becomes a bisection. Returns (lo, hi, next x, 1 when done: d = 0, a
    Newton step below tol, or a bracket below tol)."""
    done = 0
    xn = x
    if d == 0.0:
        done = 1
    else:
        if d > 0.0:
            hi = x
        else:
            lo = x
        xn = 0.5 * (lo + hi)
        if dd > 0.0:
            step = -d / dd
            if ti.abs(step) < tol:
                done = 1
                xn = x + step
            elif x + step > lo and x + step < hi:
                xn = x + step
        if hi - lo < tol:
            done = 1
    return lo, hi, xn, done


@ti.func
def _seg_slope(s0, d, t, c, n, R):
    p = s0 + t * d
    q, e = point_disk(p, c, n, R)
    return (p - q).dot(d)


@ti.func
def _seg_eval2(s0, d, t, c, n, R):
    """Half the first and second derivatives of g(t) = |p - P(p)|^2 along
    p = s0 + t d (P: projection onto the disk): g'/2 = r . d with r = p - P(p)
    and g''/2 = d . (I - J) d, J the Jacobian of P (_disk_residual)."""
    r, h = _disk_residual(s0 + t * d - c, n, R, d)
    return r.dot(d), h


@ti.func
def _refine_segment(s0, d, c, n, R, lo, hi, glo, ghi, t):
    """Root of the slope of the squared distance along the segment in
    [lo, hi] (glo < 0 < ghi), by safeguarded Newton from t (as _refine_rim:
    every evaluation shrinks the bracket by the sign of the slope; a step
    outside the bracket, or a non-positive curvature, becomes a bisection).
    Stops when the step is below 1e-14 (in units of the segment length) or
    the bracket is. The squared distance is convex along a line (the
    distance to a convex set is), so the root is its minimum; a vertical
    roughness cylinder beside a flat floe is a parabola, found in one step."""
    for it in range(SEG_ITERS):
        g, h = _seg_eval2(s0, d, t, c, n, R)
        lo, hi, t, done = _newton_bracket_step(lo, hi, t, g, h, 1e-14)
        if done == 1:
            break
    return t


@ti.func
def disk_segment(c, n, R, s0, s1, par_tol):
    """Closest points (on the disk, on the segment s0-s1), face flag and the
    application point on the disk for a segment lying parallel over the face
    (middle of the part of the segment over the face). The segment parameter
    of the minimum is bracketed by the slopes at its ends and refined by
    safeguarded Newton from the point of the line nearest the disk centre;
    where that middle is as near as the refined point (a flat minimum), it
    is returned as the closest pair, so the disk's point lies in the face."""
    d = s1 - s0
    L = d.norm()
    t = 0.0
    if L > 0.0:
        g0 = _seg_slope(s0, d, 0.0, c, n, R)
        if g0 < 0.0:
            g1 = _seg_slope(s0, d, 1.0, c, n, R)
            if g1 <= 0.0:
                t = 1.0
            else:
                t0 = ti.math.clamp((c - s0).dot(d) / (L * L), 0.0, 1.0)
                if t0 <= 0.0 or t0 >= 1.0:
                    t0 = 0.5
                t = _refine_segment(s0, d, c, n, R, 0.0, 1.0, g0, g1, t0)
    ps = s0 + t * d
    pd, e = point_disk(ps, c, n, R)
    face = 0
    pc = pd
    if L > 0.0 and ti.abs(d.dot(n)) < 1e-9 * L:
        u = d / L
        w0 = s0 - c
        w0 = w0 - w0.dot(n) * n
        b = w0.dot(u)
        disc = b * b - (w0.norm_sqr() - R * R)
        if disc > 0.0:
            r = ti.sqrt(disc)
            t0 = ti.max((-b - r) / L, 0.0)
            t1 = ti.min((-b + r) / L, 1.0)
            if t0 <= t1:
                face = 1
                pm = s0 + 0.5 * (t0 + t1) * d
                pc = pm - (pm - c).dot(n) * n
                if (pm - pc).norm_sqr() <= (pd - ps).norm_sqr() * (1.0 + 1e-12):
                    # a flat minimum (the segment parallel over the face):
                    # its middle is a closest pair too, inside the face
                    ps = pm
                    pd = pc
    return pd, ps, face, pc, 0.0, (pd - ps).norm()


@ti.func
def segment_segment(p0, p1, q0, q1):
    """Closest points of segments p0-p1 and q0-q1 (Ericson 2005, 5.1.9);
    parallel segments use the middle of their overlap."""
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = d1.dot(d1)
    e = d2.dot(d2)
    f = d2.dot(r)
    s = 0.0
    t = 0.0
    eps = 1e-300
    if a <= eps and e <= eps:
        s = 0.0
        t = 0.0
    elif a <= eps:
        t = ti.math.clamp(f / e, 0.0, 1.0)
    else:
        c = d1.dot(r)
        if e <= eps:
            s = ti.math.clamp(-c / a, 0.0, 1.0)
        else:
            b = d1.dot(d2)
            den = a * e - b * b
            if den > 1e-16 * a * e:
                s = ti.math.clamp((b * f - c * e) / den, 0.0, 1.0)
                t = (b * s + f) / e
                if t < 0.0:
                    t = 0.0
                    s = ti.math.clamp(-c / a, 0.0, 1.0)
                elif t > 1.0:
                    t = 1.0
                    s = ti.math.clamp((b - c) / a, 0.0, 1.0)
            else:
                # parallel: overlap of the projections of q0, q1 on p's line
                sa = ti.math.clamp(-c / a, 0.0, 1.0)
                sb = ti.math.clamp((b - c) / a, 0.0, 1.0)
                s = 0.5 * (ti.min(sa, sb) + ti.max(sa, sb))
                t = ti.math.clamp((b * s + f) / e, 0.0, 1.0)
    return p0 + s * d1, q0 + t * d2


@ti.func
def disk_plane(c, n, R, p0, m, par_tol):
    """Closest point of the disk core to the plane (point p0, unit normal m),
    its foot on the plane, a face flag (disk within par_tol of lying flat)
    and the application point (the centre) for a face contact."""
    t = m - m.dot(n) * n
    tl = t.norm()
    p = c
    if tl > 0.0:
        p = c - R * (t / tl)
    face = 0
    if tl < par_tol and R > 0.0:          # a sphere (R = 0) has no face: it touches as a rim does
        face = 1
    return p, p - (p - p0).dot(m) * m, face, c, tl, (c - p0).dot(m)


@ti.func
def segment_plane(s0, s1, p0, m, par_tol):
    d0 = (s0 - p0).dot(m)
    d1 = (s1 - p0).dot(m)
    p = s0
    if d1 < d0:
        p = s1
    face = 0
    if ti.abs(d0 - d1) <= 1e-9 * (s1 - s0).norm():
        face = 1
    return p, p - (p - p0).dot(m) * m, face, 0.5 * (s0 + s1), 0.0, ti.min(d0, d1)


@ti.func
def segment_ends(c, axis, half_length):
    return c - half_length * axis, c + half_length * axis
