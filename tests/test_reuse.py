"""The resting-pair shortcut (Numerics.reuse_distance): a disk-disk
pair keeps its closest points, carried with both bodies, while the pose of
one body relative to the other has moved its core by less than
reuse_distance since they were computed."""
import numpy as np
import pytest

import ticeboom as tb
from physics_helpers import R1, R2, builder

REUSE = 1e-5


def _drifting(reuse):
    # 16 floes 1 cm apart drifting at 0.3 m/s plus random velocities, colliding
    rng = np.random.default_rng(3)
    sb = builder(dt=1e-3, reuse_distance=reuse)
    g = np.linspace(0, 0.45, 4)
    x = np.array([[a, b, 0.0] for a in g for b in g])
    v = rng.normal(scale=0.2, size=(len(x), 3)) * [1, 1, 0.02] + [0.3, 0.0, 0.0]
    sb.add_floes(x, R1, R2, v=v)
    return sb.build()


def test_shortcut_changes_nothing_while_every_pair_moves():
    # every pair's relative pose changes by more than reuse_distance each step:
    # every pair is evaluated afresh, so the run is bit for bit the run without the shortcut
    runs = []
    for reuse in (0.0, REUSE):
        sim = _drifting(reuse)
        touched = 0
        for _ in range(30):
            sim.advance(10, loads=False)
            touched += sim.contact_count()
        st = sim.state()
        runs.append((st["x"].tobytes(), st["q"].tobytes(), st["v"].tobytes()))
        if reuse:
            assert sim.reuse_counts()[1] == 0 < sim.reuse_counts()[0]     # nothing reused
            assert touched > 20                                     # the floes did collide
        sim.release()
    assert runs[0] == runs[1]


def test_pairs_carried_together_keep_their_geometry():
    # a tilted raft of floes touching rim to rim by 1 nm (forces of about
    # 2e-6 N), drifting together at 0.3 m/s: each core moves 300 um a step,
    # their relative poses hardly change, so the closest points are reused
    from scipy.spatial.transform import Rotation
    d = 2 * (R1 + R2) - 1e-9
    rot = Rotation.from_rotvec(0.3 * np.array([1.0, 1.0, 0.0]) / np.sqrt(2))
    x = rot.apply(np.array([[a * d, b * d, 0.0] for a in range(4) for b in range(4)]))
    q = np.tile(np.roll(rot.as_quat(), 1), (len(x), 1))          # scalar first
    sims = []
    for reuse in (0.0, REUSE):
        sb = builder(dt=1e-3, reuse_distance=reuse)
        sb.add_floes(x, R1, R2, q=q, v=np.tile([0.3, 0.1, 0.0], (len(x), 1)))
        sim = sb.build()
        sim.advance(1, loads=False)
        assert sim.contact_count() == 24                           # they touch (then drift apart)
        sim.advance(200, loads=False)
        sims.append(sim)
    fresh, reused = sims[1].reuse_counts()
    assert reused > 0.95 * (fresh + reused)
    assert np.abs(sims[0].state()["x"] - sims[1].state()["x"]).max() < 1e-12
    for sim in sims:
        sim.release()


def _row_against_a_wall(reuse, **numerics):
    # eight floes in a row on a bed, pushed against the wall x = 0 by a tilted
    # gravity (frictionless bed and wall): rim-to-rim contacts in compression, at rest after settling
    sb = builder(dt=1e-3, eta=20.0, gravity=(-0.4, 0.0, -9.81), mu_wall=0.0, reuse_distance=reuse, **numerics)
    sb.add_plane((0, 0, 0), (0, 0, 1), "wall", name="bed")
    sb.add_plane((0, 0, 0), (1, 0, 0), "wall", name="end")
    d = 2 * (R1 + R2)
    sb.add_floes([[0.5 * d + k * (d + 2e-3), 0.0, R2] for k in range(8)], R1, R2)
    return sb.build()


def test_resting_row_with_the_shortcut_matches_within_its_bound():
    out = {}
    for reuse in (0.0, REUSE):
        sim = _row_against_a_wall(reuse)
        sim.advance(3000, loads=False)                 # slide into contact and settle
        c0 = np.array(sim.reuse_counts())
        loads = sim.advance(1000)
        c = sim.contacts()
        out[reuse] = dict(end=-loads[-100:, 1, 0].mean(), weight_x=0.4 * sim.scene.mass.sum(), x=sim.state()["x"], pairs=len(c["pair_i"]),
                          fn=np.sort(np.linalg.norm(c["pair_force"], axis=1)),
                          counts=np.array(sim.reuse_counts()) - c0, balance=sim.energy().balance_error)
        sim.release()
    off, on = out[0.0], out[REUSE]
    assert off["end"] == pytest.approx(off["weight_x"], rel=5e-3)   # the wall carries the row
    assert on["pairs"] == off["pairs"] == 7                       # seven rim contacts
    assert on["counts"][1] > 0.9 * on["counts"].sum()             # at rest: nearly every evaluation reused
    # the shortcut over-estimates a gap by at most about reuse^2 / R1 = 1.5e-9 m;
    # here (measured) 2e-16 m in positions, 1e-12 relative in the contact forces
    assert np.abs(on["x"] - off["x"]).max() < 1e-9
    assert on["end"] == pytest.approx(off["end"], rel=1e-9)
    assert on["fn"] == pytest.approx(off["fn"], rel=1e-8)
    assert on["balance"] < 0.02


def test_checkpoint_without_shortcut_fields_restores_with_it_reset():
    sim = _row_against_a_wall(REUSE)
    sim.advance(500, loads=False)
    arrays, host = sim.full_state()
    old = {k: v for k, v in arrays.items() if k not in sim._REUSE_FIELDS}
    x_before = sim.state()["x"]
    sim.restore(old, host)
    assert (sim.pair_epa.to_numpy() == -1).all()                  # nothing reused at the next step
    assert np.array_equal(sim.state()["x"], x_before)
    sim.advance(10, loads=False)
    sim.release()


@pytest.mark.parametrize("value", [-1e-6, 1e-3, float("nan")])
def test_bad_reuse_distance_is_refused_naming_the_field(value):
    sb = builder(dt=1e-3, reuse_distance=value)            # skin 4 mm: at most 0.4 mm
    sb.add_floes([[0, 0, 0]], R1, R2)
    with pytest.raises(tb.SceneError, match="numerics.reuse_distance"):
        sb.build()


def test_checkpoint_without_the_key_resumes_only_with_the_shortcut_off(tmp_path):
    # a checkpoint written before numerics.reuse_distance existed ran without the
    # shortcut: resuming it under the new default (10 um) would change the run
    from ticeboom.flume.checkpoint import read_checkpoint, write_checkpoint
    from ticeboom.flume.scenefile import Case, case_to_dict
    old = case_to_dict(Case())
    del old["numerics"]["reuse_distance"]
    write_checkpoint(tmp_path / "c.h5", {"a": np.zeros(3)}, {}, old, 10, 0.01)
    with pytest.raises(tb.SceneError, match="numerics.reuse_distance"):
        read_checkpoint(tmp_path / "c.h5", case_to_dict(Case()))
    now = case_to_dict(Case())
    now["numerics"]["reuse_distance"] = 0.0                 # --set numerics.reuse_distance=0
    arrays, host, step, t = read_checkpoint(tmp_path / "c.h5", now)
    assert step == 10 and set(arrays) == {"a"}


def test_restore_into_more_pair_slots_continues_the_run_bit_for_bit():
    # numerics.max_neighbours raised on resume (ContactOverflowError's advice):
    # the pair-slot fields are padded and the reverse references, which encode
    # (owner, slot) with the slot count, are re-encoded. Stopped between two
    # rebuilds, with the rim contacts in compression, the run goes on as if uninterrupted
    ref = _row_against_a_wall(REUSE, max_neighbours=8)
    ref.advance(1500, loads=False)
    arrays, host = ref.full_state()
    assert ref.contact_count() >= 7 and (arrays["rev_count"] > 0).any()
    ref.advance(1, loads=False)
    assert ref.rebuild_count == host["rebuild_count"]          # the next step reads the restored lists
    ref.advance(199, loads=False)
    grown = _row_against_a_wall(REUSE, max_neighbours=12)
    grown.restore(arrays, host)
    grown.advance(200, loads=False)
    a, b = ref.state(), grown.state()
    for k in ("x", "v", "q", "w"):
        assert np.array_equal(a[k], b[k]), k
    ref.release()
    grown.release()


def _raft_and_chaser(skin):
    # a 3 x 3 raft drifting at 0.3 m/s as a whole, and a floe 6 cm behind it
    # catching up at 0.2 m/s faster (it hits the raft after about 0.3 s)
    d = 2 * (R1 + R2) + 1e-3
    x = [[0.3 + a * d, b * d, 0.0] for a in range(3) for b in range(3)] + [[0.3 - d - 0.06, d, 0.0]]
    v = [[0.3, 0.05, 0.0]] * 9 + [[0.5, 0.05, 0.0]]
    sb = builder(dt=1e-3, skin=skin)
    sb.add_floes(x, R1, R2, v=v)
    return sb.build()


def test_lists_follow_the_drift_of_the_whole_and_miss_no_contact():
    # List validity is tested on each body's displacement from the common
    # drift (the velocity midrange at the build): lists are rebuilt when
    # bodies move relative to each other, not while all drift together.
    # Lists are supersets of the contacts, so the skin changes no result.
    runs = []
    for skin in (0.012, 0.002):
        sim = _raft_and_chaser(skin)
        hit = 0
        for _ in range(60):
            sim.advance(10, loads=False)
            hit = max(hit, sim.contact_count())
        runs.append((sim.state()["x"].copy(), sim.rebuild_count, hit))
        sim.release()
    assert runs[0][2] >= 1 and runs[1][2] >= 1                    # the chaser hit the raft
    assert np.array_equal(runs[0][0], runs[1][0])                 # the same run with either skin
    assert runs[0][1] < runs[1][1]
    # the raft alone, drifting as a whole for 0.6 s (18 cm, 15 skins' halves):
    sb = builder(dt=1e-3, skin=0.012)
    d = 2 * (R1 + R2) + 1e-3
    sb.add_floes([[a * d, b * d, 0.0] for a in range(3) for b in range(3)], R1, R2,
                 v=np.tile([0.3, 0.05, 0.0], (9, 1)))
    sim = sb.build()
    sim.advance(600, loads=False)
    assert sim.rebuild_count == 1                                 # the first build only
    sim.release()


def _spheres_at_walls(far_planes: int):
    """A raft of spheres drifting as a whole (no gravity) from well beyond
    the skin against one wall, then back against the other, plus
    `far_planes` planes far behind them (more than 31 planes: no per-body
    plane lists, every plane checked every step)."""
    sb = builder(dt=5e-4, skin=0.004)
    sb.add_plane((0, 0, -1.0), (0, 0, 1), "wall", name="bed")
    sb.add_plane((-0.5, 0, 0), (1, 0, 0), "wall", name="left")
    sb.add_plane((0.3, 0, 0), (-1, 0, 0), "wall", name="right")
    for k in range(far_planes):
        sb.add_plane((0, -50.0 - k, 0), (0, 1, 0), "wall", name=f"far{k}")
    r = R1 + R2
    d = 2 * r + 1e-3
    x = [[-0.2, a * d, 0.0] for a in range(3)]
    sb.add_floes(x, 0.0, r, v=np.tile([-1.0, 0.05, 0.0], (3, 1)))
    return sb.build()


def test_planes_beyond_reach_are_skipped_without_changing_a_bit():
    # Stage 1 looks only at the planes listed at the last build
    # (neighbours.planes_within_reach); a body moving a skin from its build
    # position forces a rebuild, even where all drift together (which keeps
    # the pair lists). The same spheres with 29 more far planes (32: no
    # lists) run the same to the bit, both wall impacts included.
    runs = []
    for extra in (0, 29):
        sim = _spheres_at_walls(extra)
        assert sim.plane_lists == (extra == 0)
        if extra == 0:
            assert (sim.body_planes.to_numpy() == 0).all()       # no plane within reach at the start
        loads = sim.advance(2400)
        st = sim.state()
        runs.append((st["x"], st["v"], st["w"], sim.energy().damping, loads[:, :3]))
        sim.release()
    (x0, v0, w0, d0, l0), (x1, v1, w1, d1, l1) = runs
    assert (np.abs(l0[:, 1:3, 0]).max(axis=0) > 1.0).all()     # both walls were hit
    assert v0[:, 0].max() < 0.0 and x0[:, 0].min() > -0.5    # back from the second, inside both
    assert np.array_equal(x0, x1) and np.array_equal(v0, v1) and np.array_equal(w0, w1)
    assert np.array_equal(l0, l1) and d0 == d1 > 0.0


def test_state_of_another_format_is_refused_naming_the_format():
    # restore() takes a state of its own format only (restart.FORMAT_VERSION)
    # and says so; a state without a format, or with another, is not converted
    from ticeboom.engine.restart import FORMAT_VERSION
    sim = _spheres_at_walls(0)
    sim.advance(30, loads=False)
    arrays, host = sim.full_state()
    assert host["format"] == FORMAT_VERSION
    for bad in ({k: v for k, v in host.items() if k != "format"}, {**host, "format": FORMAT_VERSION - 1}):
        with pytest.raises(tb.SceneError, match=rf"checkpoint\.format.*state format {FORMAT_VERSION}"):
            sim.restore(arrays, bad)
    sim.restore(arrays, host)                               # its own format: restored
    sim.release()
