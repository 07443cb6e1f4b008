"""The device fields of a simulation: their layout, allocation and fill.

Static data (shapes, masses, materials, geometry of static bodies,
parameters) are filled once from the scene; the state (positions,
velocities, orientations, contact lists and history) changes every step.
Per-body data that stage 1 reads of a pair's partner are records
(record_fields), per-slot data slot-major (slot_field).
"""
import numpy as np
import taichi as ti
from taichi.lang.field import Field

from ..errors import SceneError
from ..runtime import TEAM_LINE as LINE
from . import motion, neighbours, pair_sums
from . import quaternion as quat
from .buoyancy_tables import get_capsule_table, get_table
from .fieldio import FieldBlock
from .kinds import BodyKind
from .shapes import capsule_mass_properties, disk_volume
from .water import FIX


def record_fields(n: int, spec: dict) -> dict:
    """Per-body fields (name: (dtype, components; 0 for a scalar)) placed
    as one record per body: body i's values of all of them side by side in
    memory (array of structures), where fields allocated apart are one
    array each. Stage 1 reads a partner j's position, predicted motion, radii and
    material once per pair, and the partners of a body lie in up to three
    places of the body order (the same row, the next row, the next layer
    of a pack), so in records a pair reads the 96 bytes of a sphere's
    record (136 of a disk's: two or three cache lines) where apart it
    reads one line per field: 4,000 settled spheres on one thread
    took 572-594 us a step against 586-614, 16,000 took 2,150-2,286 against
    2,304-2,491 (docs/performance.md)."""
    fields = {name: (ti.Vector.field(c, dt) if c else ti.field(dt)) for name, (dt, c) in spec.items()}
    ti.root.dense(ti.i, n).place(*fields.values())
    return fields


def slot_field(dtype, shape: tuple[int, int], comps: int = 0):
    """A per-slot field (body i, slot k) of shape (n, M), scalar or of comps
    components, laid out slot-major: slot k of every body in one run of
    memory (element k n + i), where a row-major field keeps body i's M slots
    together. A step reads and writes only the slots k < pair_count[i]
    (about 5 of 32 on the bench's settled sphere pack; of the plane slots,
    those of the planes within reach), so slot-major these
    are dense in memory and stream through the caches, where row-major they
    are 5 of every 32 slots: the settled 16,000-sphere pack took 2,391-2,434
    against 2,697-2,721 us a step on one thread, 1,408-1,559 against
    1,619-1,778 on two (docs/performance.md). It is also the
    layout a GPU reads coalesced, one thread per body. Indexing, to_numpy
    and from_numpy are those of any field of that shape."""
    f = ti.Vector.field(comps, dtype) if comps else ti.field(dtype)
    if shape[0] > 1 and shape[1] > 1:
        ti.root.dense(ti.j, shape[1]).dense(ti.i, shape[0]).place(f)
    else:
        ti.root.dense(ti.ij, shape).place(f)
    return f


class Fields:
    """Allocation and fill of the device fields (a part of Simulation)."""

    def _buoyancy_tables(self):
        """One table per distinct shape: dilated disks (R1, R2) and capsules
        (half-length, radius), built once per process and cached."""
        sc = self.scene
        shapes, self._body_shape = {}, np.full(self.n, -1, np.int32)
        for i in range(self.n):
            key = (int(sc.kind[i]), float(sc.R1[i]), float(sc.R2[i]))    # each table from its own exact shape
            self._body_shape[i] = shapes.setdefault(key, len(shapes))
        return [get_table(a, b) if k == BodyKind.DISK else get_capsule_table(a, b) for (k, a, b) in shapes]

    def _grid(self, scene):
        rho = scene.R1 + scene.R2
        self.cell = float(2 * rho.max() + scene.numerics.skin)
        lo, hi = scene.domain_lo, scene.domain_hi
        dims = np.maximum(1, np.ceil((hi - lo) / self.cell).astype(int))
        if np.prod(dims) > 50_000_000:
            raise SceneError("domain", (lo.tolist(), hi.tolist()),
                             f"a box of at most 5e7 grid cells of {self.cell:.3g} m (got {np.prod(dims):.3g})")
        self.dims = dims
        self.n_cells = int(np.prod(dims))
        reach = rho.max() + scene.numerics.skin
        self._col_start, self._col_items, _ = neighbours.static_columns(
            scene.seg_a, scene.seg_b, scene.seg_radius, lo, self.cell, dims[0], dims[1], reach)

    def _allocate(self):
        n, P, S, M, MS = self.n, max(self.n_planes, 1), max(self.n_segs, 1), self.max_pairs, self.max_spairs
        f64, i32, i64 = ti.f64, ti.i32, ti.i64
        V3 = lambda shape: ti.Vector.field(3, f64, shape=shape)  # noqa: E731
        S3 = lambda shape: slot_field(f64, shape, 3)  # noqa: E731  (slot-major)
        # scalars (parameters that may change during a run are fields, not globals)
        for name in ("dt", "kn", "eta", "kt", "par_tol", "face_angle", "skin", "kick", "max_speed",
                     "max_overlap"):
            setattr(self, name, ti.field(f64, shape=()))
        self.gravity = ti.Vector.field(3, f64, shape=())
        self.grid_lo = ti.Vector(list(self.domain_lo))
        self.grid_dims = ti.Vector([int(d) for d in self.dims])
        self.cell_size = self.cell
        self.status = ti.field(i32, shape=())
        self.fused_out = ti.field(ti.i64, shape=())
        # the team step (_team_steps_kernel): the barrier count, alone on its
        # cache line (element LINE of 2 LINE + 1: a member polling it must not
        # take the line of data the others read), each member's first body
        # in stages 1 and 2, the step's status as the members read it, a
        # zero no compiler can fold
        self.team_bar = ti.field(ti.i64, shape=2 * LINE + 1)
        self.team_split = ti.field(i32, shape=(2, self.team + 1))
        self.team_status, self.team_zero = ti.field(i32, shape=()), ti.field(ti.i64, shape=())
        self.team_rebuilds, self.team_raw = ti.field(i32, shape=()), ti.field(i32, shape=())
        # each member's polls at its last barriers (_team_balance): its own
        # cache line, element w LINE + b (b = 0: after stage 1; 1, 2: after
        # stage 2, by the parity of the step)
        self.team_wait = ti.field(ti.i64, shape=ti.max(1, self.team) * LINE + 3)
        # list validity (motion.move_body): a common drift of all bodies since the build
        self.drift_v, self.v_lo, self.v_hi = (ti.Vector.field(3, f64, shape=()) for _ in range(3))
        self.since_build = ti.field(i32, shape=())
        self.bad_body = ti.field(i32, shape=())
        self.overflow = ti.field(i32, shape=3)
        # what stage 1 reads of a pair's partner j, one record per body
        # (record_fields): position and predicted motion (state, kept by
        # stage 2), radii and material (and a disk's axis, R1 and kind)
        partner = dict(body_x=(f64, 3), body_vp=(f64, 3), body_wp=(f64, 3), body_R2=(f64, 0), body_rho=(f64, 0),
                       body_material=(i32, 0))
        if not self.spheres_only:
            partner.update(body_n=(f64, 3), body_R1=(f64, 0), body_kind=(i32, 0))
        for name, f in record_fields(n, partner).items():
            setattr(self, name, f)
        if self.spheres_only:            # no pair of spheres reads them (the centres are the closest points)
            self.body_n, self.body_R1, self.body_kind = V3(n), ti.field(f64, shape=n), ti.field(i32, shape=n)
        # static body data
        self.body_mass = ti.field(f64, shape=n)
        self.body_inertia = V3(n)
        nm = len(self.scene.material_names)
        self.mu_flat = ti.field(f64, shape=(nm, nm))
        self.mu_edge = ti.field(f64, shape=(nm, nm))
        self.seg_a, self.seg_b = V3(S), V3(S)
        self.seg_radius = ti.field(f64, shape=S)
        self.seg_material = ti.field(i32, shape=S)
        self.plane_point, self.plane_normal = V3(P), V3(P)
        self.plane_material = ti.field(i32, shape=P)
        self.plane_active = ti.field(i32, shape=P)
        self.plane_depth = ti.field(f64, shape=P)
        self.body_planes = ti.field(i32, shape=n)     # planes within reach at the last build (bit p: plane p)
        T = max(self.n_tethers, 1)
        self.teth_body = ti.field(i32, shape=(T, 2))
        self.teth_slot = ti.field(i32, shape=(T, 2))
        self.teth_s = ti.field(f64, shape=(T, 2))
        self.teth_anchor = V3((T, 2))
        self.teth_k, self.teth_c, self.teth_rest = (ti.field(f64, shape=T) for _ in range(3))
        self.body_tether = ti.field(i32, shape=(n, 2))
        self.body_tether_side = ti.field(i32, shape=(n, 2))
        self.body_active = ti.field(i32, shape=n)
        self.body_roll_lock = ti.field(i32, shape=n)
        self.col_start = ti.field(i32, shape=len(self._col_start))
        self.col_items = ti.field(i32, shape=len(self._col_items))
        # state (body_x: in the partner record above)
        self.body_v, self.body_a = V3(n), V3(n)
        self.body_w, self.body_alpha = V3(n), V3(n)
        self.body_q = ti.Vector.field(4, f64, shape=n)
        # body_n (above): the world image of body +z, rotate(body_q, z), kept with body_q
        # body_vp, body_wp (above): velocity and world angular velocity predicted at the
        # next force time (motion.predict), kept with the state by stage 2: read once per pair
        self.body_x_ref = V3(n)
        self.body_q_ref = ti.Vector.field(4, f64, shape=n)
        self.body_f_static, self.body_t_static = V3(n), V3(n)
        # the pair forces and moments on each body in fixed point
        # (pair_sums.fix: 1 unit = 1 / pair_fix N or N m), as stage 1 adds
        # them (motion.gather_forces adds the rest); empty between steps
        for name, f in record_fields(n, dict(body_f_pair=(i64, 3), body_t_pair=(i64, 3))).items():
            setattr(self, name, f)          # one record: stage 1 adds to both together
        self.pair_fix, self.pair_unfix = ti.field(f64, shape=()), ti.field(f64, shape=())
        # the first body of the range that stage 1 evaluated body i in (contacts.body_contacts)
        self.body_lo = ti.field(i32, shape=n)
        self.body_f_drag = V3(n)
        self.body_e_damp = ti.field(f64, shape=n)
        self.body_e_slip = ti.field(f64, shape=n)
        # pair lists (half lists, sorted) and their per-slot results, slot-major (slot_field)
        self.pair_count = ti.field(i32, shape=n)
        self.pair_j = slot_field(i32, (n, M))
        self.pair_ft, self.pair_force = S3((n, M)), S3((n, M))
        # the pair's moments (contacts.body_contacts): lever arms from each
        # centre to the contact point, or in a scene of spheres n x F_t
        # alone (contact_law.sphere_moment), which stage 2 scales by each
        # sphere's arm; pair_arm_b and pair_lever are read only by the gather
        # (motion.gather_forces) within the step, not stored by the serial
        # fused step, and are not state
        A = (1, 1) if self.spheres_only else (n, M)
        self.pair_arm_a, self.pair_arm_b = S3(A), S3(A)
        self.pair_lever = S3((n, M) if self.spheres_only else (1, 1))
        self.pair_delta = slot_field(f64, (n, M))
        self.rev_count = ti.field(i32, shape=n)
        self.rev_ref = slot_field(i32, (n, M))
        self.old_count = ti.field(i32, shape=n)
        self.old_j = slot_field(i32, (n, M))
        self.old_ft = S3((n, M))
        # the last step's record of each pair (force, overlap, arm), carried
        # with its pair through a rebuild so that Simulation.contacts reads
        # the current lists' pairs (neighbours.build_lists)
        self.old_force, self.old_delta, self.old_arm = S3((n, M)), slot_field(f64, (n, M)), S3(A)
        # per slot, the warm start of a disk pair's rim search (geometry.disk_disk_warm:
        # a rim direction (cos, sin); (0, 0): none), carried with the pair like
        # its history; none in a scene of spheres
        W = (1, 1) if self.spheres_only else (n, M)
        self.pair_warm, self.old_warm = slot_field(f64, W, 2), slot_field(f64, W, 2)
        # resting-pair shortcut (Numerics.reuse_distance): per slot the closest
        # points in the two body frames, the pose of j relative to i they were
        # computed at (offset in i's frame, relative quaternion) and the epochs
        # of the two bodies then (-1: none; a body's epoch changes when the
        # host moves it); per body the count of fresh and reused evaluations
        C = (n, M) if self.contact_cache else (1, 1)
        self.body_epoch = ti.field(i32, shape=n)
        self.pair_pa, self.pair_pb, self.old_pa, self.old_pb = S3(C), S3(C), S3(C), S3(C)
        self.pair_rel, self.old_rel = S3(C), S3(C)
        self.pair_qr, self.old_qr = slot_field(f64, C, 4), slot_field(f64, C, 4)
        self.pair_epa, self.pair_epb = slot_field(i32, C), slot_field(i32, C)
        self.old_epa, self.old_epb = slot_field(i32, C), slot_field(i32, C)
        self.reuse_count = ti.field(i64, shape=(n if self.contact_cache else 1, 2))
        self.reuse = ti.field(f64, shape=())
        # static segment slots and plane slots, slot-major (slot_field)
        self.spair_count = ti.field(i32, shape=n)
        self.spair_id = slot_field(i32, (n, MS))
        self.spair_ft = S3((n, MS))
        self.spair_delta = slot_field(f64, (n, MS))
        self.old_scount = ti.field(i32, shape=n)
        self.old_sid = slot_field(i32, (n, MS))
        self.old_sft = S3((n, MS))
        self.spair_force, self.spair_cp = S3((n, MS)), S3((n, MS))
        self.old_sforce, self.old_scp, self.old_sdelta = S3((n, MS)), S3((n, MS)), slot_field(f64, (n, MS))
        self.plane_ft = S3((n, P))
        self.plane_delta = slot_field(f64, (n, P))
        self.plane_force, self.plane_cp = S3((n, P)), S3((n, P))
        # grid
        self.cell_count = ti.field(i32, shape=self.n_cells)
        self.cell_start = ti.field(i32, shape=self.n_cells + 1)
        self.cell_items = ti.field(i32, shape=n)
        self.body_cell = ti.field(i32, shape=n)
        # water: parameters, drag sections (double-buffered sums), buoyancy tables
        for name in ("rho_w", "cd", "vw", "sec_x0", "sec_dx", "sec_width", "sec_fix_v", "sec_fix_a", "sec_cover"):
            setattr(self, name, ti.field(f64, shape=()))
        ns = self.n_sections
        self.sec_cnt = ti.field(i32, shape=(2, ns))
        self.sec_vis = ti.field(i32, shape=(2, ns))
        self.sec_vx = ti.field(i64, shape=(2, ns))
        self.sec_area = ti.field(i64, shape=(2, ns))
        self.body_sec = ti.field(i32, shape=n)
        self.body_vis = ti.field(i32, shape=n)
        self.body_sec_vx = ti.field(f64, shape=n)   # x-velocity at the force time, for the section sums
        # water.drag_scheme = "implicit": d(share)/d(vx) [kg/s] and the x-velocity the share was taken
        # at [m/s], from stage 1 to stage 2 of one step (water.drag_and_buoyancy, motion.move_body)
        self.body_drag_c = ti.field(f64, shape=n)
        self.body_drag_vref = ti.field(f64, shape=n)
        self.body_shape = ti.field(i32, shape=n)
        self.body_volume = ti.field(f64, shape=n)
        self.body_e_buoy = ti.field(f64, shape=n)
        self.body_e_drag = ti.field(f64, shape=n)
        self.body_e_drag_abs = ti.field(f64, shape=n)
        # the tables one after another, each (depth, tilt, volume/b_t/b_n) row-major from tab_off:
        # a floe's 321 x 91 table takes its own size, not that of the largest (a log's 641 x 361)
        nt = max(len(self._tables), 1)
        self.tab = ti.field(f64, shape=max(sum(t.volume.size * 3 for t in self._tables), 1))
        self.tab_zc0, self.tab_dzc, self.tab_dtilt = (ti.field(f64, shape=nt) for _ in range(3))
        self.tab_nd, self.tab_nt, self.tab_off = (ti.field(i32, shape=nt) for _ in range(3))
        # static-body loads, one row per buffered step, fixed point
        self.load_hist = ti.field(i64, shape=(self.chunk, max(self.n_static, 1), 6))

    def _fill(self):
        """The scene's static data and initial state into the fields, as one
        FieldBlock copy (one kernel per element type, compiled once per
        simulation, instead of one per field)."""
        sc, num, con = self.scene, self.scene.numerics, self.scene.contact
        scale = pair_sums.pair_sum_scale(con.kn, con.eta, float(max(sc.mu_flat.max(), sc.mu_edge.max())),
                                        2.0 * float(sc.R2.max()), float((sc.R1 + sc.R2).max()))
        v = dict(dt=num.dt, kn=con.kn, eta=con.eta, kt=con.kt_ratio * con.kn, face_angle=num.face_angle,
                 par_tol=max(num.face_angle, 1e-9), skin=num.skin, kick=0.5, max_speed=num.max_speed,
                 max_overlap=num.max_overlap, pair_fix=scale, pair_unfix=1.0 / scale, gravity=sc.gravity,
                 body_kind=sc.kind, body_material=sc.material, body_R1=sc.R1, body_R2=sc.R2,
                 body_rho=sc.R1 + sc.R2, body_mass=sc.mass, body_inertia=sc.inertia,
                 mu_flat=sc.mu_flat, mu_edge=sc.mu_edge)
        if self.n_segs:
            v.update(seg_a=sc.seg_a, seg_b=sc.seg_b, seg_radius=sc.seg_radius, seg_material=sc.seg_material)
        if self.n_planes:
            v.update(plane_point=sc.plane_point, plane_normal=sc.plane_normal, plane_material=sc.plane_material,
                     plane_active=sc.plane_active, plane_depth=sc.plane_depth)
        v.update(col_start=self._col_start, col_items=self._col_items,
                 body_active=np.ones(self.n, np.int32) if sc.active is None else sc.active,
                 body_tether=np.full((self.n, 2), -1, np.int32),
                 body_roll_lock=np.zeros(self.n, np.int32) if sc.roll_lock is None else sc.roll_lock)
        if self.n_tethers:
            slot = np.full((self.n_tethers, 2), -1, np.int32)
            slot[sc.tether_body < 0] = self.n_planes + self.n_segs + np.arange(self.n_anchors)
            bt = np.full((self.n, 2), -1, np.int32)
            side = np.zeros((self.n, 2), np.int32)
            for t in range(self.n_tethers):
                for e in range(2):
                    b = sc.tether_body[t, e]
                    if b >= 0:
                        free = np.flatnonzero(bt[b] < 0)
                        if len(free) == 0:
                            raise SceneError(f"tether[{sc.tether_names[t]}]", f"body {b}",
                                             "a body may carry at most two tether ends")
                        bt[b, free[0]], side[b, free[0]] = t, e
            v.update(teth_body=sc.tether_body, teth_slot=slot, teth_s=sc.tether_s, teth_anchor=sc.tether_anchor,
                     teth_k=sc.tether_k, teth_c=sc.tether_c, teth_rest=sc.tether_rest, body_tether=bt,
                     body_tether_side=side)
        w = sc.water
        if w is not None:
            v.update(rho_w=w.rho, cd=w.cd, vw=w.vw, sec_x0=w.x_range[0], sec_dx=w.dx, sec_width=w.width,
                     sec_fix_v=FIX / w.length_scale ** 0.5, sec_fix_a=FIX / w.length_scale ** 2,
                     sec_cover=w.cover_fraction)
        v["body_sec"] = np.full(self.body_sec.shape, -1, np.int32)
        v["body_volume"] = np.array([disk_volume(a, b) if k == BodyKind.DISK else capsule_mass_properties(a, b, 1.0).volume
                                     for k, a, b in zip(sc.kind, sc.R1, sc.R2)])
        if self._tables:
            tabs = self._tables                  # (the tab_* fields have one entry per table)
            T = np.concatenate([np.stack([t.volume, t.b_t, t.b_n], -1).ravel() for t in tabs])
            v.update(body_shape=self._body_shape, tab=T,
                     tab_off=np.cumsum([0] + [t.volume.size * 3 for t in tabs[:-1]]),
                     tab_zc0=np.array([t.zc[0] for t in tabs]), tab_dzc=np.array([t.zc[1] - t.zc[0] for t in tabs]),
                     tab_dtilt=np.array([t.tilt[1] - t.tilt[0] for t in tabs]),
                     tab_nd=np.array([t.volume.shape[0] for t in tabs]),
                     tab_nt=np.array([t.volume.shape[1] for t in tabs]))
        else:
            v["body_shape"] = np.full(self.body_shape.shape, -1, np.int32)
        v.update(body_x=sc.x, body_v=sc.v, body_q=sc.q, body_w=sc.w, reuse=num.reuse_distance)
        self._field_block(tuple(v)).from_numpy(v)
        self._update_derived()
        self._reset_reuse()

    def _field_block(self, names: tuple[str, ...]) -> FieldBlock:
        """A FieldBlock of the named fields, made once per simulation (a
        pooled simulation keeps its blocks and their compiled kernels)."""
        blocks = self.__dict__.setdefault("_blocks", {})
        if names not in blocks:
            blocks[names] = FieldBlock({k: getattr(self, k) for k in names})
        return blocks[names]

    # the resting-pair shortcut's data (Numerics.reuse_distance): a state
    # restored without them starts the shortcut afresh (Restart.restore)
    _REUSE_FIELDS = ("body_epoch", "pair_pa", "pair_pb", "old_pa", "old_pb", "pair_rel", "old_rel",
                     "pair_qr", "old_qr", "pair_epa", "pair_epb", "old_epa", "old_epb", "reuse_count", "reuse")
    # a launch's own scratch (its return code, the team step's barrier,
    # shares and counters), set at each launch, and the gather's moments and
    # ranges (body_lo), written and read within a step: not state, and shaped
    # by the thread count (team_split), so left out of full_state (a run
    # resumes on another thread count); and the rebuild's copies of the
    # last step's records, written and read within a rebuild
    _SCRATCH_FIELDS = ("fused_out", "team_bar", "team_zero", "team_split", "team_status", "team_rebuilds", "team_raw",
                      "team_wait", "pair_arm_b", "pair_lever", "body_lo", "body_drag_c", "body_drag_vref",
                      "old_force", "old_delta", "old_arm", "old_sforce", "old_scp", "old_sdelta")

    def _reset_reuse(self):
        """No reusable pair geometry: every slot is evaluated at the next step."""
        names = ("body_epoch", "reuse_count", "pair_epa", "pair_epb", "old_epa", "old_epb")
        self._field_block(names).from_numpy({k: np.full(getattr(self, k).shape, 0 if k in names[:2] else -1)
                                             for k in names})

    def _fields(self, scratch: bool = False) -> dict:
        """The Taichi fields of this simulation's state by attribute name;
        with scratch, every field (the launches' own too)."""
        return {k: v for k, v in vars(self).items()
                if isinstance(v, Field) and (scratch or k not in self._SCRATCH_FIELDS)}

    @ti.kernel
    def _update_derived(self):
        """What stage 2 keeps with each body's state, recomputed after the
        host has written it (or dt): body_n from body_q, and the predicted
        motion at the next force time (motion.predict)."""
        for i in range(self.n):
            self.body_n[i] = quat.rotate(self.body_q[i], ti.math.vec3(0.0, 0.0, 1.0))
            self.body_vp[i], self.body_wp[i] = motion.predict(self, i)
