"""The team step: the step kernel run by a team of CPU threads that meet at
spin barriers (runtime.team_steps), with the list rebuild shared out too.

Each member of the team is one long-lived task; the members share out
stage 1 and stage 2 by ranges of bodies (team_split), meet at a barrier
after each, and member 0 does the serial stage 3. The shares move towards
equal times from the polls each member waited (_team_balance); the pair
sums are in fixed point (pair_sums.fix), so the results do not depend on
the shares: the same numbers bit for bit as the step kernel.
"""
import taichi as ti

from ..runtime import SPIN_CAP, TEAM_BLOCK, TEAM_LINE as LINE, arrive_and_wait
from . import contacts, motion
from .status import REBUILD, STALLED, launch_code


class TeamStep:
    """The team step's kernel and ti.funcs (a part of Simulation)."""

    @ti.func
    def _team_barrier(self, g):
        """Member's g-th arrival at a spin barrier: wait until all self.team
        members have arrived g times. The arrival and the polls are atomic
        read-modify-writes, on x86-64 locked instructions, which the CPU keeps
        in order with every other load and store (runtime.team_steps allows
        no other CPU): what a member wrote before the barrier is what the
        others read after it (tests/test_fused.py compares the run bit for
        bit). A member that waits about 2^30 polls (seconds) flags StepStatus.STALLED
        and goes on; the host then stops the run. Returns the polls (at most
        about 3.5 ns each on the VM of docs/performance.md)."""
        polls = arrive_and_wait(self.team_bar, LINE, self.team_zero[None], g * self.team)
        if polls > SPIN_CAP:
            ti.atomic_or(self.status[None], STALLED)
        return polls

    @ti.func
    def _team_stage(self, k: ti.template(), w, rec, parity, keep):
        """Member w's share of stage k (1: contacts, 2: motion): the bodies
        team_split[k - 1, w] to team_split[k - 1, w + 1] - 1. In stage 1 the
        member adds the reactions of its pairs within its share as it goes
        and leaves the others for stage 2's gather; the pair sums are in
        fixed point (pair_sums.fix), so they do not depend on the shares."""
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
                        if st == REBUILD:          # a list rebuild alone is due: all members build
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
        alone is due (status REBUILD) and the rebuild is serial
        (runtime.serial_rebuild): the parts of _rebuild_stages in their
        order, the loops over the bodies shared by stage 2's shares, with a
        barrier wherever a part reads what another member wrote (the old
        lists and reverse counts, then the partners' reverse entries). The
        binning stays with member 0. Member 0 then sets team_status
        (_built_in_launch), as _rebuild_in_launch does. The lists are those
        of _rebuild_stages: each half list is built and sorted by its own
        body, and each reverse list sorted, whatever order the members
        added to it (member 0 building all the lists while the others wait
        takes about 1 ms a rebuild for 4,000 spheres, 3-8 rebuilds in 300
        steps). Returns the member's barrier count."""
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
            self.team_status[None] = self._built_in_launch(REBUILD)
            self._rebuild_end()
        self._rebuild_sort(lo, hi)
        g += 1
        self._team_barrier(g)
        return g
