"""The reference evaluation of the disk-disk narrow phase, for the tests.

disk_disk_reference evaluates both rims of every pair (rim_vs_disk: the
closed form where it applies, else a full rim scan refined by false
position with the Illinois modification), with none of the shortcuts of
ticeboom.engine.geometry.disk_disk_warm (warm start, certificate, the arc
facing the other disk, Newton); tests/test_geometry_disk_disk.py and
tests/test_geometry_warm.py check that both find the same minimum.
"""
import taichi as ti

from ticeboom.engine.geometry import RIM_ITERS, _rim_eval, face_lens, nearer_side, rim_over_face, rim_scan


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
    with a bisection whenever two steps have not halved the bracket (about
    10 steps on a rim-rim contact): rim_scan's refinement in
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
def rim_vs_disk(c, n, R, cb, nb, Rb):
    """min over the rim of disk (c, n, R) of the distance to disk (cb, nb, Rb),
    as disk_disk_reference evaluates it: closed form when the rim's nearest
    point lies over B's face, else rim_scan with the Illinois refinement.
    Returns (point on the rim, closest point on the other disk, squared distance)."""
    valid, p, q, g = rim_over_face(c, n, R, cb, nb, Rb)
    if valid == 0:
        p, q, g = rim_scan(c, n, R, cb, nb, Rb, _refine_rim_illinois)
    return p, q, g


@ti.func
def disk_disk_reference(ca, na, Ra, cb, nb, Rb, par_tol):
    """disk_disk evaluated the plain way (both rims always, Illinois
    refinement): the reference disk_disk is tested against
    (tests/test_geometry_disk_disk.py)."""
    pa = ca
    pb = cb
    if Ra == 0.0 and Rb == 0.0:
        pa = ca
        pb = cb
    else:
        a1, b1, ga = rim_vs_disk(ca, na, Ra, cb, nb, Rb)
        b2, a2, gb = rim_vs_disk(cb, nb, Rb, ca, na, Ra)
        pa, pb = nearer_side(a1, b1, ga, a2, b2, gb)
    face, pc, sn, gap_c = face_lens(ca, na, Ra, cb, nb, Rb, pa, par_tol)
    return pa, pb, face, pc, sn, gap_c
