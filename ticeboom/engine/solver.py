"""Simulation: a built scene on the device, composed of its parts by role.

    fields     the device fields: layout, allocation, fill (Fields)
    step       the step as a list of stages, its kernels, advance (Stepping)
    team       the step run by a team of CPU threads (TeamStep)
    rebuild    the list rebuild with the neighbour lists (ListRebuild)
    feed       bodies in and out, run-time settings (Feed)
    restart    full_state and restore (Restart)
    readback   state, contacts, counts (ReadBack)
    energy     the energy terms and balance (Energy)
    status     the step's status bits (StepStatus) and launch codes

This module keeps what ties them together: the plan of a scene (sizes,
flags, grid: the Python constants the kernels compile with), the pool of
released simulations whose compiled kernels a new one of the same layout
reuses, and the start.
"""
import numpy as np
import taichi as ti
from taichi.lang.field import Field

from ..runtime import (cfg_optimization, fused_steps, serial_loads, serial_rebuild, set_cfg_optimization,
                       slot_buffers, team_steps)
from .energy import Energy
from .feed import Feed
from .fields import Fields
from .kinds import BodyKind, EdgeRule, RotationScheme
from .readback import ReadBack
from .rebuild import ListRebuild
from .restart import Restart
from .scene import SceneData
from .step import Stepping
from .team import TeamStep


@ti.data_oriented
class Simulation(Fields, Stepping, TeamStep, ListRebuild, Feed, Restart, ReadBack, Energy):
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
        self.has_segment_bodies = bool(np.any(scene.kind == BodyKind.SEGMENT))
        # every body a sphere (R1 = 0): the centres are the closest points, no narrow phase
        self.spheres_only = bool(np.all(scene.kind == BodyKind.DISK) and np.all(scene.R1 == 0.0))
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
        self.drag_implicit = bool(w is not None and w.drag_scheme == "implicit")
        # every floe of one planar size: Eq. 4's share by area is exactly 1 / (visible floes)
        disks = np.asarray(scene.kind) == BodyKind.DISK
        radii = (np.asarray(scene.R1) + np.asarray(scene.R2))[disks]
        self.equal_floes = bool(radii.size == 0 or np.all(radii == radii[0]))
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
