"""Broad phase: uniform grid over body centres and Verlet lists with a skin.

Pairs are kept in *half lists* (body i stores its neighbours j > i, sorted by
j) and each body keeps a *reverse list* of the (i, slot) pairs it appears in,
sorted by i. The step gathers forces through these lists in a fixed order, so
results do not depend on thread scheduling. Lists are rebuilt only when some
body's surface may have moved half the skin (translation plus rim chord of
the rotation since the last build); tangential history is carried from the
old lists to the new ones.

Static segments are registered once, on the host, in the grid's (x, y)
columns that their inflated bounding box covers.
"""

import numpy as np


def static_columns(seg_a, seg_b, seg_radius, lo, cell, nx, ny, reach):
    """CSR lists of static segments per (x, y) grid column.

    A segment is listed in every column that its bounding box, grown by its
    radius and `reach` (largest body bounding radius + skin), touches.
    Returns (start (nx*ny+1,), items) as int32 arrays.
    """
    cols = [[] for _ in range(nx * ny)]
    for s in range(len(seg_radius)):
        grow = seg_radius[s] + reach
        bl = np.minimum(seg_a[s], seg_b[s])[:2] - grow
        bh = np.maximum(seg_a[s], seg_b[s])[:2] + grow
        i0, j0 = np.clip(((bl - lo[:2]) // cell).astype(int), 0, [nx - 1, ny - 1])
        i1, j1 = np.clip(((bh - lo[:2]) // cell).astype(int), 0, [nx - 1, ny - 1])
        for ix in range(i0, i1 + 1):
            for iy in range(j0, j1 + 1):
                cols[ix * ny + iy].append(s)
    start = np.zeros(nx * ny + 1, np.int32)
    start[1:] = np.cumsum([len(c) for c in cols])
    items = np.array([s for c in cols for s in c] or [0], np.int32)
    return start, items, max((len(c) for c in cols), default=0)


# ---------------------------------------------------------------- Taichi stages
import taichi as ti  # noqa: E402

from .kinds import BodyKind  # noqa: E402


@ti.func
def cell_coords(s: ti.template(), x):
    c = ti.cast(ti.floor((x - s.grid_lo) / s.cell_size), ti.i32)
    return ti.math.clamp(c, 0, s.grid_dims - 1)


@ti.func
def cell_index(s: ti.template(), c):
    return (c[0] * s.grid_dims[1] + c[1]) * s.grid_dims[2] + c[2]


@ti.func
def save_old_lists(s: ti.template(), i):
    """Stage R1: keep the old lists and their history; empty reverse lists."""
    s.old_count[i] = s.pair_count[i]
    for k in range(s.pair_count[i]):
        s.old_j[i, k] = s.pair_j[i, k]
        s.old_ft[i, k] = s.pair_ft[i, k]
        s.old_force[i, k] = s.pair_force[i, k]
        s.old_delta[i, k] = s.pair_delta[i, k]
        if ti.static(not s.spheres_only):
            s.old_warm[i, k] = s.pair_warm[i, k]
            s.old_arm[i, k] = s.pair_arm_a[i, k]
        if ti.static(s.contact_cache):
            s.old_pa[i, k] = s.pair_pa[i, k]
            s.old_pb[i, k] = s.pair_pb[i, k]
            s.old_rel[i, k] = s.pair_rel[i, k]
            s.old_qr[i, k] = s.pair_qr[i, k]
            s.old_epa[i, k] = s.pair_epa[i, k]
            s.old_epb[i, k] = s.pair_epb[i, k]
    s.old_scount[i] = s.spair_count[i]
    for k in range(s.spair_count[i]):
        s.old_sid[i, k] = s.spair_id[i, k]
        s.old_sft[i, k] = s.spair_ft[i, k]
        s.old_sforce[i, k] = s.spair_force[i, k]
        s.old_scp[i, k] = s.spair_cp[i, k]
        s.old_sdelta[i, k] = s.spair_delta[i, k]
    s.rev_count[i] = 0


@ti.func
def within_reach(s: ti.template(), i, j, d, skin) -> ti.i32:
    """Bounding spheres of i and j (centre offset d = xj - xi) within skin."""
    r = s.body_rho[i] + s.body_rho[j] + skin
    return d.norm_sqr() < r * r


@ti.func
def slabs_overlap(s: ti.template(), i, j, d, skin) -> ti.i32:
    """Two disks: |d.ni| <= R2i + R1j |ni x nj| + R2j + skin, both ways."""
    ni = s.body_n[i]
    nj = s.body_n[j]
    sn = ni.cross(nj).norm()
    return ti.abs(d.dot(ni)) <= s.body_R2[i] + s.body_R1[j] * sn + s.body_R2[j] + skin and \
        ti.abs(d.dot(nj)) <= s.body_R2[j] + s.body_R1[i] * sn + s.body_R2[i] + skin


@ti.func
def may_touch(s: ti.template(), i, j, skin) -> ti.i32:
    """Could bodies i and j touch before the next rebuild? Bounding spheres,
    then for two disks the slab test."""
    d = s.body_x[j] - s.body_x[i]
    ok = within_reach(s, i, j, d, skin)
    if ti.static(not s.spheres_only):
        if ok and s.body_kind[i] == BodyKind.DISK and s.body_kind[j] == BodyKind.DISK:
            ok = slabs_overlap(s, i, j, d, skin)
    return ok


@ti.func
def keep_pair(s: ti.template(), i, j, skin) -> ti.i32:
    """Does the pair (i, j) go into the lists? Within reach, and for two
    disks either they may touch (the slab test), or one may cover the
    vertical line through the other's centre before the next rebuild
    (Eq. 4's visibility from the bed, water.visible_from_bed, looks at list
    partners): centres within max(R1 + R2) + skin horizontally. The second
    keeps floes stacked with a gap wider than the skin."""
    d = s.body_x[j] - s.body_x[i]
    ok = within_reach(s, i, j, d, skin)
    if ti.static(not s.spheres_only):    # two spheres within reach pass both tests
        if ok and s.body_kind[i] == BodyKind.DISK and s.body_kind[j] == BodyKind.DISK:
            r = ti.max(s.body_rho[i], s.body_rho[j]) + skin
            ok = d[0] * d[0] + d[1] * d[1] <= r * r or slabs_overlap(s, i, j, d, skin)
    return ok


@ti.func
def planes_within_reach(s: ti.template(), i, skin) -> ti.i32:
    """Bit mask of the planes that body i may touch (active or not) while it
    moves less than the skin (motion.move_body checks it): a core point
    within R2 + skin in front, or less than depth + skin behind. A plane
    outside it is not looked at by stage 1 until the next build; its slot is
    already empty (a contact ends at R2)."""
    mask = 0
    R1 = s.body_R1[i]
    R2 = s.body_R2[i]
    for p in range(s.n_planes):
        sc = (s.body_x[i] - s.plane_point[p]).dot(s.plane_normal[p])
        if sc - R1 < R2 + skin and sc + R1 > -s.plane_depth[p] - skin:
            mask |= 1 << p
    return mask


@ti.func
def build_lists(s: ti.template(), i, skin):
    """Stage R4: the half list of body i (sorted by j), its static segments,
    history carried from the old lists, reverse entries on the partners."""
    ci = cell_coords(s, s.body_x[i])
    cnt = 0
    for dx, dy, dz in ti.ndrange((-1, 2), (-1, 2), (-1, 2)):
        c = ci + ti.math.ivec3(dx, dy, dz)
        if (c >= 0).all() and (c < s.grid_dims).all():
            cell = cell_index(s, c)
            for r in range(s.cell_start[cell], s.cell_start[cell + 1]):
                j = s.cell_items[r]
                if j > i and keep_pair(s, i, j, skin):
                    if cnt < s.max_pairs:
                        # insertion keeps the list sorted by j
                        k = cnt
                        while k > 0 and s.pair_j[i, k - 1] > j:
                            s.pair_j[i, k] = s.pair_j[i, k - 1]
                            k -= 1
                        s.pair_j[i, k] = j
                    cnt += 1
    if cnt > s.max_pairs:                     # recorded only when over (the host names the limit)
        ti.atomic_max(s.overflow[0], cnt)
    cnt = ti.min(cnt, s.max_pairs)
    s.pair_count[i] = cnt
    # carry history: both lists sorted, merge
    o = 0
    for k in range(cnt):
        j = s.pair_j[i, k]
        ft = ti.math.vec3(0.0)
        while o < s.old_count[i] and s.old_j[i, o] < j:
            o += 1
        found = o < s.old_count[i] and s.old_j[i, o] == j
        force = ti.math.vec3(0.0)              # the last step's record goes with its pair (a new one: apart)
        delta = 0.0
        if found:
            ft = s.old_ft[i, o]
            force = s.old_force[i, o]
            delta = s.old_delta[i, o]
        s.pair_ft[i, k] = ft
        s.pair_force[i, k] = force
        s.pair_delta[i, k] = delta
        if ti.static(not s.spheres_only):            # the rim search's warm start goes with its pair
            warm = ti.math.vec2(0.0)          # (geometry.warm_none)
            arm = ti.math.vec3(0.0)
            if found:
                warm = s.old_warm[i, o]
                arm = s.old_arm[i, o]
            s.pair_warm[i, k] = warm
            s.pair_arm_a[i, k] = arm
        if ti.static(s.contact_cache):           # the resting-pair geometry goes with its pair
            s.pair_epa[i, k] = -1
            if found:
                s.pair_pa[i, k] = s.old_pa[i, o]
                s.pair_pb[i, k] = s.old_pb[i, o]
                s.pair_rel[i, k] = s.old_rel[i, o]
                s.pair_qr[i, k] = s.old_qr[i, o]
                s.pair_epa[i, k] = s.old_epa[i, o]
                s.pair_epb[i, k] = s.old_epb[i, o]
        r = ti.atomic_add(s.rev_count[j], 1)
        if r < s.max_pairs:
            s.rev_ref[j, r] = i * s.max_pairs + k
        else:
            ti.atomic_max(s.overflow[1], r + 1)
    s.body_x_ref[i] = s.body_x[i]
    s.body_q_ref[i] = s.body_q[i]
    if ti.static(s.plane_lists):
        s.body_planes[i] = planes_within_reach(s, i, skin)
    if ti.static(s.n_segs > 0):
        col = ci[0] * s.grid_dims[1] + ci[1]
        sc = 0
        for r in range(s.col_start[col], s.col_start[col + 1]):
            g = s.col_items[r]
            a = s.seg_a[g]
            ab = s.seg_b[g] - a
            t = ti.math.clamp((s.body_x[i] - a).dot(ab) / ti.max(ab.norm_sqr(), 1e-300), 0.0, 1.0)
            if (s.body_x[i] - a - t * ab).norm() < s.body_rho[i] + s.seg_radius[g] + skin:
                if sc < s.max_spairs:
                    s.spair_id[i, sc] = g
                sc += 1
        if sc > s.max_spairs:
            ti.atomic_max(s.overflow[2], sc)
        sc = ti.min(sc, s.max_spairs)
        s.spair_count[i] = sc
        o = 0
        for k in range(sc):
            g = s.spair_id[i, k]
            ft = ti.math.vec3(0.0)
            f = ti.math.vec3(0.0)
            cp = ti.math.vec3(0.0)
            delta = 0.0
            while o < s.old_scount[i] and s.old_sid[i, o] < g:
                o += 1
            if o < s.old_scount[i] and s.old_sid[i, o] == g:
                ft = s.old_sft[i, o]
                f = s.old_sforce[i, o]
                cp = s.old_scp[i, o]
                delta = s.old_sdelta[i, o]
            s.spair_ft[i, k] = ft
            s.spair_force[i, k] = f
            s.spair_cp[i, k] = cp
            s.spair_delta[i, k] = delta


@ti.func
def sort_reverse(s: ti.template(), i):
    """Stage R5: reverse list of body i sorted by owner (fixed gather order)."""
    n = ti.min(s.rev_count[i], s.max_pairs)
    s.rev_count[i] = n
    for a in range(1, n):
        v = s.rev_ref[i, a]
        k = a
        while k > 0 and s.rev_ref[i, k - 1] > v:
            s.rev_ref[i, k] = s.rev_ref[i, k - 1]
            k -= 1
        s.rev_ref[i, k] = v
