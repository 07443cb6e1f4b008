"""Simulation: device fields, the step as a list of stages, and read-back.

One step is one kernel launch with two parallel loops:

    stage 1  contacts.body_contacts   narrow phase + Eqs. 1-3, per body's own pairs,
                                      static segments and planes; static loads
    stage 2  motion.move_body         gather forces in fixed order, integrate,
                                      flag list rebuild / instability
    stage 3  water.section_sums       (scenes with water) one serial pass: Eq. 4's
                                      section sums for the next step

and, only when some body moved half the skin, the list rebuild
(neighbours.*: save old lists, grid count, prefix sum, scatter, build lists,
sort reverse lists). Static data (shapes, masses, materials, geometry of
static bodies) are filled once; the state (positions, velocities,
orientations, contact history) changes every step.
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..builder import SceneData
from ..errors import ContactOverflowError, InstabilityError, SceneError
from ..runtime import (SPIN_CAP, TEAM_BLOCK, TEAM_LINE as LINE, arrive_and_wait, cfg_optimization, fused_steps,
                       serial_loads, serial_rebuild, set_cfg_optimization, slot_buffers, team_steps)
from . import contacts, motion, neighbours, water
from .fieldio import FieldBlock
from . import quaternion as quat
from .kinds import EdgeRule, RotationScheme


@dataclass(frozen=True)
class EnergyReport:
    """Energy terms at the time of the last force evaluation [J].

    kinetic_translation, kinetic_rotation, potential (gravity, -m g.x),
    buoyancy (hydrostatic, -rho_w g int_sub z dV), elastic_normal
    (k_n delta^2/2), elastic_tangential (|F_t|^2/(2 k_t)): stored terms.
    damping, slip: cumulative dissipation (>= 0); drag_work: cumulative
    signed work of the water drag on the ice (drag both drives and brakes).
    balance_error: |E(t) - E(0) + D(t) - W(t)| / (D(t) + |W|(t) + max KE),
    E the stored total, D the dissipation, W the drag work and |W| the
    sum of its absolute increments (SPEC "Energy balance").
    elastic_tether: energy stored in stretched tethers (the boom cable);
    exchanged: stored energy brought in by activated bodies minus that taken
    out by deactivated ones (a feed), counted as work in the balance.
    """
    time: float
    kinetic_translation: float
    kinetic_rotation: float
    potential: float
    buoyancy: float
    elastic_normal: float
    elastic_tangential: float
    damping: float
    slip: float
    drag_work: float
    balance_error: float
    elastic_tether: float = 0.0
    exchanged: float = 0.0
    residual: float = 0.0          # E(t) - E(0) + D(t) - W(t) [J], the numerator of balance_error

    @property
    def stored(self) -> float:
        return (self.kinetic_translation + self.kinetic_rotation + self.potential + self.buoyancy
                + self.elastic_normal + self.elastic_tangential + self.elastic_tether)

    @property
    def dissipated(self) -> float:
        return self.damping + self.slip


@ti.func
def launch_code(done, st, built):
    """What a launch of several steps returns (one i64): the steps done,
    the last step's status (5 bits) and the lists it built itself."""
    return (ti.cast(built, ti.i64) << 32) | (ti.cast(done, ti.i64) << 5) | ti.cast(st, ti.i64)


def read_launch_code(code: int) -> tuple[int, int, int]:
    """(steps done, status, lists built) from launch_code."""
    return (code >> 5) & ((1 << 27) - 1), code & 31, code >> 32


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
    2,304-2,491 (docs/performance.md, session 17)."""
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
    1,619-1,778 on two (docs/performance.md, session 17). It is also the
    layout a GPU reads coalesced, one thread per body. Indexing, to_numpy
    and from_numpy are those of any field of that shape."""
    f = ti.Vector.field(comps, dtype) if comps else ti.field(dtype)
    if shape[0] > 1 and shape[1] > 1:
        ti.root.dense(ti.j, shape[1]).dense(ti.i, shape[0]).place(f)
    else:
        ti.root.dense(ti.ij, shape).place(f)
    return f


def warm_directions(angles: np.ndarray) -> np.ndarray:
    """The warm starts of a checkpoint of session 17 and before (8 + the rim
    angle [rad], 0: none) as the rim directions (cos, sin) kept since
    ((0, 0): none; geometry.rim_warm)."""
    a = np.asarray(angles, dtype=np.float64)
    w = np.stack([np.cos(a - 8.0), np.sin(a - 8.0)], axis=-1)
    w[a == 0.0] = 0.0
    return w


@ti.data_oriented
class Simulation:
    """A built scene on the device. Create it with SceneBuilder.build()."""

    _pool: dict = {}                  # released simulations by layout key (see create)
    _NOT_LAYOUT = {"scene", "step_count", "time", "_E0", "_ke_max", "_exchanged", "rebuild_count",
                   "_key", "_tables", "_blocks"}
    _DATA_ARRAYS = {"_body_shape", "_col_start", "_col_items"}     # copied into fields: only their shapes matter

    def __init__(self, scene: SceneData):
        self._plan(scene)
        self._key = self.layout_key()
        self._allocate()
        self._start()

    @classmethod
    def create(cls, scene: SceneData) -> "Simulation":
        """A simulation of `scene`. Reuses the device fields and compiled
        kernels of a released simulation with the same layout (release()),
        which skips the compile (seconds per kernel) and gives results
        identical to a fresh one: every field is zeroed and refilled."""
        plan = cls.__new__(cls)
        plan._plan(scene)
        key = plan.layout_key()
        free = cls._pool.get(key)
        if not free:
            return cls(scene)
        sim = free.pop()
        for k, v in vars(plan).items():       # the same Python constants, the new scene's data
            setattr(sim, k, v)
        sim._field_block(tuple(sim._fields(scratch=True))).zero()
        sim._start()
        return sim

    def release(self):
        """Hand this simulation's device fields to the next create() of the
        same layout. Do not use this object afterwards."""
        pool = type(self)._pool.setdefault(self._key, [])
        if all(s is not self for s in pool):
            pool.append(self)

    def layout_key(self) -> tuple:
        """Everything a compiled kernel depends on besides field contents:
        the Python constants of the plan (sizes, flags, grid) and the shapes
        of the arrays copied into fields. Two scenes with the same key can
        share compiled kernels."""
        from taichi.lang.field import Field
        items = []
        for k, v in sorted(vars(self).items()):
            if k in self._NOT_LAYOUT or isinstance(v, Field):
                continue
            if isinstance(v, np.ndarray):
                items.append((k, v.shape, str(v.dtype)) if k in self._DATA_ARRAYS
                             else (k, v.shape, tuple(v.ravel().tolist())))
            elif isinstance(v, (bool, int, float, str, np.integer, np.floating, tuple)):
                items.append((k, v))
            else:
                raise TypeError(f"Simulation.layout_key: attribute {k} of type {type(v).__name__} is not classified")
        items.append(("_tables", tuple(t.volume.shape for t in self._tables)))
        return tuple(items)

    def _plan(self, scene: SceneData):
        """The Python side of the layout: sizes, flags, tables, grid (no fields)."""
        self.scene = scene
        num = scene.numerics
        self.n = scene.n_bodies
        self.n_planes = len(scene.plane_point)
        self.n_segs = len(scene.seg_radius)
        self.n_tethers = len(scene.tether_k) if scene.tether_k is not None else 0
        self.n_anchors = int(np.sum(scene.tether_body < 0)) if self.n_tethers else 0
        self.n_static = self.n_planes + self.n_segs + self.n_anchors
        self.max_pairs = int(num.max_neighbours)
        self.max_spairs = int(num.max_static_neighbours)
        self.has_segment_bodies = bool(np.any(scene.kind == 1))
        # every body a sphere (R1 = 0): the centres are the closest points, no narrow phase
        self.spheres_only = bool(np.all(scene.kind == 0) and np.all(scene.R1 == 0.0))
        # every body's inertia the same about all axes: Euler's equations lose w x (I w)
        I = np.asarray(scene.inertia, float).reshape(self.n, 3)
        self.isotropic = bool(np.all(I[:, 0] == I[:, 1]) and np.all(I[:, 1] == I[:, 2]))
        self.rotation = True
        # a scene of spheres may leave q alone: no force depends on it (Numerics.sphere_orientation)
        self.orientation = not (self.spheres_only and not num.sphere_orientation)
        self.exponential = num.rotation == RotationScheme.EXPONENTIAL
        self.edge_either = scene.contact.edge_rule == EdgeRule.EITHER
        self.contact_cache = bool(num.reuse_distance > 0)    # resting-pair shortcut compiled in
        self.energy_bookkeeping = bool(num.energy_bookkeeping)  # dissipation and drag work recorded
        # per body, a bit mask of the planes within reach at the last list build
        # (neighbours.build_lists); with more planes than bits, every plane is checked
        self.plane_lists = bool(0 < self.n_planes <= 31)
        self.chunk = int(num.load_chunk)
        self.fused = fused_steps(self.n, self.spheres_only)               # several steps per launch (serial CPU)
        self.team = team_steps(self.n, self.spheres_only)                 # CPU threads meeting at spin barriers (0: none)
        self.serial_rebuild = serial_rebuild(self.n)   # the list rebuild as one serial task
        self.serial_loads = serial_loads()             # parallel CPU steps: static loads summed in stage 3
        self.cfg_opt = cfg_optimization(self.spheres_only)   # Taichi's CFG passes for this scene's kernels
        self.slot_buffers = slot_buffers(self.n, self.spheres_only)   # sphere pair results on the stack
        w = scene.water
        self.has_water = w is not None
        self.has_buoyancy = bool(w is not None and w.buoyancy)
        self.covered_area = bool(w is not None and w.area == "covered")
        self.drag_underside = bool(w is not None and w.drag_point == "underside")
        self.n_sections = max(1, int(np.ceil((w.x_range[1] - w.x_range[0]) / w.dx))) if w else 1
        self._tables = self._buoyancy_tables() if self.has_buoyancy else []
        self.domain_lo = tuple(float(v) for v in scene.domain_lo)
        self._grid(scene)

    def _start(self):
        """Static data and the initial state into the fields; counters; first lists."""
        set_cfg_optimization(self.cfg_opt)
        self.step_count = 0
        self.time = 0.0
        self._E0 = None
        self._ke_max = 0.0
        self._exchanged = 0.0         # stored energy brought in by activated bodies minus taken out [J]
        self._fill()
        self.rebuild_count = 0
        self._rebuild()

    # ---------------------------------------------------------------- fields
    def _buoyancy_tables(self):
        """One table per distinct shape: dilated disks (R1, R2) and capsules
        (half-length, radius), built once per process and cached."""
        from ..buoyancy_tables import get_capsule_table, get_table
        sc = self.scene
        shapes, self._body_shape = {}, np.full(self.n, -1, np.int32)
        for i in range(self.n):
            key = (int(sc.kind[i]), float(sc.R1[i]), float(sc.R2[i]))    # each table from its own exact shape
            self._body_shape[i] = shapes.setdefault(key, len(shapes))
        return [get_table(a, b) if k == 0 else get_capsule_table(a, b) for (k, a, b) in shapes]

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
        # (contacts.fix: 1 unit = 1 / pair_fix N or N m), as stage 1 adds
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
        # fields this scene does not use (one element), whatever shape a checkpoint gives them
        self._unused = {"pair_arm_a"} if self.spheres_only else set()
        self.pair_delta = slot_field(f64, (n, M))
        self.rev_count = ti.field(i32, shape=n)
        self.rev_ref = slot_field(i32, (n, M))
        self.old_count = ti.field(i32, shape=n)
        self.old_j = slot_field(i32, (n, M))
        self.old_ft = S3((n, M))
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
        self.plane_ft = S3((n, P))
        self.plane_delta = slot_field(f64, (n, P))
        self.plane_force, self.plane_cp = S3((n, P)), S3((n, P))
        # grid
        self.cell_count = ti.field(i32, shape=self.n_cells)
        self.cell_start = ti.field(i32, shape=self.n_cells + 1)
        self.cell_items = ti.field(i32, shape=n)
        self.body_cell = ti.field(i32, shape=n)
        # water: parameters, drag sections (double-buffered sums), buoyancy tables
        for name in ("rho_w", "cd", "vw", "sec_x0", "sec_dx", "sec_width"):
            setattr(self, name, ti.field(f64, shape=()))
        ns = self.n_sections
        self.sec_cnt = ti.field(i32, shape=(2, ns))
        self.sec_vis = ti.field(i32, shape=(2, ns))
        self.sec_vx = ti.field(i64, shape=(2, ns))
        self.sec_area = ti.field(i64, shape=(2, ns))
        self.body_sec = ti.field(i32, shape=n)
        self.body_vis = ti.field(i32, shape=n)
        self.body_sec_vx = ti.field(f64, shape=n)   # x-velocity at the force time, for the section sums
        self.body_shape = ti.field(i32, shape=n)
        self.body_volume = ti.field(f64, shape=n)
        self.body_e_buoy = ti.field(f64, shape=n)
        self.body_e_drag = ti.field(f64, shape=n)
        self.body_e_drag_abs = ti.field(f64, shape=n)
        nt = max(len(self._tables), 1)
        nd_ = max([t.volume.shape[0] for t in self._tables] or [2])
        nn_ = max([t.volume.shape[1] for t in self._tables] or [2])
        self.tab = ti.field(f64, shape=(nt, nd_, nn_, 3))
        self.tab_zc0, self.tab_dzc, self.tab_dtilt = (ti.field(f64, shape=nt) for _ in range(3))
        self.tab_nd, self.tab_nt = ti.field(i32, shape=nt), ti.field(i32, shape=nt)
        # static-body loads, one row per buffered step, fixed point
        self.load_hist = ti.field(i64, shape=(self.chunk, max(self.n_static, 1), 6))

    def _fill(self):
        """The scene's static data and initial state into the fields, as one
        FieldBlock copy (one kernel per element type, compiled once per
        simulation, instead of one per field)."""
        sc, num, con = self.scene, self.scene.numerics, self.scene.contact
        scale = contacts.pair_sum_scale(con.kn, con.eta, float(max(sc.mu_flat.max(), sc.mu_edge.max())),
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
            v.update(rho_w=w.rho, cd=w.cd, vw=w.vw, sec_x0=w.x_range[0], sec_dx=w.dx, sec_width=w.width)
        v["body_sec"] = np.full(self.body_sec.shape, -1, np.int32)
        from ..shapes import capsule_mass_properties, disk_volume
        v["body_volume"] = np.array([disk_volume(a, b) if k == 0 else capsule_mass_properties(a, b, 1.0).volume
                                     for k, a, b in zip(sc.kind, sc.R1, sc.R2)])
        if self._tables:
            T = np.zeros(self.tab.shape)
            for k, t in enumerate(self._tables):
                T[k, :t.volume.shape[0], :t.volume.shape[1]] = np.stack([t.volume, t.b_t, t.b_n], -1)
            tabs = self._tables                  # (the tab_* fields have one entry per table)
            v.update(body_shape=self._body_shape, tab=T,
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

    _REUSE_FIELDS = ("body_epoch", "pair_pa", "pair_pb", "old_pa", "old_pb", "pair_rel", "old_rel",
                     "pair_qr", "old_qr", "pair_epa", "pair_epb", "old_epa", "old_epb", "reuse_count", "reuse")
    _LEGACY_REUSE_FIELDS = ("cache_x", "cache_q")      # the per-body epochs of the first shortcut
    # body_n: recomputed on restore; an older checkpoint without the drift
    # fields keeps this simulation's until the next rebuild (the validity
    # test holds for any common drift, motion.move_body)
    # absent from checkpoints of session 10 and before: the rim searches start cold
    _WARM_FIELDS = ("pair_warm", "old_warm")
    # absent from checkpoints of session 11 and before: every plane is checked until the next build
    _PLANE_FIELDS = ("body_planes",)
    # (and, absent from checkpoints of session 14 and before, the fixed-point
    # pair sums' scale, set from the scene at build)
    _TRANSIENT_FIELDS = ("body_sec_vx", "body_n", "body_vp", "body_wp", "drift_v", "v_lo", "v_hi", "since_build",
                         "body_f_pair", "body_t_pair", "pair_fix", "pair_unfix")
    # a launch's own scratch (its return code, the team step's barrier,
    # shares and counters), set at each launch, and the gather's moments and
    # ranges (body_lo), written and read within a step: not state, and shaped by the thread
    # count (team_split), so left out of full_state and dropped from the
    # checkpoints of session 13, which a run on another thread count could
    # not resume
    _SCRATCH_FIELDS = ("fused_out", "team_bar", "team_zero", "team_split", "team_status", "team_rebuilds", "team_raw",
                      "team_wait", "pair_arm_b", "pair_lever", "body_lo")

    def _reset_reuse(self):
        """No reusable pair geometry: every slot is evaluated at the next step."""
        names = ("body_epoch", "reuse_count", "pair_epa", "pair_epb", "old_epa", "old_epb")
        self._field_block(names).from_numpy({k: np.full(getattr(self, k).shape, 0 if k in names[:2] else -1)
                                             for k in names})

    # ---------------------------------------------------------------- kernels
    @ti.func
    def _stages_1_2(self, rec, parity, scatter: ti.template(), keep):
        """Stages 1 and 2 of one step: two loops over the bodies, parallel
        where called at a kernel's top level (each body a range of its own),
        serial inside a serial loop (there, scatter: one range, every
        reaction summed as stage 1 goes, none gathered)."""
        for i in range(self.n):
            if self.body_active[i] == 1:
                lo, hi = i, i + 1
                if ti.static(scatter):
                    lo, hi = 0, self.n
                contacts.body_contacts(self, i, rec, parity, scatter, lo, hi, keep)   # stage 1: contacts, tethers, water
        for i in range(self.n):
            if self.body_active[i] == 1:
                motion.move_body(self, i, scatter)                 # stage 2: integrate

    @ti.func
    def _stage_3(self, rec, parity, scatter: ti.template()):
        """Stage 3, serial: the static bodies' loads where stage 1 did not
        record them (row rec; none if rec < 0), Eq. 4's section sums for the
        next step, and the count of steps since the last list build."""
        if ti.static(not contacts.loads_inline(self, scatter)):
            if rec >= 0:
                contacts.static_loads(self, rec)
        if ti.static(self.has_water):
            water.section_sums(self, parity)
        self.since_build[None] += 1

    @ti.kernel
    def _step_kernel(self, rec: ti.i32, parity: ti.i32) -> ti.i32:
        self.status[None] = 0
        self._stages_1_2(rec, parity, False, 1)
        ti.loop_config(serialize=True)
        for _ in range(1):                                # one serial task: its inner loops stay serial
            self._stage_3(rec, parity, False)
        return self.status[None]

    @ti.kernel
    def _steps_kernel(self, rec0: ti.i32, parity0: ti.i32, nmax: ti.i32) -> ti.i64:
        """Up to nmax steps of _step_kernel in one serial launch (on a CPU
        with one thread, or a small scene: runtime.fused_steps), stopping after the first step whose
        status is not 0 (an instability, or a list rebuild the launch cannot
        do itself: _rebuild_in_launch builds serial lists in the launch, 4,000
        spheres 963-992 to 893-905 us a step). The same stages in the same
        order, so the same numbers bit for bit. Returns the steps done, the
        last one's status and the lists built in the launch (launch_code)."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            done = 0
            st = 0
            self.team_rebuilds[None] = 0
            while done < nmax and st == 0:
                self.status[None] = 0
                parity = (parity0 + done) % 2
                rec = -1                                  # no load rows (advance(loads=False))
                if rec0 >= 0:
                    rec = rec0 + done
                self._stages_1_2(rec, parity, True, ti.select(done == nmax - 1, 1, 0))   # pair forces of the last step
                self._stage_3(rec, parity, True)
                st = self.status[None]
                if ti.static(self.serial_rebuild):
                    st = self._rebuild_in_launch(st)
                done += 1
            self.fused_out[None] = launch_code(done, st, self.team_rebuilds[None])
        return self.fused_out[None]

    @ti.func
    def _rebuild_in_launch(self, st):
        """Where a list rebuild alone is due (status st = 1), build the lists
        here as _rebuild_serial_kernel does (for a serial rebuild only), so
        that a launch of several steps goes on instead of returning to the
        host, and count it in team_rebuilds (the host adds them to its
        count, launch_code). Returns the status left for
        the host: 0 then, unless the lists overflowed (the host then
        rebuilds and raises)."""
        if st == 1:
            self._rebuild_stages()
            st = self._built_in_launch(st)
        return st

    @ti.func
    def _built_in_launch(self, st):
        """After lists built in a launch: count them in team_rebuilds and
        return 0, unless they overflowed (st is returned: the host then
        rebuilds and raises)."""
        if self._overflowed() == 0:
            st = 0
            self.team_rebuilds[None] += 1
        return st

    @ti.func
    def _team_barrier(self, g):
        """Member's g-th arrival at a spin barrier: wait until all self.team
        members have arrived g times. The arrival and the polls are atomic
        read-modify-writes, on x86-64 locked instructions, which the CPU keeps
        in order with every other load and store (runtime.team_steps allows
        no other CPU): what a member wrote before the barrier is what the
        others read after it (tests/test_fused.py compares the run bit for
        bit). A member that waits about 2^30 polls (seconds) flags status 16
        and goes on; the host then stops the run. Returns the polls (at most
        about 3.5 ns each on the VM of docs/performance.md)."""
        polls = arrive_and_wait(self.team_bar, LINE, self.team_zero[None], g * self.team)
        if polls > SPIN_CAP:
            ti.atomic_or(self.status[None], 16)
        return polls

    @ti.func
    def _team_stage(self, k: ti.template(), w, rec, parity, keep):
        """Member w's share of stage k (1: contacts, 2: motion): the bodies
        team_split[k - 1, w] to team_split[k - 1, w + 1] - 1. In stage 1 the
        member adds the reactions of its pairs within its share as it goes
        and leaves the others for stage 2's gather; the pair sums are in
        fixed point (contacts.fix), so they do not depend on the shares."""
        lo = self.team_split[k - 1, w]
        hi = self.team_split[k - 1, w + 1]
        for i in range(lo, hi):
            if self.body_active[i] == 1:
                if ti.static(k == 1):
                    contacts.body_contacts(self, i, rec, parity, False, lo, hi, keep)
                else:
                    motion.move_body(self, i, False)

    @ti.func
    def _team_weight(self, k: ti.template(), i):
        """Work of body i in stage k, in rough units: stage 1 evaluates its
        own pairs and static contacts, stage 2 integrates it."""
        wt = 0
        if self.body_active[i] == 1:
            if ti.static(k == 1):
                wt = 2 + self.pair_count[i] + self.spair_count[i]
            else:
                wt = 2        # integrate it (the gather reads only pairs from another member's share)
        return wt

    @ti.func
    def _team_shares(self, k: ti.template()):
        """Split the bodies into self.team ranges of about equal work in
        stage k (team_split[k - 1, :]) by _team_weight: the start, at a
        first launch, that _team_balance then corrects."""
        total = 0
        for i in range(self.n):
            total += self._team_weight(k, i)
        self.team_split[k - 1, 0] = 0
        for w in range(1, self.team + 1):
            self.team_split[k - 1, w] = self.n
        acc = 0
        w = 1
        for i in range(self.n):
            acc += self._team_weight(k, i)
            while w < self.team and acc * self.team >= total * w:
                self.team_split[k - 1, w] = i + 1
                w += 1

    @ti.func
    def _team_balance(self, k: ti.template(), b):
        """Move the boundaries of stage k's shares towards equal times, from
        the polls each member waited at the barrier after that stage
        (team_wait slot b): where member w waited longer than member w - 1,
        w - 1 finished later and gives bodies to w, by the difference / 512,
        at most n / (8 team) bodies a step. The weights of _team_shares miss
        what a pair costs (touching or not, a plane or not): 4,000 settled
        spheres on two threads had member 1 waiting 4,400-4,700 polls a step
        after stage 1 and member 0 500-1,200 (a poll is at most about 3.5 ns
        on the VM of docs/performance.md); with the boundary moved by the
        difference / 64 the shares swung, and both waited 5,000-7,000;
        with / 512 both 2,000-4,000, alike, as the steps' own jitter leaves. The
        shares do not enter the results (_team_stage): the run stays the
        same bit for bit."""
        cap = ti.max(1, self.n // (8 * self.team))
        for w in range(1, self.team):
            diff = self.team_wait[w * LINE + b] - self.team_wait[(w - 1) * LINE + b]
            move = ti.cast(ti.min(ti.max(diff // 512, -cap), cap), ti.i32)
            lo = self.team_split[k - 1, w - 1] + 1
            hi = self.team_split[k - 1, w + 1] - 1
            if lo <= hi:
                self.team_split[k - 1, w] = ti.min(ti.max(self.team_split[k - 1, w] - move, lo), hi)

    @ti.kernel
    def _team_steps_kernel(self, rec0: ti.i32, parity0: ti.i32, nmax: ti.i32) -> ti.i64:
        """_steps_kernel with self.team CPU threads (runtime.team_steps): one
        long-lived task per thread (one block of TEAM_BLOCK items each, the
        least Taichi splits a CPU loop into), which share out stage 1, meet,
        share out stage 2, meet, wait while member 0 does the serial stage 3,
        and meet again; after the last barrier all read the same status.
        Where a list rebuild alone is due and the rebuild is serial
        (runtime.serial_rebuild), the members build the lists together right
        there (_team_rebuild), so the launch goes on (ending it cost a
        relaunch, and waking the threads, at every rebuild: 4,000 spheres on
        two threads took 1.3-1.4 ms a step that way, 0.71-0.77 this way);
        the host rebuilds itself where the lists overflowed (it then
        raises). The shares are split by weight at the first launch, then
        moved after every step towards equal times (_team_balance). The same
        stages in the same order as _step_kernel: the same numbers bit for
        bit. Returns what _steps_kernel returns (launch_code)."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.team_bar[LINE] = 0
            self.team_rebuilds[None] = 0
            self.status[None] = 0
            if self.team_split[0, self.team] != self.n:    # a first launch: by weight, then _team_balance
                self._team_shares(1)
                self._team_shares(2)
            for w in range(self.team):
                for b in ti.static(range(3)):
                    self.team_wait[w * LINE + b] = 0
        ti.loop_config(block_dim=TEAM_BLOCK)
        for item in range(self.team * TEAM_BLOCK):
            if item % TEAM_BLOCK == 0:
                w = item // TEAM_BLOCK
                g = 0
                done = 0
                st = 0
                while done < nmax and st == 0:
                    parity = (parity0 + done) % 2
                    rec = -1                              # no load rows (advance(loads=False))
                    if rec0 >= 0:
                        rec = rec0 + done
                    self._team_stage(1, w, rec, parity, ti.select(done == nmax - 1, 1, 0))
                    g += 1
                    self.team_wait[w * LINE] = self._team_barrier(g)
                    self._team_stage(2, w, rec, parity, 0)
                    g += 1
                    self.team_wait[w * LINE + 1 + done % 2] = self._team_barrier(g)
                    if w == 0:
                        self._stage_3(rec, parity, False)
                        code = self.status[None]
                        self.team_raw[None] = code                  # what _step_kernel would leave
                        # this step's waits after stage 1 (written before the
                        # members came to the last barrier), the previous
                        # step's after stage 2 (before the one before)
                        self._team_balance(1, 0)
                        if done > 0:
                            self._team_balance(2, 1 + (done - 1) % 2)
                        self.team_status[None] = code
                        self.status[None] = 0
                    g += 1
                    self._team_barrier(g)
                    st = self.team_status[None]
                    if ti.static(self.serial_rebuild):
                        if st == 1:                # a list rebuild alone is due: all members build
                            g = self._team_rebuild(w, g)
                            st = self.team_status[None]
                    done += 1
                if w == 0:
                    self.status[None] = self.team_raw[None]      # as _step_kernel leaves it
                    self.fused_out[None] = launch_code(done, st, self.team_rebuilds[None])
        return self.fused_out[None]

    @ti.func
    def _team_rebuild(self, w, g):
        """Member w's part of a list rebuild in the team step, where a rebuild
        alone is due (status 1) and the rebuild is serial
        (runtime.serial_rebuild): the parts of _rebuild_stages in their
        order, the loops over the bodies shared by stage 2's shares, with a
        barrier wherever a part reads what another member wrote (the old
        lists and reverse counts, then the partners' reverse entries). The
        binning stays with member 0. Member 0 then sets team_status
        (_built_in_launch), as _rebuild_in_launch does. The lists are those
        of _rebuild_stages: each half list is built and sorted by its own
        body, and each reverse list sorted, whatever order the members
        added to it.
        (Before session 21, member 0 built all the lists while the others
        waited: about 1 ms a rebuild for 4,000 spheres, 3-8 rebuilds in
        300 steps.) Returns the member's barrier count."""
        lo = self.team_split[1, w]
        hi = self.team_split[1, w + 1]
        if w == 0:
            self._rebuild_begin()
        self._rebuild_save(lo, hi)
        if w == 0:
            self._rebuild_bin()
        g += 1
        self._team_barrier(g)
        self._rebuild_lists(lo, hi)
        g += 1
        self._team_barrier(g)
        if w == 0:
            self.team_status[None] = self._built_in_launch(1)
            self._rebuild_end()
        self._rebuild_sort(lo, hi)
        g += 1
        self._team_barrier(g)
        return g

    @ti.func
    def _rebuild_stages(self):
        """The list rebuild: its loops are parallel where called at a kernel's
        top level (_rebuild_kernel), serial inside a serial loop
        (_rebuild_serial_kernel, where Taichi also turns the atomics into
        plain loads and stores). The team step runs the same parts with its
        members sharing the loops over the bodies (_team_rebuild)."""
        self._rebuild_begin()
        self._rebuild_save(0, self.n)
        self._rebuild_bin()
        self._rebuild_lists(0, self.n)
        self._rebuild_sort(0, self.n)
        self._rebuild_end()

    @ti.func
    def _rebuild_begin(self):
        for k in range(3):
            self.overflow[k] = 0
        # the drift the list-validity test measures from (motion.move_body):
        # the midrange of the bodies' velocities now (min, max: order independent)
        self.v_lo[None] = ti.Vector([1e300, 1e300, 1e300])
        self.v_hi[None] = ti.Vector([-1e300, -1e300, -1e300])

    @ti.func
    def _rebuild_save(self, lo, hi):
        for i in range(lo, hi):
            neighbours.save_old_lists(self, i)

    @ti.func
    def _rebuild_bin(self):
        """The bodies into the grid's cells (cell_start, cell_items; the
        order within a cell may depend on the threads, the lists built from
        it do not: they are sorted) and the bodies' velocity range."""
        for c in range(self.n_cells):
            self.cell_count[c] = 0
        for i in range(self.n):
            c = -1
            if self.body_active[i] == 1:
                c = neighbours.cell_index(self, neighbours.cell_coords(self, self.body_x[i]))
                ti.atomic_add(self.cell_count[c], 1)
            self.body_cell[i] = c
        ti.loop_config(serialize=True)        # one pass, not float atomics on one shared line
        for i in range(self.n):
            if self.body_active[i] == 1:
                self.v_lo[None] = ti.min(self.v_lo[None], self.body_v[i])
                self.v_hi[None] = ti.max(self.v_hi[None], self.body_v[i])
        ti.loop_config(serialize=True)
        for c in range(self.n_cells):
            self.cell_start[c + 1] = self.cell_start[c] + self.cell_count[c]
            self.cell_count[c] = 0
        for i in range(self.n):
            c = self.body_cell[i]
            if c >= 0:
                r = ti.atomic_add(self.cell_count[c], 1)
                self.cell_items[self.cell_start[c] + r] = i

    @ti.func
    def _rebuild_lists(self, lo, hi):
        """The lists of bodies lo to hi - 1; each adds its reverse entries to
        its partners' lists (atomics: in any order, which _rebuild_sort
        then fixes)."""
        skin = self.skin[None]
        for i in range(lo, hi):
            if self.body_active[i] == 1:
                neighbours.build_lists(self, i, skin)
            else:
                self.pair_count[i] = 0
                self.spair_count[i] = 0

    @ti.func
    def _rebuild_sort(self, lo, hi):
        for i in range(lo, hi):
            neighbours.sort_reverse(self, i)

    @ti.func
    def _rebuild_end(self):
        self.drift_v[None] = ti.Vector([0.0, 0.0, 0.0])
        if self.v_lo[None][0] <= self.v_hi[None][0]:
            self.drift_v[None] = 0.5 * (self.v_lo[None] + self.v_hi[None])
        self.since_build[None] = 0

    @ti.func
    def _overflowed(self) -> ti.i32:
        """1 if a list was cut short (the host then reads `overflow`)."""
        over = 0
        if self.overflow[0] > self.max_pairs or self.overflow[1] > self.max_pairs or \
                self.overflow[2] > self.max_spairs:
            over = 1
        return over

    @ti.kernel
    def _rebuild_kernel(self) -> ti.i32:
        self._rebuild_stages()
        return self._overflowed()

    @ti.kernel
    def _rebuild_serial_kernel(self) -> ti.i32:
        """_rebuild_kernel as one serial task (on a CPU: runtime.serial_rebuild):
        the same loops in the same order, so the same lists, without the
        thread pool's wake-ups and the atomics' locked instructions."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            self._rebuild_stages()
        return self._overflowed()

    @ti.kernel
    def _update_derived(self):
        """What stage 2 keeps with each body's state, recomputed after the
        host has written it (or dt): body_n from body_q, and the predicted
        motion at the next force time (motion.predict)."""
        for i in range(self.n):
            self.body_n[i] = quat.rotate(self.body_q[i], ti.math.vec3(0.0, 0.0, 1.0))
            self.body_vp[i], self.body_wp[i] = motion.predict(self, i)

    @ti.kernel
    def _clear_loads(self, rows: ti.i32):
        for r, g, c in ti.ndrange(rows, self.load_hist.shape[1], 6):
            self.load_hist[r, g, c] = 0

    # ---------------------------------------------------------------- stepping
    def _rebuild(self):
        over = self._rebuild_serial_kernel() if self.serial_rebuild else self._rebuild_kernel()
        self.rebuild_count += 1
        if not over:
            return
        ov = self.overflow.to_numpy()
        if ov[0] > self.max_pairs or ov[1] > self.max_pairs:
            raise ContactOverflowError(
                f"a body has {max(ov[0], ov[1])} neighbours within reach but "
                f"numerics.max_neighbours = {self.max_pairs}; raise it (step {self.step_count})",
                field="numerics.max_neighbours", needed=max(ov[0], ov[1]))
        if ov[2] > self.max_spairs:
            raise ContactOverflowError(
                f"a body has {ov[2]} static segments within reach but "
                f"numerics.max_static_neighbours = {self.max_spairs}; raise it (step {self.step_count})",
                field="numerics.max_static_neighbours", needed=ov[2])

    def advance(self, steps: int, loads: bool = True):
        """Advance `steps` steps of dt. Returns the loads on the static bodies
        for each step, shape (steps, n_static, 6): force [N] then moment about
        the body's reference point [N m] (plane point; segment midpoint),
        as exerted by the dynamic bodies on it; None if loads=False."""
        if not (isinstance(steps, (int, np.integer)) and steps >= 0):
            raise SceneError("steps", steps, "a non-negative integer")
        set_cfg_optimization(self.cfg_opt)      # for the step kernels' first compile (runtime.cfg_optimization)
        rows = []
        dt = self.dt[None]
        done = 0
        while done < steps:
            m = min(self.chunk, steps - done)
            self._clear_loads(m)
            r = 0
            while r < m:
                row = r if loads else -1
                if self.fused or self.team:
                    kernel = self._team_steps_kernel if self.team else self._steps_kernel
                    k, st, built = read_launch_code(kernel(row, self.step_count % 2,
                                                           1 if self.step_count == 0 else m - r))
                    self.rebuild_count += built
                else:
                    k, st = 1, self._step_kernel(row, self.step_count % 2)
                r += k
                for _ in range(k):
                    self.step_count += 1
                    self.time += dt
                if self.step_count == 1:
                    self.kick[None] = 1.0
                    self._E0 = None
                    self._E0 = self._energy_terms()
                if st & 2:
                    raise InstabilityError(
                        f"step {self.step_count} (t = {self.time:.6g} s): body {self.bad_body[None]} "
                        f"moves faster than numerics.max_speed = {self.max_speed[None]} m/s or is NaN; "
                        f"the likely cause is a time step too large for the contact stiffness")
                if st & 4:
                    raise InstabilityError(
                        f"step {self.step_count} (t = {self.time:.6g} s): body {self.bad_body[None]} overlaps "
                        f"another body beyond numerics.max_overlap = {self.max_overlap[None]} of their dilation "
                        f"radii (cores nearly through each other); likely causes: bodies placed overlapping "
                        f"or on the wrong side of a plane, impacts too fast for k_n, or dt too large")
                if st & 16:
                    raise RuntimeError(f"step {self.step_count}: a thread of the team step waited seconds at a "
                                       f"barrier for the others (machine overloaded?); TICEBOOM_TEAM=0 turns "
                                       f"the team step off")
                if st & 1:
                    self._rebuild()
            if loads:
                rows.append(self._read_load_rows(m) / contacts.LOAD_SCALE)
            done += m
        if loads:
            return np.concatenate(rows) if rows else np.zeros((0, self.n_static, 6))
        return None

    def _read_load_rows(self, m: int) -> np.ndarray:
        """The first m rows of the load buffer, static bodies only (fixed
        point, as float64): a copy of what the steps wrote, not of the whole
        buffer (load_chunk rows)."""
        out = np.empty((m, max(self.n_static, 1), 6), np.int64)
        self._copy_rows(out)
        return out[:, :self.n_static].astype(np.float64)

    @ti.kernel
    def _copy_rows(self, out: ti.types.ndarray()):
        for r, g, c in ti.ndrange(out.shape[0], out.shape[1], 6):
            out[r, g, c] = self.load_hist[r, g, c]

    # ---------------------------------------------------------------- feed
    def _check_indices(self, idx, want_active: int):
        idx = np.atleast_1d(np.asarray(idx))
        if idx.dtype.kind not in "iu" or np.any(idx < 0) or np.any(idx >= self.n):
            raise SceneError("bodies", idx.tolist()[:8], f"integer indices in [0, {self.n})")
        act = self.body_active.to_numpy()
        bad = idx[act[idx] != want_active]
        if len(bad):
            raise SceneError("bodies", bad.tolist()[:8], "waiting (inactive) bodies" if want_active == 0
                             else "bodies in the run (active)")
        return idx.astype(int), act

    def activate(self, idx, x, v=None, q=None, w=None):
        """Bring waiting bodies into the run (a feed): centres x (k, 3) [m],
        velocities v (k, 3) [m/s] (default 0), orientations q (k, 4)
        (default flat), body-frame angular velocities w (k, 3) [rad/s]. The
        caller places them clear of other bodies. Their stored energy is
        booked as brought in, so the energy balance stays closed."""
        idx, act = self._check_indices(idx, 0)
        k = len(idx)
        x = np.asarray(x, float).reshape(k, 3)
        v = np.zeros((k, 3)) if v is None else np.asarray(v, float).reshape(k, 3)
        q = np.tile([1.0, 0, 0, 0], (k, 1)) if q is None else np.asarray(q, float).reshape(k, 4)
        w = np.zeros((k, 3)) if w is None else np.asarray(w, float).reshape(k, 3)
        if not all(np.all(np.isfinite(a)) for a in (x, v, q, w)):
            raise SceneError("activate", "non-finite entries", "finite x, v, q, w")
        q = q / np.linalg.norm(q, axis=1)[:, None]
        for f, val in ((self.body_x, x), (self.body_v, v), (self.body_q, q), (self.body_w, w),
                       (self.body_a, np.zeros((k, 3))), (self.body_alpha, np.zeros((k, 3)))):
            a = f.to_numpy()
            a[idx] = val
            f.from_numpy(a)
        self._update_derived()
        act[idx] = 1
        self.body_active.from_numpy(act)
        if self.contact_cache:
            self._new_epoch(idx)
        sc = self.scene
        e = (0.5 * sc.mass[idx] * np.sum(v * v, 1) + 0.5 * np.sum(sc.inertia[idx] * w * w, 1)
             - sc.mass[idx] * (x @ sc.gravity) + self._host_buoyancy_energy(idx, x, _rotate_z(q)))
        self._exchanged += float(e.sum())
        self._rebuild()

    def _new_epoch(self, idx):
        """Bodies idx were moved by the host: none of their pair geometry is reused."""
        e = self.body_epoch.to_numpy()
        e[idx] += 1
        self.body_epoch.from_numpy(e)

    def deactivate(self, idx):
        """Take bodies out of the run (e.g. ice that left the channel). Their
        stored energy is booked as taken out."""
        idx, act = self._check_indices(idx, 1)
        sc, dt = self.scene, self.dt[None]
        v = self.body_v.to_numpy()[idx] - 0.5 * dt * self.body_a.to_numpy()[idx]
        x = self.body_x.to_numpy()[idx] - dt * self.body_v.to_numpy()[idx]
        w = self.body_w.to_numpy()[idx]
        eb = self.body_e_buoy.to_numpy()
        e = (0.5 * sc.mass[idx] * np.sum(v * v, 1) + 0.5 * np.sum(sc.inertia[idx] * w * w, 1)
             - sc.mass[idx] * (x @ sc.gravity) + eb[idx])
        self._exchanged -= float(e.sum())
        eb[idx] = 0.0
        self.body_e_buoy.from_numpy(eb)
        for f in (self.plane_delta, self.spair_delta):
            a = f.to_numpy()
            a[idx] = 0.0
            f.from_numpy(a)
        act[idx] = 0
        self.body_active.from_numpy(act)
        sec = self.body_sec.to_numpy()
        sec[idx] = -1
        self.body_sec.from_numpy(sec)
        self._rebuild()

    def _host_buoyancy_energy(self, idx, x, normal):
        """-rho_w g V_sub z_b [J] for bodies idx at x with unit normals, from
        the same tables (BuoyancyTable.lookup: the kernel's bilinear rule)."""
        out = np.zeros(len(idx))
        if not self.has_buoyancy:
            return out
        rho, g = self.scene.water.rho, -self.scene.gravity[2]
        nz = np.minimum(np.abs(normal[:, 2]), 1.0)          # the kernel flips a floe upside down
        for k, i in enumerate(idx):
            vsub, bt, bn = self._tables[self._body_shape[i]].lookup(x[k, 2], np.arccos(nz[k]))
            zb = x[k, 2] - bt * np.sqrt(1.0 - nz[k] ** 2) + bn * nz[k]
            out[k] = -rho * g * vsub * zb
        return out

    def active(self) -> np.ndarray:
        """Boolean (n,): bodies in the run."""
        return self.body_active.to_numpy().astype(bool)

    def set_plane_active(self, name: str, active: bool):
        """Switch a plane (e.g. the temporary barrier) on or off."""
        names = self.scene.static_names[:self.n_planes]
        if name not in names:
            raise SceneError("plane", name, f"one of {names}")
        self.plane_active[names.index(name)] = int(bool(active))

    def set_water(self, cd: float | None = None, vw: float | None = None):
        """Change the drag coefficient Cd [-] and water speed V_w [m/s] during
        a run (the paper's two phases)."""
        if not self.has_water:
            raise SceneError("water", None, "the scene has no water (SceneBuilder.set_water)")
        if cd is not None:
            if not (np.isfinite(cd) and cd >= 0):
                raise SceneError("water.cd", cd, ">= 0")
            self.cd[None] = cd
        if vw is not None:
            if not np.isfinite(vw):
                raise SceneError("water.vw", vw, "a finite speed in m/s")
            self.vw[None] = vw

    def set_dt(self, dt: float):
        if not dt > 0:
            raise SceneError("dt", dt, "> 0 s")
        self.dt[None] = dt
        self._update_derived()            # the predicted motion depends on dt

    # ---------------------------------------------------------------- restart
    _HOST = ("step_count", "time", "_E0", "_ke_max", "_exchanged", "rebuild_count")

    def _fields(self, scratch: bool = False) -> dict:
        """The Taichi fields of this simulation's state by attribute name;
        with scratch, every field (the launches' own too)."""
        from taichi.lang.field import Field
        return {k: v for k, v in vars(self).items()
                if isinstance(v, Field) and (scratch or k not in self._SCRATCH_FIELDS)}

    def full_state(self) -> tuple[dict[str, np.ndarray], dict]:
        """Everything the next step depends on, for an exact restart: every
        device field (positions, velocities, orientations, angular
        velocities, accelerations, contact lists and their tangential
        history, drag-section sums, water and plane settings, energy
        accumulators) as numpy arrays, and the host counters (step, time,
        energy reference). restore() puts it back bit for bit.
        The pair forces and arms kept for the host (contacts) are those of
        the last step; a slot beyond its body's pair count is unused, and is
        given as 0 there, as is its overlap (a launch of many steps writes
        them in its last step only: contacts.body_contacts,
        contacts.sphere_pairs), so the state does not depend on how the
        steps were launched."""
        arrays = self._field_block(tuple(self._fields())).to_numpy()
        live = np.arange(self.max_pairs)[None, :] < arrays["pair_count"][:, None]
        for k in ("pair_force", "pair_arm_a", "pair_delta"):
            if arrays[k].shape[:2] == live.shape:
                arrays[k][~live] = 0.0
        return arrays, {k: getattr(self, k) for k in self._HOST}

    def restore(self, arrays: dict[str, np.ndarray], host: dict):
        """Put back a full_state() of a simulation built from the same scene."""
        fields = self._fields()
        block = self._field_block(tuple(fields))
        shapes = {k: lay[2] + lay[3] for k, lay in block.layout.items()}     # as to_numpy's arrays
        arrays = {k: v for k, v in arrays.items() if k not in self._LEGACY_REUSE_FIELDS + self._SCRATCH_FIELDS}
        now = None
        for k in self._TRANSIENT_FIELDS:       # written and read within one step: absent from older checkpoints
            if k not in arrays and k in fields:
                now = block.to_numpy() if now is None else now
                arrays[k] = now[k]
        for k in self._WARM_FIELDS:            # older checkpoints: no warm starts
            if k not in arrays and k in fields:
                arrays[k] = np.zeros(shapes[k])
            elif k in fields and arrays[k].ndim == 2:
                arrays[k] = warm_directions(arrays[k])
        for k in self._PLANE_FIELDS:           # older checkpoints: all planes listed
            if k not in arrays and k in fields:
                arrays[k] = np.full(shapes[k], -1, np.int32)
        missing = set(fields) - set(arrays)
        missing_reuse = bool(missing) and missing <= set(self._REUSE_FIELDS) and set(arrays) <= set(fields)
        if missing_reuse:        # a checkpoint written before the resting-pair shortcut: start it afresh
            fields = {k: f for k, f in fields.items() if k in arrays}
        if set(arrays) != set(fields):
            raise SceneError("checkpoint", sorted(set(arrays) ^ set(fields))[:5],
                             "the fields of a simulation built from the same scene and ticeboom version")
        for k, f in fields.items():
            a, shape = arrays[k], shapes[k]
            if k in self._unused:          # a scene of spheres before session 14 kept its arms
                arrays[k] = a = np.zeros(shape)
            if a.shape != shape and self._slot_grown(a.shape, shape):
                # numerics.max_neighbours raised on resume: slots beyond a body's
                # pair count are unused (the next rebuild fills them), so the
                # lists, their history and their shortcut data are kept and padded
                if k == "rev_ref":         # owner * slots + slot (neighbours.build_lists): re-encode
                    a = (a // a.shape[1]) * shape[1] + a % a.shape[1]
                arrays[k] = np.pad(a, [(0, b - c) for b, c in zip(shape, a.shape)])
            elif a.shape != shape:
                raise SceneError(f"checkpoint.{k}", a.shape,
                                 f"shape {shape}: a simulation built from the same scene")
        for k in ("body_f_pair", "body_t_pair"):
            if k in arrays and arrays[k].dtype != np.int64:   # f64 before session 15 (empty)
                arrays[k] = arrays[k].astype(np.int64)
        (self._field_block(tuple(fields)) if missing_reuse else block).from_numpy(arrays)
        self._update_derived()
        for k in self._HOST:
            setattr(self, k, host[k])
        if missing_reuse:
            self.reuse[None] = self.scene.numerics.reuse_distance
            self._reset_reuse()

    def _slot_grown(self, old: tuple, new: tuple) -> bool:
        """True if a field of shape `old` is a pair-slot field (bodies x slots
        x ...) of a run with fewer slots per body than this one."""
        return (len(old) == len(new) >= 2 and old[0] == new[0] == self.n and new[1] == self.max_pairs
                and old[1] < new[1] and old[2:] == new[2:])

    # ---------------------------------------------------------------- read-back
    def state(self) -> dict[str, np.ndarray]:
        """Current state as numpy arrays: x (n,3) [m] at step n, v (n,3)
        [m/s] and w (n,3) body-frame [rad/s] at step n-1/2, q (n,4), normal
        (n,3) world unit normal (disk axis)."""
        q = self.body_q.to_numpy()
        return dict(x=self.body_x.to_numpy(), v=self.body_v.to_numpy(), q=q,
                    w=self.body_w.to_numpy(), normal=_rotate_z(q), active=self.active())

    def contacts(self) -> dict[str, np.ndarray]:
        """Touching contacts of the last force evaluation.

        Body-body: pair_i, pair_j, pair_force (force on i from j [N]) and
        pair_point (contact point [m]). Static: static_body, static_id
        (index into static_names), static_force (force on the body [N]),
        static_point. Plus drag (n, 3): the water drag force on each body [N].
        (After an InstabilityError, pair_force and pair_point may be those
        of an earlier step: a launch of many steps stores them in its last.)"""
        dt = self.dt[None]
        x = self.body_x.to_numpy() - dt * self.body_v.to_numpy()     # positions at the force time
        cnt = self.pair_count.to_numpy()
        M = self.max_pairs
        used = (np.arange(M)[None, :] < cnt[:, None]) & (self.pair_delta.to_numpy() > 0)
        ii, kk = np.nonzero(used)
        pj = self.pair_j.to_numpy()[ii, kk]
        if self.spheres_only:       # the middle of the overlap on the line of centres (contacts.contact_frame)
            d = x[ii] - x[pj]
            nrm = d / np.linalg.norm(d, axis=1)[:, None]
            arm = -(self.scene.R2[ii] - 0.5 * self.pair_delta.to_numpy()[ii, kk])[:, None] * nrm
        else:
            arm = self.pair_arm_a.to_numpy()[ii, kk]
        out = dict(pair_i=ii.astype(np.int32), pair_j=pj.astype(np.int32),
                   pair_force=self.pair_force.to_numpy()[ii, kk], pair_point=x[ii] + arm)
        bodies, ids, forces, points = [], [], [], []
        if self.n_planes:
            pd = self.plane_delta.to_numpy()
            pd[~self.active()] = 0.0
            b, p = np.nonzero(pd > 0)
            bodies.append(b), ids.append(p)
            forces.append(self.plane_force.to_numpy()[b, p]), points.append(self.plane_cp.to_numpy()[b, p])
        if self.n_segs:
            sc = self.spair_count.to_numpy()
            used = (np.arange(self.max_spairs)[None, :] < sc[:, None]) & (self.spair_delta.to_numpy() > 0)
            b, k = np.nonzero(used)
            bodies.append(b), ids.append(self.n_planes + self.spair_id.to_numpy()[b, k])
            forces.append(self.spair_force.to_numpy()[b, k]), points.append(self.spair_cp.to_numpy()[b, k])
        cat = lambda parts, shape: np.concatenate(parts) if parts else np.zeros(shape)  # noqa: E731
        out.update(static_body=cat(bodies, 0).astype(np.int32), static_id=cat(ids, 0).astype(np.int32),
                   static_force=cat(forces, (0, 3)), static_point=cat(points, (0, 3)),
                   drag=self.body_f_drag.to_numpy())
        return out

    def static_names(self) -> list[str]:
        return list(self.scene.static_names)

    def reuse_counts(self) -> tuple[int, int]:
        """(fresh, reused): body-body narrow-phase evaluations since the
        shortcut was last reset, computed afresh and taken from the resting-pair
        shortcut (both 0 when it is off)."""
        if not self.contact_cache:
            return 0, 0
        c = self.reuse_count.to_numpy().sum(axis=0)
        return int(c[0]), int(c[1])

    def contact_count(self) -> int:
        """Number of touching body-body pairs."""
        return int(np.count_nonzero(self._slots(self.pair_delta, self.pair_count) > 0))

    @staticmethod
    def _slots(field, count):
        """The used slots of a per-body slot field (n, M, ...), flattened: a
        list that shrank at a rebuild leaves stale values beyond its count."""
        a = field.to_numpy()
        used = np.arange(a.shape[1])[None, :] < count.to_numpy()[:, None]
        return a[used]

    _E_COLS = 18     # columns of _energy_rows

    @ti.kernel
    def _energy_rows(self, out: ti.types.ndarray()):
        """Per body, at the time of the last force evaluation: m|v|^2,
        I.w^2, -m g.x, sum |F_t|^2 and sum delta^2 over its contact slots
        (pairs and static segments; planes if active), its buoyancy
        potential, damping, slip, drag work and |drag work| accumulators,
        active flag, position (3) and orientation (4)."""
        dt = self.dt[None]
        g = self.gravity[None]
        for i in range(self.n):
            v = self.body_v[i] - 0.5 * dt * self.body_a[i]
            x = self.body_x[i] - dt * self.body_v[i]
            w = self.body_w[i] - 0.5 * dt * self.body_alpha[i]
            I = self.body_inertia[i]
            m = self.body_mass[i]
            ft2 = 0.0
            d2 = 0.0
            for k in range(self.pair_count[i]):
                ft2 += self.pair_ft[i, k].norm_sqr()
                d2 += self.pair_delta[i, k] ** 2
            for k in range(self.spair_count[i]):
                ft2 += self.spair_ft[i, k].norm_sqr()
                d2 += self.spair_delta[i, k] ** 2
            if self.body_active[i] == 1:
                for p in range(self.n_planes):
                    ft2 += self.plane_ft[i, p].norm_sqr()
                    d2 += self.plane_delta[i, p] ** 2
            out[i, 0] = m * v.dot(v)
            out[i, 1] = I[0] * w[0] * w[0] + I[1] * w[1] * w[1] + I[2] * w[2] * w[2]
            out[i, 2] = -m * x.dot(g)
            out[i, 3] = ft2
            out[i, 4] = d2
            out[i, 5] = self.body_e_buoy[i]
            out[i, 6] = self.body_e_damp[i]
            out[i, 7] = self.body_e_slip[i]
            out[i, 8] = self.body_e_drag[i]
            out[i, 9] = self.body_e_drag_abs[i]
            out[i, 10] = ti.cast(self.body_active[i], ti.f64)
            for c in ti.static(range(3)):
                out[i, 11 + c] = x[c]
            for c in ti.static(range(4)):
                out[i, 14 + c] = self.body_q[i][c]

    def _energy_terms(self):
        """The energy terms from one kernel pass over the bodies (_energy_rows)."""
        s = self.scene
        r = np.empty((self.n, self._E_COLS), np.float64)
        self._energy_rows(r)
        act = r[:, 10] == 1.0
        e_teth = 0.0
        if self.n_tethers:
            x_all, q = r[:, 11:14], r[:, 14:18]
            ends = []
            for e in range(2):
                b = s.tether_body[:, e]
                p = s.tether_anchor[:, e].copy()
                on = b >= 0
                p[on] = x_all[b[on]] + (s.tether_s[on, e] * s.R1[b[on]])[:, None] * _rotate_z(q[b[on]])
                ends.append(p)
            stretch = np.maximum(0.0, np.linalg.norm(ends[1] - ends[0], axis=1) - s.tether_rest)
            e_teth = float(0.5 * np.sum(s.tether_k * stretch ** 2))
        kt = self.kt[None]
        kn = self.kn[None]
        return dict(
            kinetic_translation=float(0.5 * np.sum(r[act, 0])),
            kinetic_rotation=float(0.5 * np.sum(r[act, 1])),
            potential=float(np.sum(r[act, 2])),
            elastic_normal=float(0.5 * kn * np.sum(r[:, 4])),
            elastic_tangential=float(np.sum(r[:, 3]) / (2 * kt)),
            buoyancy=float(np.sum(r[:, 5])),
            damping=float(np.sum(r[:, 6])),
            slip=float(np.sum(r[:, 7])),
            drag_work=float(np.sum(r[:, 8])),
            drag_work_abs=float(np.sum(r[:, 9])),
            elastic_tether=e_teth, exchanged=self._exchanged)

    def energy(self) -> EnergyReport:
        """Energy terms and the balance error (see EnergyReport). Built with
        Numerics.energy_bookkeeping = False, damping, slip, drag_work,
        balance_error and residual are NaN after the first step: they are
        not recorded."""
        if self.step_count == 0:      # nothing evaluated yet: the initial state, no contacts counted
            e = dict(kinetic_translation=float(0.5 * np.sum(self.scene.mass * np.sum(self.scene.v ** 2, 1))),
                     kinetic_rotation=float(0.5 * np.sum(self.scene.inertia * self.scene.w ** 2)),
                     potential=float(-np.sum(self.scene.mass * (self.scene.x @ self.scene.gravity))),
                     elastic_normal=0.0, elastic_tangential=0.0, damping=0.0, slip=0.0)
            return EnergyReport(time=0.0, balance_error=0.0, buoyancy=0.0, drag_work=0.0, **e)
        e = self._energy_terms()
        stored = lambda d: sum(d[k] for k in ("kinetic_translation", "kinetic_rotation", "potential",  # noqa: E731
                                             "buoyancy", "elastic_normal", "elastic_tangential",
                                             "elastic_tether"))
        e0 = self._E0
        diss = e["damping"] + e["slip"] - e0["damping"] - e0["slip"]
        work = e["drag_work"] - e0["drag_work"] + e["exchanged"] - e0["exchanged"]
        work_abs = e["drag_work_abs"] - e0["drag_work_abs"] + abs(e["exchanged"] - e0["exchanged"])
        self._ke_max = max(self._ke_max, e["kinetic_translation"] + e["kinetic_rotation"],
                           e0["kinetic_translation"] + e0["kinetic_rotation"])
        resid = stored(e) - stored(e0) + diss - work
        scale = diss + work_abs + self._ke_max
        err = abs(resid) / scale if scale > 0 else 0.0
        del e["drag_work_abs"]
        if not self.energy_bookkeeping:       # not recorded (Numerics.energy_bookkeeping)
            e.update(damping=math.nan, slip=math.nan, drag_work=math.nan)
            err = resid = math.nan
        return EnergyReport(time=self.time - self.dt[None], balance_error=err, residual=resid, **e)


def _rotate_z(q: np.ndarray) -> np.ndarray:
    """World image of body +z for unit quaternions (n, 4)."""
    w, x, y, z = q.T
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)
