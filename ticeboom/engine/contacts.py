"""Stage 1 of a step: contact forces on each body from its own pairs and the
static bodies (narrow phase from geometry; each contact's frame, guard and
law from contact_point and contact_law; a scene of spheres' pairs from
spheres).

Body i evaluates the pairs (i, j > i) of its half list and stores, per slot,
the force on i, the lever arms, the overlap and the tangential history.
The pair forces and moments on each body are summed in integer fixed point
(pair_sums), so that the serial step, the team step on any number of
threads and the parallel step give the same sums bit for bit.
Its contacts with static segments and planes are summed into
body_f_static / body_t_static and kept per slot; their reactions are summed
into the static bodies' loads in integer fixed point, so loads are exact
sums independent of thread order: as each contact is evaluated where stage 1
is one serial task (the fused step) or on a GPU (native atomics), and
after the parallel loops of a multi-threaded CPU step (static_loads, in the
serial stage 3), so that no thread waits on another's cache line (a bed
under a thousand bodies was one shared row; runtime.serial_loads).
Dissipated energies are accumulated per body (unless
Numerics.energy_bookkeeping is False), written as e = e + de: a
field's `+=` is an atomic operation in a parallel loop (for a float, a
compare-and-swap loop), and each body's entries are written by its own task
alone.
"""
import taichi as ti

from . import geometry as geo
from . import neighbours
from . import quaternion as quat
from . import tethers
from . import water
from .contact_point import contact_frame, face_blend, guard_overlap, predicted_motion, resolve
from .kinds import BodyKind
from .pair_sums import add_pair_sums
from .spheres import sphere_pairs

vec3 = ti.math.vec3
EZ = vec3(0.0, 0.0, 1.0)
LOAD_SCALE = 2.0 ** 40   # fixed point for static loads: 1 unit = 2^-40 N (or N m)


@ti.func
def record_load(s: ti.template(), rec, g, f, moment):
    """Add (f, moment) to static body g's load for the current step."""
    for c in ti.static(range(3)):
        ti.atomic_add(s.load_hist[rec, g, c], ti.cast(f[c] * LOAD_SCALE, ti.i64))
        ti.atomic_add(s.load_hist[rec, g, 3 + c], ti.cast(moment[c] * LOAD_SCALE, ti.i64))


@ti.func
def listed_planes(s: ti.template(), i) -> ti.i32:
    """Bit mask of the planes stage 1 looks at for body i: those within reach
    at the last build (neighbours.planes_within_reach), or all."""
    listed = -1
    if ti.static(s.plane_lists):
        listed = s.body_planes[i]
    return listed


def loads_inline(s, scatter: bool) -> bool:
    """Compile time (inside ti.static): are static loads recorded as stage 1
    evaluates each contact? Where stage 1 is one serial task (scatter) or
    off a CPU; else static_loads sums them in stage 3."""
    return bool(scatter or not s.serial_loads)


@ti.func
def static_loads(s: ti.template(), rec):
    """The loads of this step on the planes and static segments (row rec):
    the reactions of the touching slots stage 1 kept, body by body. One
    serial pass (stage 3)."""
    for i in range(s.n):
        if s.body_active[i] == 1:
            if ti.static(s.n_segs > 0):
                for k in range(s.spair_count[i]):
                    if s.spair_delta[i, k] > 0.0:
                        g = s.spair_id[i, k]
                        f = s.spair_force[i, k]
                        mid = 0.5 * (s.seg_a[g] + s.seg_b[g])
                        record_load(s, rec, s.n_planes + g, -f, (s.spair_cp[i, k] - mid).cross(-f))
            if ti.static(s.n_planes > 0):
                listed = listed_planes(s, i)
                for p in range(s.n_planes):
                    if (listed >> p) & 1 == 1 and s.plane_delta[i, p] > 0.0:
                        f = s.plane_force[i, p]
                        record_load(s, rec, p, -f, (s.plane_cp[i, p] - s.plane_point[p]).cross(-f))


@ti.func
def relative_pose(s: ti.template(), i, j, xi, xj):
    """Pose of body j relative to body i: the offset of its centre in i's
    frame [m] and the relative quaternion q_i^-1 (x) q_j."""
    qi = s.body_q[i]
    return quat.rotate_inv(qi, xj - xi), quat.mul(ti.math.vec4(qi[0], -qi[1], -qi[2], -qi[3]), s.body_q[j])


@ti.func
def pose_drift(rel, qr, rel0, qr0, R1j):
    """Largest displacement of a core point of j, seen from i's frame, between
    relative poses (rel0, qr0) and (rel, qr) [m]: the offset change plus the
    chord 2 R1j sin(theta/2) of the relative rotation (|qr . qr0| = cos(theta/2))."""
    c = ti.min(ti.abs(qr.dot(qr0)), 1.0)
    return (rel - rel0).norm() + 2.0 * R1j * ti.sqrt(ti.max(0.0, 1.0 - c * c))


@ti.func
def pair_geometry(s: ti.template(), i, k, j, ki, xi, ni, R1i, xj, nj, tol):
    """geo.body_body for slot k of body i (partner j), or, with the
    resting-pair shortcut (Numerics.reuse_distance), the slot's closest points
    of an earlier step carried rigidly with both bodies. They are used while
    the pose of j relative to i has moved every core point of j by less than
    reuse_distance (seen from i's frame) since they were computed, neither
    body was moved by the host since, and the pair is not a face contact (the
    lens geometry is recomputed every step; a contact that turned into a face
    contact is evaluated afresh). The geometry of two cores depends only on
    their relative pose, so a pair carried along together (a jam creeping as
    a block) keeps its closest points however far it moves.
    Returns the geometry and 1 if it was computed afresh."""
    kj = s.body_kind[j]
    R1j = s.body_R1[j]
    pa = xi
    pb = xj
    ea = 1
    eb = 1
    face = 0
    pc = xi
    sn = 0.0
    gap_c = 0.0
    fresh = 1
    rel = xj - xi
    qr = ti.math.vec4(1.0, 0.0, 0.0, 0.0)
    if ti.static(s.spheres_only):
        fresh = 1      # two spheres: the centres are the closest points (disk_disk with R1 = 0)
    elif ti.static(s.contact_cache):
        rel, qr = relative_pose(s, i, j, xi, xj)
        if (s.pair_epa[i, k] == s.body_epoch[i] and s.pair_epb[i, k] == s.body_epoch[j]
                and pose_drift(rel, qr, s.pair_rel[i, k], s.pair_qr[i, k], R1j) <= s.reuse[None]):
            pa = xi + quat.rotate(s.body_q[i], s.pair_pa[i, k])
            pb = xj + quat.rotate(s.body_q[j], s.pair_pb[i, k])
            face, pc, sn, gap_c = geo.face_lens(xi, ni, R1i, xj, nj, R1j, pa, tol)
            if face == 0:
                fresh = 0
                ea = geo.on_rim(pa, xi, R1i)
                eb = geo.on_rim(pb, xj, R1j)
    if ti.static(not s.spheres_only):
        if fresh == 1:
            pa, pb, ea, eb, face, pc, sn, gap_c, warm = geo.body_body(
                ki, xi, ni, R1i, kj, xj, nj, R1j, tol, s.has_segment_bodies, s.pair_warm[i, k])
            s.pair_warm[i, k] = warm
            if ti.static(s.contact_cache):
                s.pair_epa[i, k] = -1
                if face == 0 and ki == BodyKind.DISK and kj == BodyKind.DISK:
                    s.pair_pa[i, k] = quat.rotate_inv(s.body_q[i], pa - xi)
                    s.pair_pb[i, k] = quat.rotate_inv(s.body_q[j], pb - xj)
                    s.pair_rel[i, k] = rel
                    s.pair_qr[i, k] = qr
                    s.pair_epa[i, k] = s.body_epoch[i]
                    s.pair_epb[i, k] = s.body_epoch[j]
    return pa, pb, ea, eb, face, pc, sn, gap_c, fresh


@ti.func
def body_contacts(s: ti.template(), i, rec, parity, scatter: ti.template(), lo, hi, keep):
    """All forces on body i for this step except gravity (stage 1): contacts,
    then water. Body i belongs to the range lo <= i < hi of bodies that one
    task evaluates in turn; each pair's share on i, and the reaction on j
    where j < hi, go to their accumulators (body_f_pair, in fixed point);
    what j cannot get that way is left in the slot for stage 2's gather
    (motion.gather_forces; body_lo). With scatter (one serial task for all
    bodies, lo = 0, hi = n), every reaction goes to its accumulator.
    keep = 1: also store each disk pair's force and lever arm in its slot
    for the host (Simulation.contacts); a launch of many steps keeps them in
    its last step only (nothing else reads them but the gather; on a
    settled 4,000-sphere step this measured 712-774 against 738-800 us).
    A scene of spheres stores them every step, for the pass that sums them
    (sphere_pairs), except with local buffers (Simulation.slot_buffers),
    where keep governs them too."""
    dt = s.dt[None]
    kt = s.kt[None]
    half_inv_kt = 0.5 / kt               # a released tangential spring gives back |F_t|^2 / (2 k_t)
    tol = s.par_tol[None]
    tau = s.face_angle[None]
    xi = s.body_x[i]
    ni = s.body_n[i]
    vi, wi = predicted_motion(s, i)
    ki = s.body_kind[i]
    R1i = s.body_R1[i]
    R2i = s.body_R2[i]
    mi = s.body_material[i]
    e_damp = 0.0
    e_slip = 0.0
    n_fresh = 0
    n_reused = 0
    scale = s.pair_fix[None]
    f_own = ti.Vector([0, 0, 0], ti.i64)        # i's share of its own pairs (fixed point)
    t_own = ti.Vector([0, 0, 0], ti.i64)
    if ti.static(not scatter):
        s.body_lo[i] = lo
    if ti.static(s.spheres_only):
        f_own, t_own, e_damp, e_slip, n_fresh = sphere_pairs(s, i, hi, keep, xi, vi, wi, R2i, mi, scale, half_inv_kt)
    else:
        for k in range(s.pair_count[i]):
            j = s.pair_j[i, k]
            xj = s.body_x[j]
            ft_old = s.pair_ft[i, k]
            f = vec3(0.0)
            ft = vec3(0.0)
            cp = xi
            delta = 0.0
            p_damp = 0.0
            slip = ft_old.norm_sqr() * half_inv_kt        # released if the pair is apart
            if neighbours.may_touch(s, i, j, 0.0):       # cheap bounds before the narrow phase
                nj = s.body_n[j]
                vj, wj = predicted_motion(s, j)
                mj = s.body_material[j]
                pa, pb, ea, eb, face, pc, sn, gap_c, fresh = pair_geometry(s, i, k, j, ki, xi, ni, R1i, xj, nj, tol)
                n_fresh += fresh
                n_reused += 1 - fresh
                n, delta, cp = contact_frame(pa, pb, R2i, s.body_R2[j], xi - xj,
                                             face, pc, sn, gap_c, tau)
                guard_overlap(s, i, delta, R2i + s.body_R2[j])
                touching, f, delta, ft, p_damp, slip2 = resolve(
                    s, n, delta, cp, xi, vi, wi, xj, vj, wj,
                    ft_old, s.mu_flat[mi, mj], s.mu_edge[mi, mj], ea, eb)
                if touching == 1:
                    slip = slip2
            if keep == 1 or j >= hi:                      # the host's, or the gather's
                s.pair_force[i, k] = f
            if keep == 1:
                s.pair_arm_a[i, k] = cp - xi              # read by the host (Simulation.contacts)
            if ti.static(not scatter):
                if j >= hi:                               # what the gather alone reads
                    s.pair_arm_b[i, k] = cp - xj
            if delta > 0.0:                               # (apart, the pair adds zeros)
                # the moments on i and on j, as the gather forms them (motion.gather_forces)
                f_own, t_own = add_pair_sums(s, j, hi, scale, f, (cp - xi).cross(f), -(cp - xj).cross(f),
                                             f_own, t_own)
            s.pair_delta[i, k] = delta
            s.pair_ft[i, k] = ft
            e_damp += p_damp * dt
            e_slip += slip
    s.body_f_pair[i] = s.body_f_pair[i] + f_own
    s.body_t_pair[i] = s.body_t_pair[i] + t_own
    if ti.static(s.contact_cache):
        s.reuse_count[i, 0] = s.reuse_count[i, 0] + n_fresh
        s.reuse_count[i, 1] = s.reuse_count[i, 1] + n_reused
    fs = vec3(0.0)
    ts = vec3(0.0)
    zero = vec3(0.0)
    if ti.static(s.n_segs > 0):
        for k in range(s.spair_count[i]):
            g = s.spair_id[i, k]
            a0 = s.seg_a[g]
            a1 = s.seg_b[g]
            pa, pb, face, pc, sn, gap_c = geo.body_static_segment(ki, xi, ni, R1i, a0, a1, tol)
            ea = 1
            if face == 1:
                ea = 0
            elif ki == 0:
                ea = geo.on_rim(pa, xi, R1i)
            ms = s.seg_material[g]
            ft_old = s.spair_ft[i, k]
            n, delta, cp = contact_frame(pa, pb, R2i, s.seg_radius[g], EZ, face, pc, sn, gap_c, tau)
            guard_overlap(s, i, delta, R2i + s.seg_radius[g])
            touching, f, delta, ft, p_damp, slip = resolve(
                s, n, delta, cp, xi, vi, wi, pb, zero, zero,
                ft_old, s.mu_flat[mi, ms], s.mu_edge[mi, ms], ea, 1)
            if touching == 0:
                slip = ft_old.norm_sqr() * half_inv_kt
            s.spair_ft[i, k] = ft
            s.spair_delta[i, k] = delta
            s.spair_force[i, k] = f
            s.spair_cp[i, k] = cp
            if touching == 1:
                fs += f
                ts += (cp - xi).cross(f)
                if ti.static(loads_inline(s, scatter)):
                    if rec >= 0:
                        record_load(s, rec, s.n_planes + g, -f, (cp - 0.5 * (a0 + a1)).cross(-f))
            e_damp += p_damp * dt
            e_slip += slip
    listed = listed_planes(s, i)
    if ti.static(s.n_planes > 0):
        for p in range(s.n_planes):
            if (listed >> p) & 1 == 0:
                continue
            ft_old = s.plane_ft[i, p]
            touching = 0
            f = vec3(0.0)
            cp = xi
            delta = 0.0
            ft = vec3(0.0)
            p_damp = 0.0
            slip = 0.0
            m = s.plane_normal[p]
            p0 = s.plane_point[p]
            sc = (xi - p0).dot(m)            # every core point lies within R1 of the centre
            near = 0
            if s.plane_active[p] == 1 and sc - R1i < R2i and sc + R1i > -s.plane_depth[p]:
                near = 1
            if near == 1:
                # signed distance along the plane normal: a core that crossed
                # the plane still gets pushed back out
                gap = sc                       # a sphere: the centre is the closest point
                base = xi
                ea = 1
                if ti.static(not s.spheres_only):
                    pa, pb, face, pc, sn, gap_c = geo.body_plane(ki, xi, ni, R1i, p0, m, tol)
                    gap, base = face_blend((pa - p0).dot(m), pa, face, pc, sn, gap_c, tau)
                    if face == 1:
                        ea = 0
                    elif ki == 0:
                        ea = geo.on_rim(pa, xi, R1i)
                if gap < R2i and gap > -s.plane_depth[p]:
                    mp = s.plane_material[p]
                    delta = R2i - gap
                    guard_overlap(s, i, delta, 2.0 * R2i)      # signed distance: the core may cross by R2
                    cp = base - (R2i - 0.5 * delta) * m
                    touching, f, delta, ft, p_damp, slip = resolve(
                        s, m, delta, cp, xi, vi, wi, cp, zero, zero,
                        ft_old, s.mu_flat[mi, mp], s.mu_edge[mi, mp], ea, 0)
            if touching == 0:
                slip = ft_old.norm_sqr() * half_inv_kt
            else:
                fs += f
                ts += (cp - xi).cross(f)
                if ti.static(loads_inline(s, scatter)):
                    if rec >= 0:
                        record_load(s, rec, p, -f, (cp - s.plane_point[p]).cross(-f))
            if near == 1 or s.plane_delta[i, p] != 0.0 or slip != 0.0:
                # a far plane's slot that is already empty is not rewritten
                # (its contact point is read only where the overlap is > 0)
                s.plane_ft[i, p] = ft
                s.plane_delta[i, p] = delta
                s.plane_force[i, p] = f
                s.plane_cp[i, p] = cp
            e_damp += p_damp * dt
            e_slip += slip
    if ti.static(s.n_tethers > 0):
        for k in ti.static(range(2)):
            t = s.body_tether[i, k]
            if t >= 0:
                side = s.body_tether_side[i, k]
                p0, p1, f0, p_diss = tethers.tether_force(s, t, predicted_motion)
                f = f0
                p = p0
                if side == 1:
                    f = -f0
                    p = p1
                fs += f
                ts += (p - xi).cross(f)
                other = 1 - side
                slot = s.teth_slot[t, other]
                if slot >= 0:                          # the anchor's load cell (moment 0 about it)
                    fa = -f0
                    if other == 0:
                        fa = f0
                    if rec >= 0:                       # a few boom ends: atomics do not collide
                        record_load(s, rec, slot, fa, vec3(0.0))
                    e_damp += p_diss * dt
                elif side == 0:                        # body-body tether: count its dissipation once
                    e_damp += p_diss * dt
    if ti.static(s.has_water):
        fb, tb, fd, td = water.drag_and_buoyancy(s, i, xi, ni, vi, wi, parity)
        s.body_f_drag[i] = fd
        fs += fb + fd
        ts += tb + td
        if ti.static(s.energy_bookkeeping):
            pw = (fd.dot(vi) + td.dot(wi)) * dt                # signed work of the drag
            s.body_e_drag[i] = s.body_e_drag[i] + pw
            s.body_e_drag_abs[i] = s.body_e_drag_abs[i] + ti.abs(pw)
    s.body_f_static[i] = fs
    s.body_t_static[i] = ts
    if ti.static(s.energy_bookkeeping):
        # without it (Numerics.energy_bookkeeping = False) nothing reads
        # e_damp and e_slip, and the compiler drops their arithmetic
        # (the slip loss, the dashpot power) from the pair loops
        s.body_e_damp[i] = s.body_e_damp[i] + e_damp
        s.body_e_slip[i] = s.body_e_slip[i] + e_slip
