"""Narrow phase: closest points between the core surfaces of dilated primitives.

Every body is a core (flat disk, segment, plane) swept by a sphere, so two
bodies touch when the distance between their cores is below the sum of their
dilation radii (paper, "Mechanics of Simulation"; SPEC "Contact detection").
Each function returns the closest point on each core; the caller forms
normal, overlap and contact point.

Method (instead of the paper's iterative elastic band, to the same fixed
point but to 1e-12 rad):
- point to disk: closed form (project to the plane, clamp to the rim);
- disk to disk: if the closest points have positive distance and the disks
  are not parallel, one of them lies on a rim (two interior points would need
  a segment normal to both faces). So the distance is the smaller of
  min_theta dist(rim_A(theta), disk B) and the same with A and B swapped.
  A closed form (rim_over_face) gives it when one disk lies on one side of
  the other's plane with its nearest rim point over the other's face; that
  side then needs no rim search (and the other side neither: its value
  cannot be smaller). Otherwise each 1-D minimum is located by sampling the
  rim (or, proven equivalent by a ball bound, only the arc facing the other
  disk: rim_window) and refined by safeguarded Newton on the exact
  derivatives g' = 2 (p - P_B(p)) . dp/dtheta and g''. When A's minimum is
  also a fixed point of the projections back onto A, it is the closest pair
  of the two (convex) disks and B's rim is not searched. disk_disk_reference
  keeps the former evaluation (both rims always, Illinois false position);
  both find the same minimum to 1e-13 rad (tests/test_geometry.py).
- parallel (or nearly, angle < par_tol) disks whose faces overlap: a whole
  region is closest; the contact point is put at the middle of the lens where
  the projected faces overlap (no spurious torque, no dependence on a guess).
- disk to segment: the distance to a convex set is convex along a line, so
  the minimum over the segment parameter is bracketed by the slopes at the
  ends and refined by safeguarded Newton on the exact derivatives; a
  segment lying parallel over a face uses the middle of the covered
  interval (as the closest pair too, where the minimum is flat).
- segment to segment and to plane: closed forms (parallel: middle of overlap).
"""
import math

import taichi as ti

from .kinds import BodyKind

vec3 = ti.math.vec3
RIM_SAMPLES = 12
RIM_ITERS = 100      # refinement cap on a rim
SEG_ITERS = 100      # along a segment (slopes can be nearly flat over a face)
EDGE_FRAC = 1.0 - 1e-9
FIXED_POINT_TOL = 1e-10   # relative to R: p = P_A(q) certifies the closest pair (is_fixed_point)
# warm start of a disk pair's rim search (disk_disk_warm): the rim direction
# (cos, sin) of A's closest point in perpendicular_basis(n_A); (0, 0): none
WARM_ITERS = 8       # Newton steps from a warm start before the full search takes over
WARM_STEP_TOL = 1e-7   # rad: a warm Newton step this small ends the search (rim_warm)
WARM_FLAT = 1e-2     # g'' / R^2 below this at a warm start: a flat minimum, left to the closed forms (rim_warm_flat)
WARM_CERTIFY_STEP = 1e-4   # rad: after a first warm step this small, its point is tested for the certificate (rim_warm)
WARM_FLAT_PROBE = 1e-4   # rad: a warm start on a flat minimum probes this far towards -g' (_flat_probe)
SMALL_TURN = 1e-2    # rad: a smaller change of a rim angle turns its cos, sin by polynomials (turn_to)
vec2 = ti.math.vec2


@ti.func
def warm_none():
    """The warm start of a pair with none (disk_disk_warm)."""
    return vec2(0.0, 0.0)


@ti.func
def has_warm(w) -> ti.i32:
    """1 if w is a warm start (a unit rim direction), 0 for warm_none()."""
    return w.norm_sqr() > 0.5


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
def illinois_update(lo, hi, flo, fhi, x, fx, side):
    """One bracket update of false position with the Illinois modification:
    fx != 0 at x in (lo, hi) with flo < 0 < fhi replaces the end of its sign;
    when the same end is replaced twice running, the other end's value is
    halved so the bracket keeps shrinking. Returns (lo, hi, flo, fhi, side)."""
    if fx > 0.0:
        hi = x
        fhi = fx
        if side == 1:
            flo *= 0.5
        side = 1
    else:
        lo = x
        flo = fx
        if side == -1:
            fhi *= 0.5
        side = -1
    return lo, hi, flo, fhi, side


@ti.func
def _refine_rim_illinois(c, u, v, R, lo, hi, dlo, dhi, cb, nb, Rb):
    """Root of dg/dtheta in [lo, hi] (dlo < 0 < dhi): false position (Illinois),
    with a bisection whenever two steps have not halved the bracket.
    The former refinement (about 10 steps on a rim-rim contact), kept for
    disk_disk_reference."""
    th = 0.5 * (lo + hi)
    side = 0
    width = hi - lo
    for it in range(RIM_ITERS):
        if it % 2 == 1 and hi - lo > 0.5 * width:
            th = 0.5 * (lo + hi)
        else:
            th = (lo * dhi - hi * dlo) / (dhi - dlo)
        if it % 2 == 1:
            width = hi - lo
        g, d = _rim_eval(c, u, v, R, th, cb, nb, Rb)
        if d == 0.0:
            break
        lo, hi, dlo, dhi, side = illinois_update(lo, hi, dlo, dhi, th, d, side)
        if hi - lo < 1e-13 or ti.abs(d) < 1e-24:
            break
    return th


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
def _refine_rim(c, u, v, R, lo, hi, dlo, dhi, th, cb, nb, Rb):
    """Root of dg/dtheta in [lo, hi] (dlo < 0 < dhi) by safeguarded Newton on
    the exact g' and g'' (_rim_eval2), from th in the bracket. Every
    evaluation shrinks the bracket by the sign of g'; a Newton step that
    leaves the bracket (or g'' <= 0, or a kink of g'' where the projection
    onto B passes from the face to the rim) is replaced by a bisection, so
    the root is found even where Newton would not converge. Stops when the
    Newton step is below 1e-13 rad (quadratic convergence: the root is then
    known far below that) or the bracket is below 1e-13, the tolerance of
    the former Illinois refinement: both locate the same root to 1e-13 rad.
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
def rim_scan(c, n, R, cb, nb, Rb, reference: ti.template()):
    """min over the rim of disk (c, n, R) of the distance to disk (cb, nb, Rb)
    when the closed form (rim_over_face) does not apply: the rim is sampled at
    RIM_SAMPLES angles (rotation recurrence, no trig) and every interval
    where the slope turns from negative to non-negative holds a local minimum
    and is refined (Newton from the false-position point, or the former
    Illinois steps when reference).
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
                if ti.static(reference):
                    t_ref = _refine_rim_illinois(c, u, v, R, lo, th, d_prev, dk, cb, nb, Rb)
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


@ti.func
def _certified_rim_point(c, n, R, u, v, ct, st, cb, nb, Rb):
    """The rim point p of disk (c, n, R) at direction (ct, st) in (u, v), its
    closest point q on disk B, and 1 if (p, q) is certified the closest
    pair of the two disks (is_fixed_point)."""
    p = c + R * (ct * u + st * v)
    q, e = point_disk(p, cb, nb, Rb)
    return is_fixed_point(p, q, c, n, R), p, q


@ti.func
def _flat_probe(c, u, v, R, d0, cb, nb, Rb):
    """Newton from a warm start phi = 0 on a flat minimum with slope d0 = g'(0).
    On the settled 4,000-disk pack nearly all such starts (577 of 585) are
    the face side of a lens corner: A's rim point over B's face, within
    2e-6 rad of the minimum, which lies just past the corner, where the
    projection onto B reaches B's rim and g'' jumps to about 1.85 R^2 (g''
    at the start: 4e-8 to 3e-6 R^2, so Newton from there overshoots by
    orders of magnitude). The minimum lies towards -d0 (in all 577): the
    slope is probed at phi = -sign(d0) WARM_FLAT_PROBE; where it has the
    opposite sign the minimum is bracketed between 0 and the probe, and
    safeguarded Newton (_newton_bracket_step) from the probe, on the steep
    side, converges in a step or two. Returns (1, cos phi, sin phi) of the
    minimum, or (0, ...) where the probe brackets nothing (a flat minimum
    farther off: rim_warm_flat leaves it to the closed forms). The caller
    certifies the result (is_fixed_point), so the probe's size sets only
    the cost, never the result."""
    h = WARM_FLAT_PROBE
    if d0 > 0.0:
        h = -h
    ct, st = turn_to(0.0, 1.0, 0.0, h)
    _, d, dd = _rim_eval2(c, u, v, R, ct, st, cb, nb, Rb)
    conv = 0
    if d * d0 < 0.0:
        lo = ti.min(0.0, h)
        hi = ti.max(0.0, h)
        th = h
        conv = 1
        for it in range(WARM_ITERS):
            lo, hi, t, done = _newton_bracket_step(lo, hi, th, d, dd, WARM_STEP_TOL)
            ct, st = turn_to(th, ct, st, t)
            th = t
            if done == 1:
                break
            _, d, dd = _rim_eval2(c, u, v, R, ct, st, cb, nb, Rb)
    return conv, ct, st


@ti.func
def rim_warm(c, n, R, cb, nb, Rb, w0):
    """rim_warm_flat without its stop at a flat minimum: (ok, p, q, g, w)."""
    ok, p, q, g, w, flat = rim_warm_flat(c, n, R, cb, nb, Rb, w0, False)
    return ok, p, q, g, w


@ti.func
def rim_warm_flat(c, n, R, cb, nb, Rb, w0, bail_flat: ti.template()):
    """Shortcut of the rim searches from a warm start w0 = (cos th0, sin th0),
    th0 the rim angle of A's closest point at this pair's last evaluation,
    in perpendicular_basis(n). The search runs in that basis turned by th0
    (its first axis points at the warm start), in the angle phi from it, so
    it starts at phi = 0 without a cosine or a sine (a warm start kept as
    an angle cost them, and an atan2 to hand it on: 3-5 % of a settled
    4,000-disk step, docs/performance.md, session 18): Newton on dg/dphi
    from 0 (at most WARM_ITERS steps, none larger than h/2, none where
    g'' <= 0). After the first step, if it was below WARM_CERTIFY_STEP, its
    point is tested for the certificate at once (below): where the floes
    moved little since the last step it holds there, and the second
    evaluation, which only confirmed the convergence, is saved (the warm
    search took 109-114 against 130-139 ns a pair on that pack's warm
    pairs). Where that fails (a lens corner,
    where Newton from the face side overshoots), the arc |phi| <= h/2 is
    searched if the slopes at its ends bracket a minimum, by safeguarded
    Newton (_refine_rim): the two ends and a few steps, not the closed forms
    and a full rim scan. The result is kept only if it converged (a step
    below WARM_STEP_TOL: the error left is of the order of its square,
    1e-14 rad, far below the 1e-9 m of SPEC's narrow phase; or the
    bracketed refinement's 1e-13 rad) and is a fixed point of the two
    projections (is_fixed_point): then it is the closest pair of the two
    disks, whatever the full searches would do. Where the floes have moved
    little since, this holds for the rim-to-rim minima that neither the
    closed forms nor rim_window take (the corners of the lens of two
    stacked, slightly tilted floes).
    What the certificate accepts after one step is the closest pair to the
    certificate's own bound (see is_fixed_point; its squared distance is
    the reference's to 1e-12, tests/test_geometry.py); its point lies off
    the converged one by about the square of that step (quadratic
    convergence: under 1e-8 rad, 6e-10 m on the paper's floes, within
    SPEC's 1e-9 m). Measured on the warm pairs of the bench's settled
    4,000-disk pack: at most 1.1e-10 m, median 3e-13 m, the squared
    distances the same to 9e-13 relative, and the same 8,758 of 8,947
    pairs certified.
    With bail_flat, a first evaluation whose g'' is below WARM_FLAT R^2 (a
    flat minimum: the rim nearly parallel to B's face where it is nearest)
    is handed to _flat_probe, which finds the minimum just past a lens
    corner in a step or two (then certified as above); where the probe
    brackets nothing, the search stops with flat = 1 and ok = 0:
    disk_disk_warm then tries the closed forms, which decide such a pair
    exactly, where Newton on so flat a g takes several steps. (Before the
    probe, the corners' flat starts went on to the closed forms and a full
    warm search: 340 against 165-200 ns a pair, docs/performance.md,
    session 19.)
    Returns (ok, p, q, g, w, flat): w the rim direction of p in
    perpendicular_basis(n), rescaled to unit length (one Newton step of
    1/sqrt), so that a warm start carried over many steps does not drift
    off the circle."""
    ok = 0
    p = c
    q = c
    u0, v0 = perpendicular_basis(n)
    u = w0[0] * u0 + w0[1] * v0            # the basis turned by th0: phi = 0 at the warm start
    v = w0[0] * v0 - w0[1] * u0
    half = math.pi / RIM_SAMPLES
    conv = 0
    th = 0.0
    ct = 1.0
    st = 0.0
    flat = 0
    for it in range(WARM_ITERS):
        _, d, dd = _rim_eval2(c, u, v, R, ct, st, cb, nb, Rb)
        if ti.static(bail_flat):
            if it == 0 and dd < WARM_FLAT * R * R:
                conv, ct, st = _flat_probe(c, u, v, R, d, cb, nb, Rb)
                if conv == 0:
                    flat = 1
                break
        if not dd > 0.0:
            break
        step = -d / dd
        if ti.abs(step) > half:
            break
        t = th + step
        ct, st = turn_to(th, ct, st, t)
        th = t
        if ti.abs(step) < WARM_STEP_TOL:
            conv = 1
            break
        if it == 0 and ti.abs(step) < WARM_CERTIFY_STEP:
            ok, p, q = _certified_rim_point(c, n, R, u, v, ct, st, cb, nb, Rb)
            if ok == 1:
                conv = 2
                break
    if conv == 0 and flat == 0:
        # Newton left the arc or met g'' <= 0 (a lens corner, where the
        # projection onto B passes from the face to the rim): bracket the
        # arc |phi| <= h/2 by the signs of g' at its ends and refine in it
        # by safeguarded Newton, as rim_scan refines a sampled bracket
        lo = -half
        hi = half
        _, dlo = _rim_eval(c, u, v, R, lo, cb, nb, Rb)          # (g, g'): only the slopes
        _, dhi = _rim_eval(c, u, v, R, hi, cb, nb, Rb)
        if dlo < 0.0 and dhi > 0.0:
            th, ct, st = _refine_rim(c, u, v, R, lo, hi, dlo, dhi, (lo * dhi - hi * dlo) / (dhi - dlo),
                                     cb, nb, Rb)
            conv = 1
    if conv == 1:
        ok, p, q = _certified_rim_point(c, n, R, u, v, ct, st, cb, nb, Rb)
    g = 1e300
    if ok == 1:
        g = (p - q).norm_sqr()
    w = vec2(w0[0] * ct - w0[1] * st, w0[1] * ct + w0[0] * st)      # th0 + phi
    return ok, p, q, g, w * (1.5 - 0.5 * w.norm_sqr()), flat


@ti.func
def rim_vs_disk(c, n, R, cb, nb, Rb):
    """min over the rim of disk (c, n, R) of the distance to disk (cb, nb, Rb),
    as disk_disk_reference evaluates it: closed form when the rim's nearest
    point lies over B's face, else rim_scan with the Illinois refinement.
    Returns (point on the rim, closest point on the other disk, squared distance)."""
    valid, p, q, g = rim_over_face(c, n, R, cb, nb, Rb)
    if valid == 0:
        p, q, g = rim_scan(c, n, R, cb, nb, Rb, True)
    return p, q, g


@ti.func
def is_fixed_point(p, q, c, n, R) -> ti.i32:
    """1 if p is (to FIXED_POINT_TOL R) the point of disk (c, n, R) nearest
    q, where q is already the point of the other disk nearest p.

    Then (p, q) is the closest pair of the two disks, not only of A's rim:
    |x - y|^2 is convex on the convex set A x B, and p = P_A(q), q = P_B(p)
    are its optimality conditions (for x in A, y in B:
    |x - y|^2 >= |p - q|^2 + 2 (p - q).(x - p) - 2 (p - q).(y - q) >= |p - q|^2,
    both inner products having the sign of a projection). With p off P_A(q)
    by e the bound loses at most 4 e R_B of squared distance (e = 1e-10 R:
    5e-11 m on a floe contact), and the rim search of the other disk, whose
    own minimum cannot be smaller, is skipped. It holds for nearly every
    rim-to-rim contact of floes side by side, where both rim searches ended
    on the same pair."""
    pp, e = point_disk(q, c, n, R)
    ok = 0
    tol = FIXED_POINT_TOL * R
    if (pp - p).norm_sqr() <= tol * tol:
        ok = 1
    return ok


@ti.func
def face_lens(ca, na, Ra, cb, nb, Rb, pa, par_tol):
    """Face flag, lens centre pc on A's plane, sine of the angle between the
    faces (computed only where they are parallel within par_tol, the only
    case that reads it; 0 otherwise) and the gap at pc (see disk_disk)."""
    face = 0
    pc = pa
    sn2 = na.cross(nb).norm_sqr()
    sn = 0.0
    gap_c = 0.0
    if sn2 < par_tol * par_tol:            # the sine is needed only for a face contact
        sn = ti.sqrt(sn2)
        off = cb - ca
        proj = off - off.dot(na) * na
        D = proj.norm()
        if D < Ra + Rb:
            face = 1
            m = ca
            if D <= ti.abs(Ra - Rb):
                if Rb < Ra:
                    m = ca + proj
            else:
                m = ca + (0.5 * (D - Rb + Ra) / D) * proj
            pc = m
            gap_c = ti.abs((m - cb).dot(nb))
    return face, pc, sn, gap_c


@ti.func
def disk_disk(ca, na, Ra, cb, nb, Rb, par_tol):
    """disk_disk_warm without a warm start."""
    pa, pb, face, pc, sn, gap_c, warm = disk_disk_warm(ca, na, Ra, cb, nb, Rb, par_tol, warm_none())
    return pa, pb, face, pc, sn, gap_c


@ti.func
def closed_forms(ca, na, Ra, cb, nb, Rb):
    """rim_over_face of A over B, and of B over A only where A's is not
    valid: a valid one is the distance between the two disks (see
    disk_disk_warm), so B's could at best tie it. Returns (va, a1, b1, ga,
    vb, b2, a2, gb), an unevaluated or invalid side with g = 1e300.
    (Both were always evaluated and compared before session 19; where both
    are valid they give the same distance, and the same points where the
    closest pair is unique.)"""
    va, a1, b1, ga = rim_over_face(ca, na, Ra, cb, nb, Rb)
    vb = 0
    a2 = ca
    b2 = cb
    gb = 1e300
    if va == 0:
        vb, b2, a2, gb = rim_over_face(cb, nb, Rb, ca, na, Ra)
    return va, a1, b1, ga, vb, b2, a2, gb


@ti.func
def disk_disk_warm(ca, na, Ra, cb, nb, Rb, par_tol, warm):
    """Closest points (pa on core A, pb on core B) of two flat disks, a face
    flag, the point pc on A's plane where a face contact acts, the sine of
    the angle between the faces and the gap at pc.

    The distance always comes from the true closest points; only where the
    faces are parallel within par_tol and their projections overlap is the
    force moved to the middle of the lens of overlap (pc).

    Same result as disk_disk_reference (the smaller of the two rim_vs_disk),
    cheaper in two ways:
    - the rims are scanned only when neither closed form applies. If
      rim_over_face(A, B) is valid, disk A lies strictly on one side of B's
      plane (R_A |t| < |s0|), so for any x in A, y in B
          |x - y| >= |(x - y) . nb| >= min_{x in A} dist(x, plane B) = |p - q|,
      with p the rim point it returns and q (its foot on the plane) in B:
      ga is the distance between the disks, and no pair of points (whatever
      B's rim scan returns) is nearer, so ga <= gb and A's answer is kept by
      the reference as well. Symmetrically for B. So where both are valid
      they give the same distance, and B's closed form is evaluated only
      where A's is not (closed_forms). (The reference keeps the smaller of
      the two: the results differ only where the two sides tie to rounding,
      with the same distance, and other points only where the closest pair
      is not unique, as between parallel faces, whose force acts at the
      lens centre instead: face_lens);
    - B's rim is not searched when A's rim search ended on a fixed point
      of the alternating projections (is_fixed_point): that pair is then the
      closest pair of the two disks, so B's side cannot give less. The
      distance is the reference's to rounding (both sides end on the same
      pair of a rim-rim contact), the points to 1e-13 rad;
    - a rim is first tried in the 30-degree arc facing the other disk
      (rim_window, exact where it applies: a ball bound proves that the
      full scan would find no nearer point outside it), with Newton
      started from the direction to the other disk;
    - the refinement of a bracketed minimum is safeguarded Newton
      (_refine_rim), which finds the root the Illinois steps found to 1e-13 rad;
    - with a warm start (warm = the rim direction (cos, sin) of A's closest
      point at the pair's last evaluation, kept per pair slot), A's rim is
      searched near it first (rim_warm), before the closed forms: where the
      fixed-point certificate proves the result the closest pair, nothing
      else is evaluated (no closed form can give less). Two stacked floes
      whose lens corner is closest (62 % of the touching pairs of the bench's
      disk pack, which neither closed form decides) thus cost one short
      Newton search a step; a pair a closed form decided hands on no warm
      start, so the next step tries the closed forms first. A warm search
      that starts on a flat minimum (rim_warm_flat) first probes for a lens
      corner next to it (_flat_probe), is left to the closed forms where
      that brackets nothing, and runs in full only where neither applies.
    Returns the above and the warm start for the next evaluation: that of
    the closest point when it is on A's rim and came from a rim search,
    warm_none() when a closed form decided, else the one given."""
    pa = ca
    pb = cb
    warm_out = warm
    if Ra == 0.0 and Rb == 0.0:
        pa = ca
        pb = cb
    else:
        okw = 0
        va = 0
        vb = 0
        a1 = ca
        b1 = cb
        a2 = ca
        b2 = cb
        ga = 1e300
        gb = 1e300
        closed = 0          # 1: the closed forms are evaluated (va, vb)
        if has_warm(warm):
            okw, a1, b1, ga, w, flat = rim_warm_flat(ca, na, Ra, cb, nb, Rb, warm, True)
            if flat == 1:
                # a flat minimum: the closed forms decide it where they
                # apply (exactly), else the full warm search runs
                va, a1, b1, ga, vb, b2, a2, gb = closed_forms(ca, na, Ra, cb, nb, Rb)
                closed = 1
                if va == 0 and vb == 0:
                    okw, a1, b1, ga, w = rim_warm(ca, na, Ra, cb, nb, Rb, warm)
            if okw == 1:            # certified: the closest pair of the two disks (gb stays 1e300)
                warm_out = w
        if okw == 0:
            warm_out = warm_none()        # the closed forms need no warm start (the next step tries them first)
            if closed == 0:
                va, a1, b1, ga, vb, b2, a2, gb = closed_forms(ca, na, Ra, cb, nb, Rb)
        # an invalid closed form has g = 1e300, so a valid one wins the comparison
        if okw == 0 and va == 0 and vb == 0:
            oka, a1, b1, ga = rim_window(ca, na, Ra, cb, nb, Rb)
            if oka == 0:
                a1, b1, ga = rim_scan(ca, na, Ra, cb, nb, Rb, False)
            if is_fixed_point(a1, b1, ca, na, Ra):
                gb = 1e300          # (a1, b1) is the minimum over both disks: B's rim is not searched
            else:
                okb, b2, a2, gb = rim_window(cb, nb, Rb, ca, na, Ra)
                if okb == 0:
                    b2, a2, gb = rim_scan(cb, nb, Rb, ca, na, Ra, False)
            warm_out = warm_none()
            pw = a1
            if ga > gb:
                pw = a2
            if on_rim(pw, ca, Ra):
                warm_out = rim_direction(pw, ca, na)
        if ga <= gb:
            pa = a1
            pb = b1
        else:
            pa = a2
            pb = b2
    face, pc, sn, gap_c = face_lens(ca, na, Ra, cb, nb, Rb, pa, par_tol)
    return pa, pb, face, pc, sn, gap_c, warm_out


@ti.func
def disk_disk_reference(ca, na, Ra, cb, nb, Rb, par_tol):
    """The former disk_disk (both rims always, Illinois refinement), kept as
    the reference disk_disk is tested against (tests/test_geometry.py)."""
    pa = ca
    pb = cb
    if Ra == 0.0 and Rb == 0.0:
        pa = ca
        pb = cb
    else:
        a1, b1, ga = rim_vs_disk(ca, na, Ra, cb, nb, Rb)
        b2, a2, gb = rim_vs_disk(cb, nb, Rb, ca, na, Ra)
        if ga <= gb:
            pa = a1
            pb = b1
        else:
            pa = a2
            pb = b2
    face, pc, sn, gap_c = face_lens(ca, na, Ra, cb, nb, Rb, pa, par_tol)
    return pa, pb, face, pc, sn, gap_c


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


@ti.func
def body_body(ka, ca, na, Ra, kb, cb, nb, Rb, par_tol, with_segments: ti.template(), warm):
    """Closest points between two dynamic cores of kinds ka, kb.
    Returns (pa, pb, edge_a, edge_b, face, pc, sn, gap_c, warm): for a face
    contact pc is the lens centre on A's core, sn the sine of the angle
    between the faces and gap_c the gap measured at pc; warm is the disk
    pair's warm start for its next evaluation (disk_disk_warm)."""
    warm_out = warm
    pa = ca
    pb = cb
    face = 0
    pc = ca
    sn = 0.0
    gap_c = 0.0
    if ti.static(not with_segments):
        pa, pb, face, pc, sn, gap_c, warm_out = disk_disk_warm(ca, na, Ra, cb, nb, Rb, par_tol, warm)
    else:
        if ka == BodyKind.DISK and kb == BodyKind.DISK:
            pa, pb, face, pc, sn, gap_c, warm_out = disk_disk_warm(ca, na, Ra, cb, nb, Rb, par_tol, warm)
        elif ka == BodyKind.DISK:
            s0, s1 = segment_ends(cb, nb, Rb)
            pa, pb, face, pc, sn, gap_c = disk_segment(ca, na, Ra, s0, s1, par_tol)
        elif kb == BodyKind.DISK:
            s0, s1 = segment_ends(ca, na, Ra)
            pb, pa, face, pc, sn, gap_c = disk_segment(cb, nb, Rb, s0, s1, par_tol)
            pc = pa
            face = 0
        else:
            a0, a1 = segment_ends(ca, na, Ra)
            b0, b1 = segment_ends(cb, nb, Rb)
            pa, pb = segment_segment(a0, a1, b0, b1)
            pc = pa
    ea = 1
    eb = 1
    if face == 1:
        ea = 0
        eb = 0
    else:
        if ka == BodyKind.DISK:
            ea = on_rim(pa, ca, Ra)
        if kb == BodyKind.DISK:
            eb = on_rim(pb, cb, Rb)
    return pa, pb, ea, eb, face, pc, sn, gap_c, warm_out


@ti.func
def body_static_segment(ka, ca, na, Ra, s0, s1, par_tol):
    """Closest points between a dynamic core and a static segment, face flag
    and application point."""
    pa = ca
    pb = s0
    face = 0
    pc = ca
    sn = 0.0
    gap_c = 0.0
    if ka == BodyKind.DISK:
        pa, pb, face, pc, sn, gap_c = disk_segment(ca, na, Ra, s0, s1, par_tol)
    else:
        a0, a1 = segment_ends(ca, na, Ra)
        pa, pb = segment_segment(a0, a1, s0, s1)
        pc = pa
    return pa, pb, face, pc, sn, gap_c


@ti.func
def body_plane(ka, ca, na, Ra, p0, m, par_tol):
    pa = ca
    pb = ca
    face = 0
    pc = ca
    sn = 0.0
    gap_c = 0.0
    if ka == BodyKind.DISK:
        pa, pb, face, pc, sn, gap_c = disk_plane(ca, na, Ra, p0, m, par_tol)
    else:
        a0, a1 = segment_ends(ca, na, Ra)
        pa, pb, face, pc, sn, gap_c = segment_plane(a0, a1, p0, m, par_tol)
    return pa, pb, face, pc, sn, gap_c
