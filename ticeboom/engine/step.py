"""The step as a list of stages, its kernels and the host loop (advance).

One step is one kernel launch with two parallel loops:

    stage 1  contacts.body_contacts   narrow phase + Eqs. 1-3, per body's own pairs,
                                      static segments and planes; static loads
    stage 2  motion.move_body         gather forces in fixed order, integrate,
                                      flag list rebuild / instability
    stage 3  water.section_sums       (scenes with water) one serial pass: Eq. 4's
                                      section sums for the next step

and, only when some body moved half the skin, the list rebuild (rebuild).
On a CPU the steps may run several to a launch: serially (_steps_kernel)
or by a team of threads (team). Every variant runs the same stages in the
same order, so the same numbers bit for bit.
"""
import numpy as np
import taichi as ti

from ..errors import SceneError
from ..runtime import set_cfg_optimization
from . import contacts, motion, water
from .status import REBUILD, StepStatus, launch_code, raise_for_status, read_launch_code


class Stepping:
    """The step kernels and the host loop (a part of Simulation)."""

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
        """Where a list rebuild alone is due (status st = REBUILD), build the lists
        here as _rebuild_serial_kernel does (for a serial rebuild only), so
        that a launch of several steps goes on instead of returning to the
        host, and count it in team_rebuilds (the host adds them to its
        count, launch_code). Returns the status left for
        the host: 0 then, unless the lists overflowed (the host then
        rebuilds and raises)."""
        if st == REBUILD:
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

    @ti.kernel
    def _clear_loads(self, rows: ti.i32):
        for r, g, c in ti.ndrange(rows, self.load_hist.shape[1], 6):
            self.load_hist[r, g, c] = 0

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
                raise_for_status(self, st)
                if st & StepStatus.REBUILD:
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
