"""Closest points of two flat disks (disk_disk_warm): the warm search, the
closed forms, the rim searches, and the lens centre of a face contact.
Lengths in m, angles in rad (docs/physics.md, "Contact detection").
"""
import taichi as ti

from .primitives import on_rim
from .rim import rim_direction, rim_over_face, rim_scan, rim_window
from .warm import has_warm, is_fixed_point, rim_warm, rim_warm_flat, warm_none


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
def nearer_side(a1, b1, ga, a2, b2, gb):
    """The closest points (pa, pb) of the nearer side: (a1, b1) of A's rim
    where its squared distance ga <= gb, else (a2, b2) of B's rim."""
    pa = a2
    pb = b2
    if ga <= gb:
        pa = a1
        pb = b1
    return pa, pb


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
    Where both are valid they give the same distance, and the same points
    where the closest pair is unique."""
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

    The same result as the reference evaluation of the tests (both rims
    always, each the smaller of the closed form and a full rim scan with
    Illinois steps: tests/geometry_reference.py), cheaper in these ways:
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
      (_refine_rim), which finds the root the reference's Illinois steps find to 1e-13 rad;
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
        pa, pb = nearer_side(a1, b1, ga, a2, b2, gb)
    face, pc, sn, gap_c = face_lens(ca, na, Ra, cb, nb, Rb, pa, par_tol)
    return pa, pb, face, pc, sn, gap_c, warm_out
