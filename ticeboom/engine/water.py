"""Water: buoyancy from look-up tables, streamwise drag by sections (Eq. 4),
cross-stream, vertical and rotational drag per floe (Eq. 5). Still-water
surface z = 0, flat (no slope, no porous flow, as in the paper).

Evaluated in stage 1 for each floe, so a step stays two parallel loops.
Eq. 4 needs section sums over all floes (mean ice x-velocity, floes visible
from the bed); a floe's share at step n uses the sums gathered in step n-1
(double buffer, summed in integer fixed point after the step's parallel
loops: exact, order independent), and
the share goes to the floes that were visible then, so the section's total
drag is exactly Eq. 4.
"""
import math

import taichi as ti

from . import quaternion as quat

vec3 = ti.math.vec3
EZ = vec3(0.0, 0.0, 1.0)
FIX = 2.0 ** 32          # fixed-point scale for section sums (m/s and m^2) at length_scale 1 (WaterParams)


@ti.func
def buoyancy_lookup(s: ti.template(), i, x, n):
    """Submerged volume [m^3] and centre of buoyancy (world) of floe i from
    its table (bilinear in depth of centre and tilt). The table is for tilt
    in [0, pi/2]; a floe upside down uses -n."""
    sh = s.body_shape[i]
    nn = n
    if n[2] < 0.0:
        nn = -n
    tilt = ti.acos(ti.min(nn[2], 1.0))
    fz = (x[2] - s.tab_zc0[sh]) / s.tab_dzc[sh]
    ft = tilt / s.tab_dtilt[sh]
    nd = s.tab_nd[sh]
    nt = s.tab_nt[sh]
    off = s.tab_off[sh]                   # table sh: entry (depth iz, tilt it, c) at off + 3 (iz nt + it) + c
    fz = ti.math.clamp(fz, 0.0, nd - 1.0)
    ft = ti.math.clamp(ft, 0.0, nt - 1.0)
    iz = ti.min(ti.cast(ti.floor(fz), ti.i32), nd - 2)
    it = ti.min(ti.cast(ti.floor(ft), ti.i32), nt - 2)
    az = fz - iz
    at = ft - it
    k00 = off + 3 * (iz * nt + it)
    k10 = k00 + 3 * nt
    r = vec3(0.0)
    for c in ti.static(range(3)):
        r[c] = ((1 - az) * (1 - at) * s.tab[k00 + c] + az * (1 - at) * s.tab[k10 + c]
                + (1 - az) * at * s.tab[k00 + 3 + c] + az * at * s.tab[k10 + 3 + c])
    # in-plane direction pointing most downward
    t = -(EZ - nn[2] * nn)
    tl = t.norm()
    tdir = vec3(0.0)
    if tl > 1e-12:
        tdir = t / tl
    return r[0], x + r[1] * tdir + r[2] * nn


@ti.func
def section_of(s: ti.template(), x) -> ti.i32:
    k = -1
    f = (x[0] - s.sec_x0[None]) / s.sec_dx[None]
    if f >= 0.0 and f < s.n_sections:
        k = ti.cast(ti.floor(f), ti.i32)
    return k


@ti.func
def visible_from_bed(s: ti.template(), i, x) -> ti.i32:
    """1 if no neighbouring floe body lies on the vertical line below the
    centre of floe i (paper: "visible from a point on the channel bed directly
    beneath the floe"). Neighbours are the Verlet-list partners: the lists
    keep every disk whose centre is within max(R1 + R2) + skin horizontally
    (neighbours.keep_pair), so a floe below is seen up to the bounding-sphere
    reach (about 130 mm down for the paper's floes) even when no contact is
    possible."""
    vis = 1
    for k in range(s.pair_count[i]):
        if covers_below(s, s.pair_j[i, k], x):
            vis = 0
            break
    if vis == 1:
        for r in range(s.rev_count[i]):
            if covers_below(s, s.rev_ref[i, r] // s.max_pairs, x):
                vis = 0
                break
    return vis


@ti.func
def covers_below(s: ti.template(), j, x) -> ti.i32:
    """Does body j cross the vertical line through x below x?"""
    hit = 0
    xj = s.body_x[j]
    dh = ti.math.vec2(x[0] - xj[0], x[1] - xj[1])
    Rj = s.body_R1[j] + s.body_R2[j]
    # the line meets j's plane |dh| or more from j's centre, so beyond Rj it
    # misses whatever j's tilt (the usual case: floes side by side), and j's
    # orientation is not needed (a bound only: the exact test below decides)
    if dh.norm_sqr() <= Rj * Rj * (1.0 + 1e-9):
        nj = s.body_n[j]
        if nj[2] * nj[2] > 1e-6:
            zs = xj[2] - (dh[0] * nj[0] + dh[1] * nj[1]) / nj[2]      # line meets the core's plane
            p = vec3(x[0], x[1], zs)
            if zs < x[2] and (p - xj).norm() <= Rj:
                hit = 1
    return hit


@ti.func
def section_sums(s: ti.template(), parity):
    """The section sums of this step (read by the next), from what each floe
    recorded in stage 1: floes, visible floes, x-velocity and visible area
    per section. One serial pass after the two parallel loops, in integer
    fixed point (exact), instead of shared atomics from every floe (measured
    the same speed within noise on a flume checkpoint, docs/performance.md)."""
    for k in range(s.n_sections):
        s.sec_cnt[parity, k] = 0
        s.sec_vis[parity, k] = 0
        s.sec_vx[parity, k] = 0
        s.sec_area[parity, k] = 0
    for i in range(s.n):
        k = s.body_sec[i]
        if s.body_active[i] == 1 and k >= 0:
            s.sec_cnt[parity, k] += 1
            s.sec_vx[parity, k] += ti.cast(s.body_sec_vx[i] * s.sec_fix_v[None], ti.i64)
            if s.body_vis[i] == 1:
                R = s.body_R1[i] + s.body_R2[i]
                s.sec_vis[parity, k] += 1
                s.sec_area[parity, k] += ti.cast(math.pi * R * R * s.sec_fix_a[None], ti.i64)


@ti.func
def drag_and_buoyancy(s: ti.template(), i, x, n, v, w_world, parity):
    """Water on floe i: (buoyancy force, its moment, drag force, drag moment),
    world frame. v, w_world: velocities at the force time. Also records the
    floe in this step's section sums (read by the next step) and its
    buoyancy potential."""
    fbuo = vec3(0.0)
    tbuo = vec3(0.0)
    f = vec3(0.0)
    t = vec3(0.0)
    rho_w = s.rho_w[None]
    g = -s.gravity[None][2]
    cd = s.cd[None]
    R = s.body_R1[i] + s.body_R2[i]
    V = s.body_volume[i]
    frac = 0.0
    u_buoy = 0.0
    if ti.static(s.has_buoyancy):
        if s.body_shape[i] >= 0:
            vsub, cb = buoyancy_lookup(s, i, x, n)
            fbuo = vec3(0.0, 0.0, rho_w * g * vsub)
            tbuo = (cb - x).cross(fbuo)
            u_buoy = -rho_w * g * vsub * cb[2]         # hydrostatic potential -rho g int z dV
            frac = vsub / V
    is_disk = s.body_kind[i] == 0
    # Eq. 4: this floe's share of its section's drag from last step's sums
    prev = 1 - parity
    k_old = s.body_sec[i]
    c_imp = 0.0                                   # d(share)/d(vx) [kg/s] (drag_scheme "implicit")
    if k_old >= 0 and s.body_vis[i] == 1:
        nv = s.sec_vis[prev, k_old]
        cnt = s.sec_cnt[prev, k_old]
        if nv > 0 and cnt > 0:
            vx = ti.cast(s.sec_vx[prev, k_old], ti.f64) / (s.sec_fix_v[None] * cnt)
            area = s.sec_width[None] * s.sec_dx[None]
            if ti.static(s.covered_area):
                area = ti.min(area, ti.cast(s.sec_area[prev, k_old], ti.f64) / (s.sec_fix_a[None] * s.sec_cover[None]))
            rel = s.vw[None] - vx
            dx = 0.5 * area * cd * rho_w * rel * ti.abs(rel)                # Eq. 4
            # the share: the shear acts per unit area, so each visible floe takes
            # its planar area's part (exactly 1 / nv for equal floes, the paper's)
            share = dx / nv
            part = 1.0 / nv                                                  # this floe's part of D
            if ti.static(not s.equal_floes):
                a_i = ti.cast(ti.cast(math.pi * R * R * s.sec_fix_a[None], ti.i64), ti.f64)
                sec_a = ti.cast(s.sec_area[prev, k_old], ti.f64)
                share = dx * a_i / sec_a
                part = a_i / sec_a
            f[0] += share
            if ti.static(s.drag_implicit):
                # its part of D's slope in the section's mean x-velocity, taken
                # as the slope in the floe's own velocity: exact for a floe
                # alone in its section, the case the one-step lag makes unstable
                c_imp = -area * cd * rho_w * ti.abs(rel) * part
            if ti.static(s.drag_underside):
                # the shear acts on the lower face: R2 below the centre along
                # the upward normal, so it carries the moment r x F
                up = n
                if n[2] < 0.0:
                    up = -n
                t += (-s.body_R2[i] * up).cross(vec3(share, 0.0, 0.0))
    # Eq. 5: cross-stream and vertical drag against still water, scaled by the
    # submerged fraction (a floe above the water feels none). A boom log
    # (segment) uses its side area 2 (L + r) x 2 r and no rotational drag.
    A = math.pi * R * R
    if not is_disk:
        A = 4.0 * s.body_R2[i] * R
    c5 = 0.5 * A * cd * rho_w * frac
    f[1] -= c5 * v[1] * ti.abs(v[1])
    f[2] -= c5 * v[2] * ti.abs(v[2])
    # rotational drag: the quadratic law integrated over the face (radius R):
    # tilting  T = -(4/15) Cd rho_w R^5 w|w|,  spinning  T = -(pi/5) Cd rho_w R^5 w|w|
    wb = quat.rotate_inv(s.body_q[i], w_world)
    R5 = R ** 5 * cd * rho_w * frac
    if not is_disk:
        R5 = 0.0
    tb = vec3(-(4.0 / 15.0) * R5 * wb[0] * ti.abs(wb[0]), -(4.0 / 15.0) * R5 * wb[1] * ti.abs(wb[1]),
              -(math.pi / 5.0) * R5 * wb[2] * ti.abs(wb[2]))
    t += quat.rotate(s.body_q[i], tb)
    # record this floe in this step's sums
    k = -1
    if is_disk:
        k = section_of(s, x)
    vis = 0
    if k >= 0:
        vis = visible_from_bed(s, i, x)
    if ti.static(s.drag_implicit):
        s.body_drag_c[i] = c_imp
        s.body_drag_vref[i] = s.body_sec_vx[i]    # the x-velocity this floe gave last step's sums
    s.body_sec[i] = k
    s.body_vis[i] = vis
    s.body_sec_vx[i] = v[0]                       # summed by section_sums at the end of the step
    s.body_e_buoy[i] = u_buoy
    return fbuo, tbuo, f, t
