"""Several steps per kernel launch (runtime.fused_steps, serial CPU) against
one launch per step, and the list rebuild as one serial task
(runtime.serial_rebuild) against its parallel loops: the same run bit for
bit."""
import numpy as np
import pytest

from test_flume import short_flume
from ticeboom import InstabilityError
from ticeboom.engine.solver import Simulation
from ticeboom.flume import build_flume
from ticeboom.scenefile import case_from_dict


def _run(fused: bool, steps: int, **numerics):
    d = short_flume("rough")
    d["numerics"].update(numerics)
    sb, _ = build_flume(case_from_dict(d))
    sim = sb.build()
    own = sim.fused, sim.serial_rebuild
    sim.fused = sim.serial_rebuild = fused
    launches = []
    kernel = sim._steps_kernel
    sim._steps_kernel = lambda *a: launches.append(a[2]) or kernel(*a)
    try:
        sim.set_water(cd=0.05, vw=0.4)
        loads = sim.advance(steps)
        arrays, host = sim.full_state()
        return (loads, arrays, host, sim.energy(), int(np.count_nonzero(sim.pair_delta.to_numpy() > 0)),
                len(launches))
    finally:
        del sim._steps_kernel
        sim.fused, sim.serial_rebuild = own
        sim.release()


@pytest.mark.xdist_group("short_flumes")
def test_fused_steps_give_the_run_of_one_launch_per_step():
    one = _run(False, 1500)
    many = _run(True, 1500)
    assert one[2]["rebuild_count"] > 5 and one[4] > 10          # lists rebuilt, floes in contact
    assert one[5] == 0 and many[5] < 1500 / 10                   # one launch per step / per 10 or more
    assert np.array_equal(one[0], many[0]) and np.abs(one[0]).max() > 0   # boom and wall loads, every step
    for k in one[1]:
        if k != "fused_out":
            assert np.array_equal(one[1][k], many[1][k]), k
    assert one[2] == many[2]                                      # step, time, energy reference, rebuilds
    assert one[3] == many[3]


@pytest.mark.xdist_group("short_flumes")
def test_fused_steps_stop_at_the_step_that_blows_up():
    msgs = []
    for fused in (False, True):
        with pytest.raises(InstabilityError) as e:
            _run(fused, 3000, dt=0.06, check_dt=False)
        msgs.append(str(e.value))
    assert msgs[0] == msgs[1] and "step " in msgs[0]


@pytest.mark.xdist_group("short_flumes")
def test_loads_summed_after_the_loops_equal_the_atomic_sums():
    # A parallel CPU step sums the static loads in the serial stage 3 from
    # the contact slots (contacts.static_loads); a GPU with atomics in stage 1
    # (runtime.serial_loads). Both are integer sums: the same rows. (The fused
    # step records them as it goes: test_fused_steps_give_the_run_...)
    rows = []
    for serial in (True, False):
        d = short_flume("rough")
        sb, _ = build_flume(case_from_dict(d))
        sim = Simulation(sb.freeze())      # a fresh one, not from the pool: its kernels are compiled below
        sim.fused = False                  # one launch per step: the parallel step's loads
        sim.serial_loads = serial          # before the step kernel compiles; not released (its kernels differ)
        sim.set_water(cd=0.05, vw=0.4)
        rows.append(sim.advance(800))
    assert np.abs(rows[0][:, :, :3]).max() > 0.1             # walls, boom and bed loaded
    assert np.array_equal(rows[0], rows[1])
