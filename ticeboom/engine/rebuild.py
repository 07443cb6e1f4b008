"""The list rebuild: the grid binning and the Verlet lists with their
reverse lists (neighbours.*), as kernels and as the parts the launches of
several steps and the team step call in their own loops.

A rebuild saves the old lists (their tangential history is carried to the
new ones), bins the bodies into the grid (count, prefix sum, scatter),
builds each body's half list and static lists and sorts the reverse
lists, and resets the drift the list-validity test measures from.
"""
import taichi as ti

from ..errors import ContactOverflowError
from . import neighbours


class ListRebuild:
    """The list rebuild's kernels, ti.funcs and host call (a part of Simulation)."""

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

    # ---------------------------------------------------------------- host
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
