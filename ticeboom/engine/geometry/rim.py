"""The rim searches of a disk pair: min over the rim of disk A of the
distance to disk B.

A closed form (rim_over_face) where A's nearest rim point lies over B's
face; else the arc facing B (rim_window, exact by a ball bound) or the whole
rim sampled at RIM_SAMPLES angles (rim_scan), each bracketed minimum refined
by safeguarded Newton on the exact g' and g'' of g = |p - P_B(p)|^2
(_rim_eval2). Lengths in m, angles in rad (docs/physics.md, "Contact
detection").
"""
import math

import taichi as ti

from .primitives import _disk_residual, _newton_bracket_step, perpendicular_basis, point_disk, turn_to, vec2

RIM_SAMPLES = 12
RIM_ITERS = 100      # refinement cap on a rim


@ti.func
def _rim_eval(c, u, v, R, th, cb, nb, Rb):
    """Point on the rim at angle th, its squared distance g to disk B and
    dg/dtheta = 2 (p - P_B(p)) . dp/dtheta (exact: P_B is a convex projection)."""
    ct = ti.cos(th)
    st = ti.sin(th)
    p = c + R * (ct * u + st * v)
    q, e = point_disk(p, cb, nb, Rb)
    dp = R * (-st * u + ct * v)
    return (p - q).norm_sqr(), 2.0 * (p - q).dot(dp)


@ti.func
def _rim_eval2(c, u, v, R, ct, st, cb, nb, Rb):
    """As _rim_eval at the angle th with ct = cos th, st = sin th, plus the
    second derivative of g = |p - P_B(p)|^2:
    g'' = 2 (r' . p' + r . p''), r = p - P_B(p), p'' = c - p, where
    r' = p' - J p' with J the Jacobian of the projection onto B: over the face
    J = I - nb nb^T, so r' . p' = (nb . p')^2; over the rim (|t| > Rb, t the
    in-plane offset) J = (Rb/|t|) (I - nb nb^T - t^ t^T)."""
    p = c + R * (ct * u + st * v)
    dp = R * (-st * u + ct * v)
    r, rp = _disk_residual(p - cb, nb, Rb, dp)
    return r.norm_sqr(), 2.0 * r.dot(dp), 2.0 * (rp + r.dot(c - p))


@ti.func
def _refine_rim(c, u, v, R, lo, hi, dlo, dhi, th, cb, nb, Rb):
    """Root of dg/dtheta in [lo, hi] (dlo < 0 < dhi) by safeguarded Newton on
    the exact g' and g'' (_rim_eval2), from th in the bracket. Every
    evaluation shrinks the bracket by the sign of g'; a Newton step that
    leaves the bracket (or g'' <= 0, or a kink of g'' where the projection
    onto B passes from the face to the rim) is replaced by a bisection, so
    the root is found even where Newton would not converge. Stops when the
    Newton step is below 1e-13 rad (quadratic convergence: the root is then
    known far below that) or the bracket is below 1e-13, the tolerance of
    the Illinois steps of the tests' reference evaluation: both locate the
    same root to 1e-13 rad (tests/test_geometry_disk_disk.py).
    Returns the root and its cos and sin (turned along, turn_to)."""
    ct = ti.cos(th)
    st = ti.sin(th)
    for it in range(RIM_ITERS):
        g, d, dd = _rim_eval2(c, u, v, R, ct, st, cb, nb, Rb)
        lo, hi, t, done = _newton_bracket_step(lo, hi, th, d, dd, 1e-13)
        ct, st = turn_to(th, ct, st, t)
        th = t
        if done == 1:
            break
    return th, ct, st


@ti.func
def rim_over_face(c, n, R, cb, nb, Rb):
    """Closed form: the rim point of disk (c, n, R) nearest the plane of disk B.
    If it lies on its own side of B's plane and projects inside B, it is the
    minimiser of the distance from the rim to B (dist to B >= dist to B's
    plane everywhere, with equality there). Returns (valid, p, q, g)."""
    s0 = (c - cb).dot(nb)
    t = nb - nb.dot(n) * n
    t = t - t.dot(n) * n          # second pass: t exactly in the plane when nearly parallel
    tl = t.norm()
    valid = 0
    p = c
    q = c
    g = 1e300
    if tl * R < ti.abs(s0):
        sgn = 1.0
        if s0 < 0.0:
            sgn = -1.0
        if tl > 1e-12:
            p = c - (sgn * R / tl) * t
        else:
            # parallel planes: every rim point is as near; take the one towards cb
            off = cb - c
            off = off - off.dot(n) * n
            ol = off.norm()
            if ol > 1e-12 * R:
                p = c + (R / ol) * off
            else:
                u, v = perpendicular_basis(n)
                p = c + R * u
        q = p - (p - cb).dot(nb) * nb
        if (q - cb).norm() <= Rb:
            valid = 1
            g = (p - q).norm_sqr()
    return valid, p, q, g


@ti.func
def rim_scan(c, n, R, cb, nb, Rb, refine: ti.template()):
    """min over the rim of disk (c, n, R) of the distance to disk (cb, nb, Rb)
    when the closed form (rim_over_face) does not apply: the rim is sampled at
    RIM_SAMPLES angles (rotation recurrence, no trig) and every interval
    where the slope turns from negative to non-negative holds a local minimum
    and is refined: refine = False, by safeguarded Newton (_refine_rim) from
    the false-position point; else refine is a ti.func
    (c, u, v, R, lo, hi, dlo, dhi, cb, nb, Rb) -> the root of g' in
    [lo, hi], used instead (the Illinois steps of the tests' reference
    evaluation, tests/geometry_reference.py).
    Returns (point on the rim, closest point on the other disk, squared distance)."""
    u, v = perpendicular_basis(n)
    h = 2.0 * math.pi / RIM_SAMPLES
    ch = ti.cos(h)
    sh = ti.sin(h)
    best_th = 0.0
    best_g = 1e300
    best_ref = 0          # 1: the best is a refined root, its p and q are kept
    p = c
    q = c
    ct = 1.0
    st = 0.0
    d_prev = 1.0
    for k in range(RIM_SAMPLES + 1):
        pk = c + R * (ct * u + st * v)
        qk, e = point_disk(pk, cb, nb, Rb)
        gk = (pk - qk).norm_sqr()
        dk = 2.0 * (pk - qk).dot(R * (-st * u + ct * v))
        th = h * k
        if gk < best_g:
            best_g = gk
            best_th = th
            best_ref = 0
        if k > 0 and d_prev < 0.0 and dk >= 0.0:
            t_ref = th
            if dk > 0.0:
                lo = th - h
                if ti.static(refine):
                    t_ref = refine(c, u, v, R, lo, th, d_prev, dk, cb, nb, Rb)
                else:
                    t_ref, _, _ = _refine_rim(c, u, v, R, lo, th, d_prev, dk,
                                              (lo * dk - th * d_prev) / (dk - d_prev), cb, nb, Rb)
            # cos and sin afresh: t_ref may also be the sample th itself
            pr = c + R * (ti.cos(t_ref) * u + ti.sin(t_ref) * v)
            qr, er = point_disk(pr, cb, nb, Rb)
            gr = (pr - qr).norm_sqr()
            if gr < best_g:
                best_g = gr
                best_th = t_ref
                best_ref = 1
                p = pr
                q = qr
        d_prev = dk
        ct, st = ct * ch - st * sh, st * ch + ct * sh
    if best_ref == 0:
        # a sample won: recompute it with trig (the recurrence drifts by ulps)
        p = c + R * (ti.cos(best_th) * u + ti.sin(best_th) * v)
        q, e = point_disk(p, cb, nb, Rb)
    return p, q, (p - q).norm_sqr()


@ti.func
def rim_window(c, n, R, cb, nb, Rb):
    """Shortcut of rim_scan (the same minimum, to 1e-13 rad, where it
    applies): only the arc |phi| <= h/2 (h = 2 pi / RIM_SAMPLES) about the
    direction e1 from c towards cb (projected onto the plane) is searched,
    by safeguarded Newton from phi = 0. Returns (ok, p, q, g); ok = 0 means:
    run rim_scan.

    Why it is exact: dist(x, disk B) >= |x - cb| - Rb (B lies in the ball of
    radius Rb about cb), and along the rim p(phi) = c + R (cos phi e1 +
    sin phi e2)
        |p(phi) - cb|^2 = |c - cb|^2 + R^2 - 2 R w cos(phi)
    (w = length of the projected offset) grows with |phi| up to pi. If the
    slope of g = dist^2 is negative at -h/2 and positive at +h/2 (a
    bracketed minimum, as rim_scan brackets them) and both ends lie outside
    the ball of radius Rb + sqrt(g_r) about cb (g_r the refined minimum,
    with a relative margin of 1e-12), every rim point outside the arc is
    farther from B than g_r, so the arc's minimum is the rim's. It applies
    to nearly all rim-to-rim contacts of floes side by side (their nearest
    rim points face each other, so phi = 0 is within a few mrad of the
    root: Newton needs two or three evaluations, no sampling, no atan2)."""
    ok = 0
    p = c
    q = c
    g = 1e300
    off = cb - c
    w_vec = off - off.dot(n) * n
    w = w_vec.norm()
    if w > 1e-9 * R:
        e1 = w_vec / w
        e2 = n.cross(e1)
        half = math.pi / RIM_SAMPLES                 # h / 2
        C = ti.cos(half)
        S = ti.sin(half)
        p0 = c + R * (C * e1 - S * e2)
        q0, e0 = point_disk(p0, cb, nb, Rb)
        d0 = 2.0 * (p0 - q0).dot(R * (S * e1 + C * e2))
        p1 = c + R * (C * e1 + S * e2)
        q1, ee = point_disk(p1, cb, nb, Rb)
        d1 = 2.0 * (p1 - q1).dot(R * (-S * e1 + C * e2))
        if d0 < 0.0 and d1 > 0.0:
            phi, cp, sp = _refine_rim(c, e1, e2, R, -half, half, d0, d1, 0.0, cb, nb, Rb)
            p = c + R * (cp * e1 + sp * e2)
            q, er = point_disk(p, cb, nb, Rb)
            g = (p - q).norm_sqr()
            ball = (ti.sqrt(g) + Rb) * (1.0 + 1e-12)
            if (p0 - cb).norm() > ball and (p1 - cb).norm() > ball:
                ok = 1
    return ok, p, q, g


@ti.func
def rim_direction(p, c, n):
    """Direction (cos, sin) of the point p about the centre c in
    perpendicular_basis(n): the warm start of a rim search
    (disk_disk_warm); warm_none() where p is the centre (a disk of radius 0)."""
    u, v = perpendicular_basis(n)
    d = p - c
    w = vec2(d.dot(u), d.dot(v))
    return w / ti.max(w.norm(), 1e-300)
