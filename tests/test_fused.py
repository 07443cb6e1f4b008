"""Several steps per kernel launch (runtime.fused_steps, serial CPU) against
one launch per step, and the list rebuild as one serial task
(runtime.serial_rebuild) against its parallel loops: the same run bit for
bit."""
import numpy as np
import pytest

from flume_helpers import short_flume
from ticeboom import InstabilityError
from ticeboom.engine.solver import Simulation
from ticeboom.flume.flume import build_flume
from ticeboom.flume.scenefile import case_from_dict


def _run(fused: bool, steps: int, drag_point: str = "centre", drag_scheme: str = "explicit", **numerics):
    d = short_flume("rough")
    d["water"]["drag_point"] = drag_point
    d["water"]["drag_scheme"] = drag_scheme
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
@pytest.mark.parametrize("drag_point, scheme", [("centre", "explicit"), ("underside", "explicit"),
                                               ("underside", "implicit")])
def test_fused_steps_give_the_run_of_one_launch_per_step(drag_point, scheme):
    one = _run(False, 1500, drag_point, scheme)
    many = _run(True, 1500, drag_point, scheme)
    assert one[2]["rebuild_count"] > 5 and one[4] > 10          # lists rebuilt, floes in contact
    assert one[5] == 0 and many[5] < 1500 / 10                   # one launch per step / per 10 or more
    assert np.array_equal(one[0], many[0]) and np.abs(one[0]).max() > 0   # boom and wall loads, every step
    for k in one[1]:
        if k != "fused_out" and not k.startswith("team_"):      # a launch's own bookkeeping
            assert np.array_equal(one[1][k], many[1][k]), k
    assert one[2] == many[2]                                      # step, time, energy reference, rebuilds
    assert one[3] == many[3]


def test_fused_sphere_steps_give_the_run_of_one_launch_per_step():
    # A scene of spheres keeps n x F_t per slot for the gather and sums the
    # moments as stage 1 goes in the fused step (contact_law.sphere_moment):
    # the same run bit for bit.
    from ticeboom.model.packs import dense_pack
    runs = []
    for fused in (False, True):
        sim = dense_pack(64, sphere=True, dt=5e-4).build()
        own = sim.fused, sim.serial_rebuild
        sim.fused = sim.serial_rebuild = fused
        try:
            sim.advance(600, loads=False)
            runs.append(sim.full_state() + (sim.energy(), sim.contacts()))
        finally:
            sim.fused, sim.serial_rebuild = own
            sim.release()
    (a0, h0, e0, c0), (a1, h1, e1, c1) = runs
    assert h0["rebuild_count"] > 2 and len(c0["pair_i"]) > 64
    assert np.abs(a0["body_w"]).max() > 1.0                  # frictional moments turned them
    for k in a0:
        assert np.array_equal(a0[k], a1[k]), k
    assert h0 == h1 and e0 == e1
    for k in c0:
        assert np.array_equal(c0[k], c1[k]), k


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


_TEAM_SCRIPT = r"""
import json, sys
import numpy as np
import ticeboom
ticeboom.init("cpu", threads=2)
from ticeboom import InstabilityError
from ticeboom.flume.flume import build_flume
from ticeboom.flume.scenefile import case_from_dict
d = json.loads(sys.argv[1])
sb, _ = build_flume(case_from_dict(d))
sim = sb.build()
launches = []
kernel = sim._team_steps_kernel
sim._team_steps_kernel = lambda *a: launches.append(a[2]) or kernel(*a)
sim.set_water(cd=0.05, vw=0.4)
if len(sys.argv) > 4:                      # resume a state written by another process
    z = np.load(sys.argv[4])
    sim.restore({k[2:]: z[k] for k in z.files if k.startswith("a_")}, json.loads(str(z["host"])))
try:
    loads = sim.advance(int(sys.argv[2]))
except InstabilityError as e:
    np.savez(sys.argv[3], message=str(e), team=sim.team)
    sys.exit(0)
arrays, host = sim.full_state()
np.savez(sys.argv[3], loads=loads, team=sim.team, launches=len(launches), energy=json.dumps(sim.energy().__dict__),
         host=json.dumps(host, default=float), **{"a_" + k: v for k, v in arrays.items()})
"""


def _team_run(tmp_path, mode: str, steps: int, resume=None, **numerics):
    """The short rough flume on two Taichi threads in a subprocess, with the
    team step (TICEBOOM_TEAM=always) or one launch per step (0); from the
    state saved in the file `resume` if given."""
    import json
    import os
    import subprocess
    import sys
    d = short_flume("rough")
    d["numerics"].update(numerics)
    out = tmp_path / f"team_{mode}_{len(numerics)}.npz"
    env = dict(os.environ, TICEBOOM_TEAM=mode)
    cmd = [sys.executable, "-c", _TEAM_SCRIPT, json.dumps(d), str(steps), str(out)]
    subprocess.run(cmd + ([str(resume)] if resume else []), env=env, check=True, timeout=600)
    return dict(np.load(out))


@pytest.mark.xdist_group("short_flumes")
def test_team_steps_give_the_run_of_one_launch_per_step(tmp_path):
    # Two threads meeting at spin barriers, many steps per launch
    # (runtime.team_steps), against Taichi's parallel loops launched once a
    # step: the same run bit for bit, loads included.
    team = _team_run(tmp_path, "always", 1200)
    one = _team_run(tmp_path, "0", 1200)
    assert int(team["team"]) == 2 and int(one["team"]) == 0
    assert 0 < int(team["launches"]) < 1200 / 5 and int(one["launches"]) == 0
    assert np.abs(team["loads"]).max() > 0 and np.array_equal(team["loads"], one["loads"])
    for k in team:
        if k not in ("team", "launches"):
            assert np.array_equal(team[k], one[k]), k
    assert not any(k.startswith("a_team_") for k in team)        # a launch's scratch is not state


@pytest.mark.xdist_group("short_flumes")
def test_a_state_resumes_on_another_thread_count(tmp_path):
    # full_state() of this (one-thread) process, restored by the two-thread
    # team step: the launches' scratch, shaped by the thread count, is not
    # part of it (a state that carried it could not resume on another
    # thread count), and the run goes on as it would have here.
    import json
    d = short_flume("rough")
    sb, _ = build_flume(case_from_dict(d))
    sim = sb.build()
    try:
        sim.set_water(cd=0.05, vw=0.4)
        sim.advance(600)
        arrays, host = sim.full_state()
        saved = tmp_path / "state.npz"
        np.savez(saved, host=json.dumps(host, default=float), **{"a_" + k: v for k, v in arrays.items()})
        loads = sim.advance(400)
        after, host_after = sim.full_state()
    finally:
        sim.release()
    team = _team_run(tmp_path, "always", 400, resume=saved)
    assert int(team["team"]) == 2
    assert np.abs(loads).max() > 0 and np.array_equal(team["loads"], loads)
    for k, v in after.items():
        assert np.array_equal(team["a_" + k], v), k
    assert json.loads(str(team["host"])) == json.loads(json.dumps(host_after, default=float))


@pytest.mark.xdist_group("short_flumes")
def test_team_steps_stop_at_the_step_that_blows_up(tmp_path):
    msgs = [str(_team_run(tmp_path, mode, 3000, dt=0.06, check_dt=False)["message"]) for mode in ("always", "0")]
    assert msgs[0] == msgs[1] and "step " in msgs[0]


_TEAM_SPHERES = r"""
import sys
import numpy as np
import os
import ticeboom
ticeboom.init("cpu", threads=int(os.environ.get("TEST_THREADS", "2")))
from ticeboom.model.builder import Numerics
from ticeboom.model.packs import dense_pack
skin = float(sys.argv[2]) if len(sys.argv) > 2 else None
numerics = Numerics(dt=1e-3, sphere_orientation=False, **({"skin": skin} if skin else {}))
sim = dense_pack(600, sphere=True, numerics=numerics).build()
sim.advance(400, loads=False)
arrays, host = sim.full_state()
np.savez(sys.argv[1], team=sim.team, slot_buffers=sim.slot_buffers, **arrays)
"""


def _sphere_runs(tmp_path, envs: dict, skin: str = "") -> dict:
    """_TEAM_SPHERES in a subprocess for each named environment."""
    import os
    import subprocess
    import sys
    runs = {}
    for name, env in envs.items():
        out = tmp_path / f"spheres_{name}.npz"
        subprocess.run([sys.executable, "-c", _TEAM_SPHERES, str(out)] + ([skin] if skin else []), check=True,
                       timeout=600, env=dict(os.environ, **env))
        runs[name] = dict(np.load(out))
    return runs


def _same_run(a: dict, b: dict):
    for k in a:
        if k not in ("team", "slot_buffers"):
            assert np.array_equal(a[k], b[k]), k


def test_team_steps_of_spheres_give_the_run_of_one_launch_per_step(tmp_path):
    # A scene of spheres keeps n x F_t per slot (contact_law.sphere_moment):
    # the team's members scatter within their shares and gather the pairs
    # whose owner lies in another share; one launch per step gathers all.
    runs = _sphere_runs(tmp_path, {"always": dict(TICEBOOM_TEAM="always"), "0": dict(TICEBOOM_TEAM="0")})
    team, one = runs["always"], runs["0"]
    assert int(team["team"]) == 2 and int(one["team"]) == 0
    assert not team["slot_buffers"] and not one["slot_buffers"]       # 600 spheres: in the slots
    assert np.abs(team["body_w"]).max() > 0.1 and (team["pair_delta"] > 0).sum() > 600
    _same_run(team, one)


def test_sphere_pair_results_in_local_buffers_give_the_same_run(tmp_path):
    # runtime.slot_buffers (large sphere scenes): the passes of
    # spheres.sphere_pairs hand their results on in local buffers and
    # store them in the slots only for the gather (a partner in a later
    # member's share) and the host (a launch's last step). Forced on for
    # 600 spheres (rounds of SPHERE_CHUNK = 8 slots: with a skin of 0.1 m
    # bodies with more pairs than that take two rounds), against the slots
    # with one launch per step on two threads: the team step on two threads
    # and one serial launch of many steps on one thread give the same run.
    runs = _sphere_runs(tmp_path, {
        "slots": dict(TICEBOOM_TEAM="0", TICEBOOM_SLOT_BUFFERS="0"),
        "team": dict(TICEBOOM_TEAM="always", TICEBOOM_SLOT_BUFFERS="1"),
        "serial": dict(TEST_THREADS="1", TICEBOOM_SLOT_BUFFERS="1")}, skin="0.1")
    ref = runs["slots"]
    assert not ref["slot_buffers"] and int(runs["team"]["team"]) == 2 and int(runs["serial"]["team"]) == 0
    assert (ref["pair_count"] > 8).any() and (ref["pair_delta"] > 0).sum() > 600
    for name in ("team", "serial"):
        assert runs[name]["slot_buffers"], name
        _same_run(runs[name], ref)


def test_pair_sum_scale_is_the_largest_safe_power_of_two():
    # the fixed point of the pair sums: 256 terms at the force bound stay
    # below 2^62, twice the scale would not; the paper's floes get 2^43
    from ticeboom.engine.pair_sums import PAIR_SUM_TERMS, pair_sum_scale
    kn, eta, mu, reach, lever = 2000.0, 5.15, 1.0, 0.015, 0.077
    s = pair_sum_scale(kn, eta, mu, reach, lever)
    assert s == 2.0 ** 43
    bound = PAIR_SUM_TERMS * (1 + mu) * (kn * reach + eta * 100.0) * max(1.0, lever)
    assert bound * s < 2.0 ** 62 <= 2 * bound * s
    assert pair_sum_scale(2e8, eta, mu, reach, lever) < s            # stiffer: coarser, never overflowing


_PIN_SCRIPT = r"""
import json, os, sys
import ticeboom
from ticeboom import runtime
ticeboom.init("cpu", threads=int(sys.argv[1]))
pool = runtime.pinned_threads()
print(json.dumps([sorted(os.sched_getaffinity(t)) for t in pool]))
"""


def test_pool_threads_are_pinned_to_cores_of_their_own():
    # With a thread for each usable core, the team step's members must not
    # share a core (runtime.pin_pool_threads); TICEBOOM_PIN=0, or fewer
    # threads than cores, leaves the scheduler free.
    import json
    import os
    import subprocess
    import sys
    cores = os.sched_getaffinity(0)
    if len(cores) < 2:
        pytest.skip("needs two usable cores")

    def pinned(mode, threads):
        out = subprocess.run([sys.executable, "-c", _PIN_SCRIPT, str(threads)], check=True, timeout=300,
                             capture_output=True, text=True, env=dict(os.environ, TICEBOOM_PIN=mode))
        return json.loads(out.stdout.strip().splitlines()[-1])

    got = pinned("1", len(cores))
    assert len(got) == len(cores) and all(len(c) == 1 for c in got)
    assert {c[0] for c in got} == cores                      # one core each, every core once
    assert pinned("0", len(cores)) == []
    assert pinned("1", len(cores) - 1) == []


@pytest.mark.xdist_group("short_flumes")
def test_contacts_after_a_rebuild_on_the_last_step_are_those_of_the_current_lists():
    # The host's record of each pair (force, overlap, arm) goes with its pair
    # through a list rebuild: read after an advance whose last step rebuilt the
    # lists, contacts() gives the pairs and forces of a run with a wider skin
    # (other lists and rebuilds: the same trajectory to rounding, as the rim
    # searches start from other warm starts).
    def run(skin):
        d = short_flume("rough")
        d["water"]["drag_point"] = "underside"
        d["numerics"]["skin"] = skin
        sb, _ = build_flume(case_from_dict(d))
        sim = sb.build()
        try:
            sim.set_water(cd=0.05, vw=0.4)
            sim.advance(1499, loads=False)
            before = sim.rebuild_count
            sim.advance(1, loads=False)
            c = sim.contacts()
            order = np.lexsort((c["pair_j"], c["pair_i"]))
            return sim.rebuild_count > before, {k: c[k][order] for k in ("pair_i", "pair_j", "pair_force", "pair_point")}
        finally:
            sim.release()
    rebuilt, narrow = run(0.008)
    _, wide = run(0.016)
    assert rebuilt and len(narrow["pair_i"]) > 10
    assert np.array_equal(narrow["pair_i"], wide["pair_i"]) and np.array_equal(narrow["pair_j"], wide["pair_j"])
    assert np.allclose(narrow["pair_force"], wide["pair_force"], rtol=0, atol=1e-9)      # N
    assert np.allclose(narrow["pair_point"], wide["pair_point"], rtol=0, atol=1e-9)      # m
