"""The narrow phase by body kind: a dynamic core against a dynamic core
(body_body), a static segment (body_static_segment) or a plane
(body_plane). Kinds are BodyKind (disk or segment).
"""
import taichi as ti

from ..kinds import BodyKind
from .disk_disk import disk_disk_warm
from .primitives import disk_plane, disk_segment, on_rim, segment_ends, segment_plane, segment_segment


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
