"""Run a flume case: feed, Phase 1 behind the barrier, Phase 2 against the boom.

The run is a loop over intervals of `output.series_interval` simulated
seconds; each interval advances the engine, then

    feed      insert floes at the entry line (Phase 1, until the cover is long enough)
    remove    take out floes that left over the downstream weir
    measure   boom, wall, barrier and drag forces, cover extent, speeds, energy
    record    a series row; a snapshot every `output.snapshot_interval`
    decide    phase change or stop (rules below)

Stopping rules (docs/physics.md, "The CRREL flume scene"):

* Phase 1 ends when the feed has stopped (the cover reached
  `channel.cover_upstream` upstream of the boom) and the ice is at rest (mean
  floe speed below `run.rest_speed` for `run.rest_hold` s), or at
  `run.phase1_max`. H1 is probed then; the barrier is removed and the water
  switches to Cd2, Vw2.
* Phase 2 ends when the ice is at rest again (boom held), when a fraction
  `run.fail_fraction` of the floes has passed the boom (boom failed), or at
  `run.phase2_max` (not at rest; reported).
* Ctrl-C (KeyboardInterrupt) also ends the run: the outputs are written from
  the state reached, with stop_reason "interrupted at t = ...".

* A guard stops an unstable run (NaN, speeds or overlaps no physical case
  reaches: checked every step in the kernel; energy created beyond
  `numerics.energy_tolerance`: checked every series row) with a message
  naming the step, the time, the body and the likely cause; the outputs up
  to the last good row and the last checkpoint are kept (stop_reason
  "unstable: ...").

Equilibrium forces in the summary are means over the last `run.average`
s of the run (ticeboom.flume.summary).

Pair slots: a run whose bodies need more pair slots than
`numerics.max_neighbours` stops with ContactOverflowError; run_case then
continues it from its last checkpoint with more slots (grown_slots), up to
GROW_TIMES times and MAX_SLOTS slots, which gives the run that many slots
give from the start.

Restart: every `output.checkpoint_interval` s of simulated time, and when
the run is stopped by Ctrl-C or SIGTERM, the full state goes to
DIR/checkpoint.h5 (ticeboom.flume.checkpoint; written atomically). A run started
with resume=True continues from it and gives, bit for bit, the results of
the uninterrupted run (same thread count); run.h5 is continued from the
checkpoint's row, without gap or overlap. Ctrl-C and SIGTERM are taken at
the end of the current series interval; a second Ctrl-C stops at once.
"""
from __future__ import annotations

import json
import logging
import math
import os
import signal
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .checkpoint import (GROW_TIMES, MAX_SLOTS, NAME as CHECKPOINT, grown_slots, read_checkpoint,
                         with_saved_slots, write_checkpoint)
from ..errors import ContactOverflowError, InstabilityError, OutputError
from .flume import FEED_JITTER, build_flume, random_entries, wall_margin
from .measure import (COVER_BIN, PROFILE_SPACING, CoverExtent, boom_crossings, boom_side, cover_extent, cover_report,
                      planar_area, probe_points, probe_thickness)
from ..io.output import RunWriter
from ..io.progress import Progress
from ..io.provenance import provenance, utc_now
from .rundir import prepare_output
from .scaling import froude
from .scenefile import Case, case_to_dict, load_case, resolve_scene
from .summary import run_summary

log = logging.getLogger(__name__)

# the driver's fixed lengths [m] and speeds [m/s] at length_scale 1 (they scale with it: froude)
FEED_GAP = 0.01            # a fed floe this far clear of the floes near the entry
FEED_WALL_GAP = 0.005      # ... and of the walls
WEIR = 0.05                # floes this close to the channel's end leave over the weir
PASSED_BEYOND = 0.3        # a floe this far downstream of the boom's apex has passed it
# the stages a run's wall time is booked under (FlumeRun.stage; summary.json: wall_time_by_stage_s)
# ("first_interval": the first of each invocation, which compiles or loads the kernels)
STAGES = ("first_interval", "settle", "phase1_feeding", "phase1_coming_to_rest", "phase2_moving", "phase2_at_rest")
COVER_SLACK = 0.25         # the feed stops this close to the Phase 1 target
ENERGY_SPEED_FLOOR = 0.05  # the energy guard's reference speed at least this


@dataclass
class Loads:
    """Column indices into the static-load array."""
    boom: list[int]
    walls: list[int]
    barrier: int
    other: list[int]


@dataclass
class RunState:
    phase: int = 1
    feeding: bool = True
    fed: int = 0
    passed: int = 0
    removed: int = 0
    rest_since: float | None = None
    phase1_end: float | None = None
    stop_reason: str = ""
    H1: float = float("nan")
    H1_points: int = 0
    cover1: CoverExtent | None = None      # the cover at the end of Phase 1
    cover1_report: dict | None = None      # its floes, area fraction and thickness profile (measure.cover_report)
    rows: list = field(default_factory=list)
    current_on: bool = False               # the current has started (after run.settle)
    next_snapshot: float = 0.0
    next_checkpoint: float = 0.0
    last_feed: float = -1e9
    wall_before: float = 0.0               # wall time up to the last checkpoint, resumes included [s]
    passed_under: int = 0                  # floes whose centre crossed the boom line below the logs' axis
    passed_over: int = 0                   # ... at or above it
    boom_side: np.ndarray | None = None    # per body at the last row: -1 upstream, +1 downstream, 0 inactive
    crossed: np.ndarray | None = None      # per body: already counted as under or over
    started_utc: str | None = None         # start of the run's first invocation (provenance)
    timing: dict = field(default_factory=dict)   # per stage (STAGES): [engine s, driver s, simulated s]


class _StopRequest:
    """Ctrl-C and SIGTERM set a flag that the run takes at the end of the
    current series interval (a second Ctrl-C raises at once). Only in the
    main thread; elsewhere (a Dask worker thread) signals keep their handlers."""

    def __init__(self):
        self.signal = None
        self.saved = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.saved[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.signal is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum).name

    def __exit__(self, *exc):
        for sig, h in self.saved.items():
            signal.signal(sig, h)
        return False


class FlumeRun:
    """One run of a case. Use run_case() for the whole thing."""

    def __init__(self, case: Case, out: Path, scene_text: str = "", progress: bool = True,
                 render_final: bool = True, resume: bool = False, overwrite: bool = False,
                 wall_limit: float | None = None, force_resume: bool = False):
        self.case = case
        self.force_resume = force_resume
        self.wall_limit = wall_limit
        self.render_final = render_final
        self.out = Path(out)
        self.progress = progress
        self.bar = Progress(0.0, enabled=False)              # run() starts the report
        self.sb, self.layout = build_flume(case)         # a scene that cannot be built stops here
        self.mode = prepare_output(self.out, resume, overwrite)
        if self.mode == "done":
            return
        self.sim = self.sb.build()
        self.rng = np.random.default_rng(case.seed + 1_000_003)
        names = self.sim.static_names()
        lay = self.layout
        self.loads = Loads(boom=[names.index(n) for n in lay.anchor_names],
                           walls=[names.index(n) for n in lay.wall_names],
                           barrier=names.index("barrier"),
                           other=[names.index(n) for n in ("bed", "inlet")])
        self.floe_mask = np.zeros(self.sim.n, bool)            # floes, not boom logs
        self.floe_mask[lay.floes] = True
        self.rho = self.sim.scene.R1 + self.sim.scene.R2      # bounding radius of each body [m]
        self.zc = np.zeros(self.sim.n)                         # floating centre height of each floe [m]
        self.zc[lay.floes] = lay.zc_floe
        self.waiting = list(lay.floes[lay.prefilled:][::-1])     # pop() gives the lowest index
        self.st = RunState(fed=lay.prefilled)
        self.dt = case.numerics.dt
        self.steps_per_row = max(1, int(round(case.output.series_interval / self.dt)))
        self.t_wall0 = time.perf_counter()
        self.case_json = case_to_dict(case)
        self.scene_text = scene_text
        if self.mode == "resume":
            try:
                self._resume()
            except BaseException:
                self.sim.release()
                raise
            return
        self.st.started_utc = utc_now()
        self.writer = self._new_writer(scene_text)
        self.st.next_checkpoint = case.output.checkpoint_interval

    def _new_writer(self, scene_text: str) -> RunWriter:
        case, lay, sc = self.case, self.layout, self.sim.scene
        return RunWriter(
            self.out / "run.h5", self.case_json, scene_text,
            dict(body_kind=sc.kind, R1=sc.R1, R2=sc.R2, material=sc.material, mass=sc.mass,
                 floe_index=lay.floes, boom_index=lay.boom, plane_point=sc.plane_point,
                 plane_normal=sc.plane_normal, seg_a=sc.seg_a, seg_b=sc.seg_b, seg_radius=sc.seg_radius,
                 static_names=self.sim.static_names(), link_rest=lay.link_rest,
                 material_names=sc.material_names),
            dict(length=case.channel.length, width=case.channel.width, depth=case.channel.depth,
                 boom_x=case.channel.boom_x, barrier_x=case.barrier_x, walls=case.channel.walls,
                 cover_target_x=case.cover_target_x, boom_apex_x=lay.boom_apex_x), provenance=self.provenance())

    def provenance(self, finished: bool = False) -> dict:
        """The run's provenance record (ticeboom.io.provenance); finished: with the end time now."""
        prov = provenance(self.case_json, self.st.started_utc)
        if finished:
            prov["finished_utc"] = utc_now()
        return prov

    # ------------------------------------------------------------ restart
    def checkpoint(self):
        """Write DIR/checkpoint.h5: the engine's full state and the driver's."""
        self.writer.flush()
        arrays, engine_host = self.sim.full_state()
        self.st.wall_before += time.perf_counter() - self.t_wall0
        self.t_wall0 = time.perf_counter()
        host = dict(engine=engine_host, run=self.st, waiting=self.waiting, rng=self.rng.bit_generator.state,
                    writer_rows=self.writer.rows, writer_snaps=self.writer.snaps)
        write_checkpoint(self.out / CHECKPOINT, arrays, host, self.case_json, self.sim.step_count, self.sim.time)

    def _resume(self):
        arrays, host, _, _ = read_checkpoint(self.out / CHECKPOINT, self.case_json, self.force_resume)
        self.sim.restore(arrays, host["engine"])
        self.st, self.waiting = host["run"], host["waiting"]
        if not hasattr(self.st, "timing"):        # a checkpoint written before the stage timing
            self.st.timing = {}
        self.rng.bit_generator.state = host["rng"]
        try:
            self.writer = RunWriter.reopen(self.out / "run.h5", host["writer_rows"], host["writer_snaps"])
        except OutputError as e:                 # run.h5 lost or damaged: rebuild its series from the checkpoint
            log.warning("%s; writing a new run.h5 with the checkpoint's series "
                        "(the snapshots before the checkpoint are lost)", e)
            (self.out / "run.h5").unlink(missing_ok=True)
            self.writer = self._new_writer(self.scene_text)
            for r in self.st.rows:
                self.writer.add_row(r)
            self.writer.flush()
        self.t_wall0 = time.perf_counter()

    # ------------------------------------------------------------ stages
    def feed(self, t: float, x: np.ndarray, act: np.ndarray):
        """Insert floes at the entry line at water speed, flat at their
        floating height, at most feed.rate a second, each clear of the floes
        already near the entry (a gap of FEED_GAP between bounding circles)
        and of the walls (FEED_WALL_GAP): at random lateral positions
        (feed.lateral = "random", each floe by its own radius) or on fixed
        lanes ("lanes", spaced for the largest floe)."""
        c, lay = self.case, self.layout
        if t - self.st.last_feed < c.feed.interval - 1e-9 or not self.waiting:
            return
        self.st.last_feed = t
        rho, ls = float(self.rho[lay.floes].max()), c.length_scale
        pitch = 2 * rho + FEED_GAP * ls
        m = wall_margin(c)
        y_lo, y_hi = m + rho + FEED_WALL_GAP * ls, c.channel.width - m - rho - FEED_WALL_GAP * ls
        quota = max(1, int(math.floor(c.feed.rate * c.feed.interval)))
        near = act & (x[:, 0] < c.feed.x + 2 * pitch)
        xn = x[near, :2]
        if c.feed.lateral == "lanes":
            lanes = np.arange(y_lo, y_hi + 1e-9, pitch)
            jit = FEED_JITTER * ls
            y = lanes + self.rng.uniform(-jit, jit, len(lanes))
            xin = np.full(len(y), c.feed.x) + self.rng.uniform(-jit, jit, len(lanes))
            free = [k for k in range(len(y))
                    if len(xn) == 0 or np.min(np.hypot(xn[:, 0] - xin[k], xn[:, 1] - y[k])) > pitch]
            free = free[:quota]
            if free:
                free = self.rng.permutation(free)[:min(len(free), len(self.waiting))]
            xy = np.c_[xin[free], y[free]] if len(free) else np.zeros((0, 2))
        else:
            r = self.rho[self.waiting[:-quota - 1:-1]]           # the next floes, in the order they are fed
            gap = FEED_WALL_GAP * ls
            xy = random_entries(self.rng, xn, c.feed.x, m + r + gap, c.channel.width - m - r - gap, FEED_GAP * ls,
                                len(r), jitter=FEED_JITTER * ls, near_radius=self.rho[near], radius=r)
        if not len(xy):
            return
        idx = np.array([self.waiting.pop() for _ in range(len(xy))])
        pos = np.c_[xy, self.zc[idx]]
        vel = np.c_[np.full(len(xy), self.sim.vw[None]), np.zeros((len(xy), 2))]
        self.sim.activate(idx, pos, vel)
        self.st.fed += len(idx)

    def remove_outflow(self, x: np.ndarray, act: np.ndarray):
        """Floes past the end of the channel leave over the weir."""
        c = self.case
        gone = np.flatnonzero(act & self.floe_mask & (x[:, 0] > c.channel.length - WEIR * c.length_scale))
        if len(gone):
            self.sim.deactivate(gone)
            self.st.removed += len(gone)

    def forces(self, L: np.ndarray) -> dict:
        """Interval means of the loads: x components [N]."""
        m = L.mean(axis=0)
        lo = self.loads
        return dict(boom_force=float(m[lo.boom, 0].sum()), wall_force=float(m[lo.walls, 0].sum()),
                    barrier_force=float(m[lo.barrier, 0]), other_force=float(m[lo.other, 0].sum()),
                    anchor_left=m[lo.boom[0], :3], anchor_right=m[lo.boom[1], :3])

    def probe(self, s: dict, act: np.ndarray, ext) -> tuple[float, dict]:
        """Probed thickness of the floes act of state s: the mean H [m] and the probes."""
        c, sc = self.case, self.sim.scene
        pts = probe_points(ext, c.channel.width, c.output.probes, self.rng, 0.5 * c.output.probe_diameter)
        th = probe_thickness(s["x"][act], s["normal"][act], sc.R1[act], sc.R2[act], pts,
                             0.5 * c.output.probe_diameter)
        ok = np.isfinite(th)
        H = float(th[ok].mean()) if ok.any() else float("nan")
        return H, dict(x=pts[:, 0] if len(pts) else np.zeros(0), y=pts[:, 1] if len(pts) else np.zeros(0),
                       thickness=th)

    def cover(self, s: dict, act: np.ndarray, ext) -> dict:
        """The cover of the floes act of state s as the experiments measured
        it (measure.cover_report: floes, area fraction, thickness profile)."""
        c, sc = self.case, self.sim.scene
        return cover_report(s["x"][act], s["normal"][act], sc.R1[act], sc.R2[act], ext, c.channel.width,
                            PROFILE_SPACING * c.length_scale, probe_radius=0.5 * c.output.probe_diameter)

    # ------------------------------------------------------------ loop
    def run(self) -> dict:
        """Run to a stopping rule; returns the summary (also DIR/summary.json)."""
        if self.mode == "done":
            return json.loads((self.out / "summary.json").read_text())
        c, sim = self.case, self.sim
        if self.mode == "new":
            sim.set_water(cd=c.water.cd1, vw=0.0)
        self.t_start = time.perf_counter()
        log.info("%s %s into %s at t = %.1f s", "resuming" if self.mode == "resume" else "running", c.name,
                 self.out, sim.time)
        log.debug("provenance: %s", self.provenance())
        self.bar = Progress(self.t_end(), sim.time, enabled=self.progress)
        try:
            return self._loop()
        finally:
            self.bar.close()
            sim.release()                           # its fields and kernels serve the next run of this layout

    def _loop(self) -> dict:
        c, sim, st = self.case, self.sim, self.st
        complete = True
        try:
            with _StopRequest() as stop:
                first = True
                while True:
                    stage, t0 = ("first_interval" if first else self.stage()), time.perf_counter()
                    first = False
                    loads = sim.advance(self.steps_per_row)
                    t1 = time.perf_counter()
                    st.stop_reason = self.interval(loads)
                    if not st.stop_reason and self.wall_limit is not None and \
                            time.perf_counter() - self.t_start >= self.wall_limit:
                        stop.signal = "wall limit"
                    if not st.stop_reason and stop.signal:
                        st.stop_reason = f"interrupted ({stop.signal}) at t = {sim.time:.1f} s (not at rest)"
                        self.checkpoint()                # --resume continues from here
                    elif not st.stop_reason and sim.time >= st.next_checkpoint - 1e-9:
                        self.checkpoint()
                        st.next_checkpoint += c.output.checkpoint_interval
                    acc = st.timing.setdefault(stage, [0.0, 0.0, 0.0])
                    acc[0] += t1 - t0
                    acc[1] += time.perf_counter() - t1
                    acc[2] += self.steps_per_row * self.dt
                    if st.stop_reason:
                        break
        except KeyboardInterrupt:                   # a second Ctrl-C: outputs from the last row, no checkpoint
            if not st.rows:
                self.writer.close_after_error(dict(stop_reason="interrupted", sim_time_s=sim.time))
                raise
            st.stop_reason = f"interrupted at t = {sim.time:.1f} s (not at rest; resume from the last checkpoint)"
            complete = False
        except InstabilityError as e:               # keep what was good: rows so far, the last checkpoint
            self.writer.close_after_error(dict(stop_reason=f"unstable: {e}", sim_time_s=sim.time))
            raise
        except BaseException:
            self.writer.close_after_error(dict(stop_reason="error", sim_time_s=sim.time))
            raise
        self.bar.close()
        return self._finish(complete and not st.stop_reason.startswith("interrupted"))

    def stage(self) -> str:
        """The stage of the run now (STAGES), under which the next interval's
        wall time is booked (summary.json: wall_time_by_stage_s)."""
        st = self.st
        if not st.current_on:
            return "settle"
        if st.phase == 1:
            return "phase1_feeding" if st.feeding else "phase1_coming_to_rest"
        return "phase2_moving" if st.rest_since is None else "phase2_at_rest"

    def interval(self, L: np.ndarray) -> str:
        """After one series interval: the stages of the module docstring.
        Returns the stop reason, "" to go on."""
        c, sim, st, lay = self.case, self.sim, self.st, self.layout
        t = sim.time
        if not st.current_on and t >= c.run.settle - 1e-9:
            sim.set_water(cd=c.water.cd1, vw=c.water.vw1)
            st.current_on = True
        s = sim.state()
        e = sim.energy()                          # of the state the steps reached, before the feed changes it
        self.energy_guard(e, s)
        act = s["active"] & self.floe_mask
        x = s["x"]
        if st.feeding and st.current_on:                                       # feed
            self.feed(t, x, s["active"])
        self.remove_outflow(x, s["active"])                                    # remove
        passed_now = int(np.count_nonzero(act & (x[:, 0] > lay.boom_apex_x + PASSED_BEYOND * c.length_scale)))
        st.passed = max(st.passed, passed_now + st.removed)
        self.count_crossings(x, act)
        F = self.forces(L)
        ext = cover_extent(x[act], self.rho[act], c.channel.width, bin_m=COVER_BIN * c.length_scale)
        speed = float(np.linalg.norm(s["v"][act], axis=1).mean()) if act.any() else 0.0
        drag = float(s["drag"][act, 0].sum())
        row = dict(time=t, phase=st.phase, drag_force=drag, floes_active=int(act.sum()),                # record
                   floes_passed=st.passed, mean_speed=speed, cover_edge=ext.edge_x,
                   cover_length=ext.length_m, energy_balance_error=e.balance_error,
                   boom_heave=self.boom_heave(x), **F)
        self.writer.add_row(row)
        st.rows.append(row)
        if t >= st.next_snapshot - 1e-9:
            self.writer.add_snapshot(t, st.phase, "periodic", s)
            st.next_snapshot += c.output.snapshot_interval
        self.bar.update(t, self.t_end(), st.phase, int(act.sum()))
        return self.decide(t, x, act, ext, speed, s)

    def count_crossings(self, x, act):
        """Floes that crossed the boom line since the last row, under or over
        the logs (measure.boom_crossings); each floe counts once, a slot
        taken by a new floe counts afresh."""
        lay, st = self.layout, self.st
        if not len(lay.boom):
            return
        side, z_axis = boom_side(x, x[lay.boom], self.case.channel.width, self.case.channel.boom_x)
        side = np.where(act, side, 0).astype(np.int8)
        if st.boom_side is not None and len(st.boom_side) == len(side):   # (a checkpoint of older code: None)
            st.crossed &= ~((st.boom_side == 0) & (side != 0))
            under, over = boom_crossings(st.boom_side, side, x[:, 2], z_axis)
            st.passed_under += int((under & ~st.crossed).sum())
            st.passed_over += int((over & ~st.crossed).sum())
            st.crossed |= under | over
        else:
            st.crossed = np.zeros(len(side), bool)
        st.boom_side = side

    def boom_heave(self, x) -> float:
        """Highest rise of a log's axis above its floating rest height [m]:
        ice riding under the boom lifts it (a 28 mm log at 550 kg/m^3 floats 15.1 mm
        deep: 15 mm up it is out of the water)."""
        b = self.layout.boom
        return float((x[b, 2] - self.layout.boom_z_rest).max()) if len(b) else float("nan")

    def decide(self, t, x, act, ext, speed, s) -> str:
        """Phase change or stop (module docstring). Returns the stop reason or ""."""
        c, st = self.case, self.st
        if st.phase == 1 and st.current_on:
            # feed while the cover (plus the floes still drifting to it) is short
            transit = act & (x[:, 0] < ext.edge_x) if np.isfinite(ext.edge_x) else act
            extra = planar_area(self.rho[transit]) / (c.channel.width * 0.8)
            long_enough = (np.isfinite(ext.edge_x)
                           and ext.edge_x - extra <= c.cover_target_x + COVER_SLACK * c.length_scale)
            st.feeding = bool(self.waiting) and not long_enough
        at_rest = st.current_on and speed < c.run.rest_speed
        st.rest_since = (st.rest_since if st.rest_since is not None else t) if at_rest else None
        rested = st.rest_since is not None and t - st.rest_since >= c.run.rest_hold - 1e-9
        if st.phase == 1 and ((st.current_on and not st.feeding and rested)
                              or t >= c.run.settle + c.run.phase1_max - 1e-9):
            self._end_phase1(t, s, ext)
        elif st.phase == 2:
            if st.passed >= c.run.fail_fraction * st.fed:
                return "boom failed"
            if rested and t - st.phase1_end >= c.run.average:
                return "at rest"
            if t >= self.t_end() - 1e-9:
                return "phase2_max reached (not at rest)"
        return ""

    def t_end(self) -> float:
        """Latest end of the run [s]: Phase 2 ends run.phase2_max after Phase 1
        (the scene's value: a resume may raise it, checkpoint.GROWABLE)."""
        r = self.case.run
        if self.st.phase1_end is None:
            return r.settle + r.phase1_max + r.phase2_max
        return self.st.phase1_end + r.phase2_max

    def energy_guard(self, e, s: dict):
        """Stop a run that creates energy (the kernel already stops NaN,
        runaway speeds and deep overlaps at the step they happen): the
        balance error above numerics.energy_tolerance and the energy created
        above that fraction of the ice's kinetic energy at the water speed
        (a floor: early in a run the error's scale is tiny)."""
        c = self.case
        tol, err = c.numerics.energy_tolerance, e.balance_error
        act = s["active"]
        v_ref = max(c.water.vw1, c.water.vw2, froude(ENERGY_SPEED_FLOOR, "speed", c.length_scale))
        e_ref = 0.5 * float(self.sim.scene.mass[act].sum()) * v_ref ** 2
        if err > tol and abs(e.residual) > tol * e_ref:
            v = np.linalg.norm(s["v"], axis=1) * s["active"]
            raise InstabilityError(
                f"step {self.sim.step_count} (t = {self.sim.time:.6g} s): the energy balance error {err:.3g} "
                f"exceeds numerics.energy_tolerance = {tol}; the fastest body is {int(np.argmax(v))} at "
                f"{v.max():.3g} m/s; the likely cause is a time step too large for the contact stiffness "
                f"(numerics.dt = {self.dt} s). If the error grew slowly and nothing ran away, "
                f"--resume --set numerics.energy_tolerance=... continues from the last checkpoint")

    def _end_phase1(self, t, s, ext):
        c, sim, st = self.case, self.sim, self.st
        act = s["active"] & self.floe_mask
        st.H1, probes = self.probe(s, act, ext)
        st.H1_points = int(np.isfinite(probes["thickness"]).sum())
        st.cover1 = ext
        st.cover1_report = self.cover(s, act, ext)
        self.writer.add_snapshot(t, 1, "end of phase 1", s, sim.contacts(), probes)
        sim.set_plane_active("barrier", False)
        sim.set_water(cd=c.water.cd2, vw=c.water.vw2)
        st.phase = 2
        st.feeding = False
        st.phase1_end = t
        st.rest_since = None

    def _finish(self, complete: bool = True) -> dict:
        c, sim, st, lay = self.case, self.sim, self.st, self.layout
        s = sim.state()
        act = s["active"] & self.floe_mask
        ext = cover_extent(s["x"][act], self.rho[act], c.channel.width, bin_m=COVER_BIN * c.length_scale)
        H2, probes = self.probe(s, act, ext)
        self.writer.add_snapshot(sim.time, st.phase, "end of run", s, sim.contacts(), probes)
        e = sim.energy()
        summary = run_summary(c, st, ext, H2, probes, self.cover(s, act, ext), int(act.sum()), e, sim, self.dt,
                              st.wall_before + time.perf_counter() - self.t_wall0, complete,
                              self.provenance(finished=True), lay.sizes.report(lay.size_class, lay.size_class[:st.fed]))
        self.writer.close(summary, complete)
        tmp = self.out / "summary.json.tmp"                # written last, atomically: its presence means done
        tmp.write_text(json.dumps(summary, indent=1))
        os.replace(tmp, self.out / "summary.json")
        if complete:                                         # finished: nothing to resume
            (self.out / CHECKPOINT).unlink(missing_ok=True)
        try:
            from ..io.plots import plot_forces
            plot_forces(self.out / "run.h5", self.out / "forces.png", title=c.name)
        except ImportError:                         # matplotlib missing: the data are in run.h5
            pass
        if self.render_final:                       # a Fig. 3 frame of the final state
            try:
                from ..io.render import render_run
                render_run(self.out, self.out / "frames", labels={"end of run"})
            except Exception as e:                  # noqa: BLE001 - a picture must never cost the run's outputs
                log.warning("the final frame was not rendered (%s)", e)
        return summary


def run_case(case: Case, out, scene_text: str = "", progress: bool = True, render_final: bool = True,
             resume: bool = False, overwrite: bool = False, wall_limit: float | None = None,
             force_resume: bool = False) -> dict:
    """Run a validated case; write out/run.h5, out/summary.json, out/forces.png
    and (render_final) out/frames/ with a Fig. 3 frame of the end of the run.

    An output folder that already holds a run is refused (OutputExistsError)
    unless overwrite (start again) or resume (continue from its checkpoint;
    a finished run returns its summary; no checkpoint: start again).
    wall_limit [s]: stop cleanly with a checkpoint after this much wall
    time (a batch job's limit); resume continues it (each continuation
    after a pair-slot growth gets the whole limit again). A checkpoint of
    other code is refused unless force_resume (checkpoint.read_checkpoint).
    Too few pair slots: continued with more (module docstring); a resume
    keeps the slots the run had grown to (with_saved_slots)."""
    if resume:
        case = with_saved_slots(case, Path(out))
    for grown in range(GROW_TIMES + 1):
        try:
            return FlumeRun(case, Path(out), scene_text, progress, render_final, resume, overwrite, wall_limit,
                            force_resume).run()
        except ContactOverflowError as e:
            now = case.numerics.max_neighbours
            if e.field != "numerics.max_neighbours" or grown == GROW_TIMES or now >= MAX_SLOTS:
                raise
            more = grown_slots(now, e.needed)
            log.warning("%s", e)
            log.warning("continuing from the last checkpoint with numerics.max_neighbours = %d (the same run "
                        "as with %d slots from the start)", more, more)
            case = replace(case, numerics=replace(case.numerics, max_neighbours=more))
            resume, overwrite = True, False


def run_scene_file(path, out, overrides: dict | None = None, progress: bool = True, render_final: bool = True,
                   resume: bool = False, overwrite: bool = False, wall_limit: float | None = None,
                   force_resume: bool = False) -> dict:
    """Run a scene file (a path or a built-in scene's name: scenefile.resolve_scene); run_case."""
    path = resolve_scene(path)
    case = load_case(path, overrides)
    return run_case(case, out, path.read_text(), progress, render_final, resume, overwrite, wall_limit,
                    force_resume)
