"""The warm search of a disk pair and the certificate that ends it.

A pair keeps, per slot, the rim direction (cos, sin) of A's closest point
at its last evaluation ((0, 0): none). rim_warm_flat searches A's rim from
there by Newton; is_fixed_point certifies the result the closest pair of
the two disks (p = P_A(q) and q = P_B(p)), so nothing else is evaluated.
Lengths in m, angles in rad (docs/physics.md, "Contact detection").
"""
import math

import taichi as ti

from .primitives import _newton_bracket_step, perpendicular_basis, point_disk, turn_to, vec2
from .rim import RIM_SAMPLES, _refine_rim, _rim_eval, _rim_eval2

FIXED_POINT_TOL = 1e-10   # relative to R: p = P_A(q) certifies the closest pair (is_fixed_point)
# warm start of a disk pair's rim search (disk_disk_warm): the rim direction
# (cos, sin) of A's closest point in perpendicular_basis(n_A); (0, 0): none
WARM_ITERS = 8       # Newton steps from a warm start before the full search takes over
WARM_STEP_TOL = 1e-7   # rad: a warm Newton step this small ends the search (rim_warm)
WARM_FLAT = 1e-2     # g'' / R^2 below this at a warm start: a flat minimum, left to the closed forms (rim_warm_flat)
WARM_CERTIFY_STEP = 1e-4   # rad: after a first warm step this small, its point is tested for the certificate (rim_warm)
WARM_FLAT_PROBE = 1e-4   # rad: a warm start on a flat minimum probes this far towards -g' (_flat_probe)


@ti.func
def warm_none():
    """The warm start of a pair with none (disk_disk_warm)."""
    return vec2(0.0, 0.0)


@ti.func
def has_warm(w) -> ti.i32:
    """1 if w is a warm start (a unit rim direction), 0 for warm_none()."""
    return w.norm_sqr() > 0.5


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
    an angle would cost them, and an atan2 to hand it on: 3-5 % of a settled
    4,000-disk step, docs/performance.md): Newton on dg/dphi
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
    1e-14 rad, far below the narrow phase's 1e-9 m, docs/physics.md,
    "Contact detection"; or the
    bracketed refinement's 1e-13 rad) and is a fixed point of the two
    projections (is_fixed_point): then it is the closest pair of the two
    disks, whatever the full searches would do. Where the floes have moved
    little since, this holds for the rim-to-rim minima that neither the
    closed forms nor rim_window take (the corners of the lens of two
    stacked, slightly tilted floes).
    What the certificate accepts after one step is the closest pair to the
    certificate's own bound (see is_fixed_point; its squared distance is
    the reference's to 1e-12, tests/test_geometry_warm.py); its point lies off
    the converged one by about the square of that step (quadratic
    convergence: under 1e-8 rad, 6e-10 m on the paper's floes, within
    the narrow phase's 1e-9 m). Measured on the warm pairs of the bench's settled
    4,000-disk pack: at most 1.1e-10 m, median 3e-13 m, the squared
    distances the same to 9e-13 relative, and the same 8,758 of 8,947
    pairs certified.
    With bail_flat, a first evaluation whose g'' is below WARM_FLAT R^2 (a
    flat minimum: the rim nearly parallel to B's face where it is nearest)
    is handed to _flat_probe, which finds the minimum just past a lens
    corner in a step or two (then certified as above); where the probe
    brackets nothing, the search stops with flat = 1 and ok = 0:
    disk_disk_warm then tries the closed forms, which decide such a pair
    exactly, where Newton on so flat a g takes several steps (without the
    probe, the corners' flat starts would go on to the closed forms and a
    full warm search: 340 against 165-200 ns a pair, docs/performance.md).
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
