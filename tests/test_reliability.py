"""Reliability: validated scene files, crash-safe output, exact
restart, determinism across runs and thread counts, the instability guard,
and clear errors about the output folder."""
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ticeboom import InstabilityError, SceneError
from ticeboom.cli import main as cli_main
from ticeboom.errors import OutputError, OutputExistsError
from ticeboom.flume.flume import build_flume
from ticeboom.flume.run import run_case, run_scene_file
from ticeboom.flume.scenefile import TABLES, _types, case_from_dict

from physics_helpers import counting_clock, tiny_flume_toml

# A 4 m flume, 0.6 m wide, two logs: a few dozen floes, about 6,000 steps.
TINY = tiny_flume_toml()


def scene(tmp_path, text=TINY, name="tiny.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def final(run_dir: Path):
    """(last snapshot x, v, q, series) of a run."""
    with h5py.File(run_dir / "run.h5", "r") as f:
        g = f["snapshots"][sorted(f["snapshots"])[-1]]
        return ({k: g[k][()] for k in ("x", "v", "q", "active")},
                {k: f["series"][k][()] for k in f["series"]}, sorted(f["snapshots"]))


def assert_same_run(a: Path, b: Path):
    sa, ta, na = final(a)
    sb, tb, nb = final(b)
    assert na == nb
    for k in sa:
        assert np.array_equal(sa[k], sb[k]), k
    for k in ta:
        assert np.array_equal(ta[k], tb[k], equal_nan=True), k
    ja, jb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for k in ja:
        if k not in ("wall_time_s", "wall_time_by_stage_s", "max_neighbours", "provenance"):   # slots: no physics
            assert ja[k] == jb[k] or (ja[k] != ja[k] and jb[k] != jb[k]), k


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted tiny run (one thread, in this process)."""
    d = tmp_path_factory.mktemp("ref")
    p = scene(d)
    summary = run_scene_file(p, d / "run", progress=False, render_final=False)
    return p, d / "run", summary


# ------------------------------------------------------------------ scene files
BAD = [  # (replace, by, the field named in the message)
    ("[channel]", "[chanel]", "chanel"),                                   # unknown table
    ("length = 4.0", "lenght = 4.0", "channel.lenght"),                    # unknown key
    ("width = 0.6", 'width = "wide"', "channel.width"),                     # wrong type
    ("width = 0.6", "width = -0.6", "channel.width"),                       # negative size
    ("width = 0.6", 'width = 0.6\nwalls = "rough"\ncylinder_spacing = 1e-110',
     "channel.cylinder_spacing"),                                          # overlapping cylinders
    ("[channel]", '[channel]\nwalls = "bumpy"', "channel.walls"),           # not a choice
    ("cd2 = 0.05", "cd2 = -0.05", "water.cd2"),
    ("max_floes = 120", "max_floes = 12.5", "ice.max_floes"),              # float for an integer
    ('start = "prefill"', 'start = "pour"', "feed.start"),
    ("rest_hold = 0.5", "rest_hold = 0.5\nfail_fraction = 2.0", "run.fail_fraction"),
    ("seed = 3", "seed = -3", "seed"),
    ("boom_x = 3.3", "boom_x = 40.0", "channel.barrier_upstream"),          # boom outside the channel
    ("cover_upstream = 2.6", "cover_upstream = 0.2", "channel.cover_upstream"),   # impossible geometry
    ("skin = 0.008", "skin = 0.008\ndt = 0.05", "numerics.dt"),            # dt above the stability limit
    ("skin = 0.008", "skin = 0.008\ndt = nan", "numerics.dt"),
    ("[ice]", "[ice]\nthickness = 0.2", "ice.thickness"),                  # thicker than wide
    ("sag = 0.2", "sag = 0.2\ndensity = 1200.0", "boom.density"),           # logs that sink
    ("[boom]", "[friction]\nice_flat = -0.3\n[boom]", "friction.ice_flat"),
    ("skin = 0.008", 'skin = 0.008\ncheck_dt = "yes"', "numerics.check_dt"),
    ("probes = 50", "probes = 50\nseries_interval = 2.0", "output.snapshot_interval"),
    ("segments = 2", "segments = 0", "boom.segments"),
    ('name = "tiny"', "name = 5", "name"),
    ('name = "tiny"', "", "name"),                                          # missing key
    ("[water]\ncd1 = 0.03\nvw1 = 0.14\ncd2 = 0.05\nvw2 = 0.15\n", "", "water"),   # missing section
    ("sag = 0.2", "sag = 0.2\nsegment_length = 0.02", "boom.segment_diameter"),
    ("average = 0.5", "average = 5.0", "run.average"),
    ("[numerics]", "[numerics]\nmax_neighbours = 1000", "numerics.max_neighbours"),
    ("[numerics]", "[numerics]\nmax_static_neighbours = 0", "numerics.max_static_neighbours"),
    ("width = 0.6", "width = 0.6\ndepth = 0.01", "ice.thickness"),          # ice thicker than the water
    ("[channel]", "channel = [", "scene"),                                  # not TOML
    ("skin = 0.008", 'skin = 0.008\nrotation = "rk4"', "numerics.rotation"),
    ("skin = 0.008", "skin = 0.008\nreuse_distance = -1e-5", "numerics.reuse_distance"),
]


@pytest.mark.parametrize("old, new, field", BAD, ids=[b[2] + f"-{i}" for i, b in enumerate(BAD)])
def test_bad_scene_file_gives_its_message_and_exit_status_2(tmp_path, capsys, old, new, field):
    assert old in TINY
    p = scene(tmp_path, TINY.replace(old, new, 1))
    rc = cli_main(["run", str(p), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert f"{field} = " in err and str(p) in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()                   # the run did not start


def test_bad_scene_file_from_the_shell(tmp_path):
    p = scene(tmp_path, TINY.replace("width = 0.6", "width = -0.6"))
    out = subprocess.run([sys.executable, "-m", "ticeboom.cli", "run", str(p), "--quiet"],
                         capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 2
    assert "channel.width = -0.6: > 0" in out.stderr and "Traceback" not in out.stderr


KEYS = [(t, k, typ) for t, cls in TABLES.items() for k, typ in _types(cls).items()]
VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                   st.text(max_size=8), st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=4),
                                                                                           st.integers(), max_size=2))


@st.composite
def scene_dicts(draw):
    d = {}
    for _ in range(draw(st.integers(0, 6))):
        t, k, typ = draw(st.sampled_from(KEYS))
        good = {float: st.floats(-1e3, 1e3), int: st.integers(-10, 10**5), str: st.text(max_size=8),
                bool: st.booleans(), tuple: st.lists(st.one_of(st.floats(0, 1), st.lists(st.floats(0, 1), max_size=3)),
                                                     max_size=3)}[typ]
        d.setdefault(t, {})[k] = draw(st.one_of(good, VALUES))
    if draw(st.booleans()):
        d[draw(st.sampled_from(["name", "seed", "description", "bogus", "channel"]))] = draw(VALUES)
    return d


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene_dicts())
def test_random_scene_dicts_give_a_case_or_a_validation_error(d):
    try:
        case = case_from_dict(d, source="random.toml")
    except SceneError as e:
        assert e.field and "random.toml" in str(e)
        return
    try:
        build_flume(case)              # an accepted case builds, or says why it cannot
    except SceneError:
        pass


# ------------------------------------------------------------------ determinism and restart
@pytest.mark.xdist_group("tiny_reference")   # one worker runs the reference once
def test_same_scene_same_seed_same_results(reference, tmp_path):
    p, ref, _ = reference
    run_scene_file(p, tmp_path / "again", progress=False, render_final=False)
    assert_same_run(ref, tmp_path / "again")


@pytest.mark.xdist_group("tiny_reference")   # one worker runs the reference once
def test_restart_in_the_middle_gives_the_uninterrupted_run(reference, tmp_path, monkeypatch):
    p, ref, ref_summary = reference
    out = tmp_path / "split"
    n_rows = final(ref)[1]["time"].shape[0]
    counting_clock(monkeypatch)             # the wall limit falls after the same row on any machine
    first = run_scene_file(p, out, progress=False, render_final=False, wall_limit=2.0 * n_rows)
    monkeypatch.undo()
    assert first["stop_reason"].startswith("interrupted (wall limit)") and not first["complete"]
    assert (out / "checkpoint.h5").is_file()
    with h5py.File(out / "run.h5", "r") as f:
        assert 1 < f["series"]["time"].shape[0] < n_rows                  # in the middle
        assert f.attrs["complete"] == 0
    done = run_scene_file(p, out, progress=False, render_final=False, resume=True)
    assert done["complete"] and done["steps"] == ref_summary["steps"]
    assert not (out / "checkpoint.h5").exists()              # finished: nothing left to resume
    assert_same_run(ref, out)
    again = run_scene_file(p, out, progress=False, render_final=False, resume=True)
    assert again == done                                      # a finished run is not run again


@pytest.mark.long       # `python -m pytest tests -n 2 -m long`
@pytest.mark.slow
@pytest.mark.xdist_group("tiny_reference")   # one worker runs the reference once
def test_sigkill_leaves_a_readable_file_and_resume_completes_it(reference, tmp_path):
    """Kill `ticeboom run` (all cores) at a random moment after its first
    checkpoint; the file opens and is consistent; --resume (one thread, here)
    completes it with the uninterrupted run's results."""
    p, ref, _ = reference
    rng = np.random.default_rng()
    hi = 1.0                 # the tiny run lasts about 1.8 s after its first checkpoint
    for attempt in range(4):
        out = tmp_path / f"killed{attempt}"
        delay = float(rng.uniform(0.0, hi))
        proc = subprocess.Popen([sys.executable, "-m", "ticeboom.cli", "run", str(p), "--out", str(out),
                                 "--quiet", "--no-render"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        t0 = time.time()
        while not (out / "checkpoint.h5").exists() and proc.poll() is None and time.time() - t0 < 120:
            time.sleep(0.02)
        time.sleep(delay)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        else:                                            # it finished before the kill: cleanly
            assert proc.returncode == 0, proc.stderr.read().decode()[-2000:]
        proc.wait()
        if not (out / "summary.json").exists():
            break
        # the run had finished before the kill (or while the process exited):
        # its outputs are whole; try again, sooner
        with h5py.File(out / "run.h5", "r") as f, h5py.File(ref / "run.h5", "r") as g:
            assert f.attrs["complete"] == 1
            assert np.array_equal(f["series"]["time"][()], g["series"]["time"][()])
        hi *= 0.5
    else:
        pytest.fail("every kill came after the run had finished")
    with h5py.File(out / "run.h5", "r") as f:                 # readable, consistent, marked incomplete
        n = {k: f["series"][k].shape[0] for k in f["series"]}
        # equal lengths; once (of many suite runs, on a loaded machine) a kill left
        # the series empty although the checkpoint's rows had been written:
        # resume then rebuilds the series from the checkpoint (run._resume)
        assert len(set(n.values())) == 1
        t = f["series"]["time"][()]
        assert np.all(np.diff(t) > 0) and np.all(np.isfinite(t))
        # marked incomplete, unless the kill came in the last milliseconds,
        # after run.h5 was closed as complete and before summary.json was
        # written (seen once on a fast, idle machine): then the file holds the
        # whole run, and the resume below must still give the same outputs
        if f.attrs["complete"] != 0:
            with h5py.File(ref / "run.h5", "r") as g:
                assert np.array_equal(t, g["series"]["time"][()]), f"delay {delay:.2f} s"
        for k in f["snapshots"]:
            assert f["snapshots"][k]["x"].shape[1] == 3
    assert not (out / "summary.json").exists()                # nothing half-written looks complete
    done = run_scene_file(p, out, progress=False, render_final=False, resume=True)
    assert done["complete"], f"delay {delay:.2f} s"
    assert_same_run(ref, out)


@pytest.mark.xdist_group("tiny_reference")
def test_a_kill_between_the_closed_file_and_the_summary_resumes_to_the_same_run(reference, tmp_path, monkeypatch):
    """The last window of a run: run.h5 is closed as complete, summary.json
    not yet written, the checkpoint still there. A resume then gives the
    uninterrupted run's outputs."""
    p, ref, _ = reference
    out = tmp_path / "late"
    real = os.replace

    def killed(a, b):
        if Path(b).name == "summary.json":
            raise SystemExit("killed")
        return real(a, b)
    monkeypatch.setattr("ticeboom.flume.run.os.replace", killed)
    with pytest.raises(SystemExit):
        run_scene_file(p, out, progress=False, render_final=False)
    monkeypatch.undo()
    with h5py.File(out / "run.h5", "r") as f:
        assert f.attrs["complete"] == 1
    assert (out / "checkpoint.h5").is_file() and not (out / "summary.json").exists()
    done = run_scene_file(p, out, progress=False, render_final=False, resume=True)
    assert done["complete"]
    assert_same_run(ref, out)


@pytest.mark.long       # `python -m pytest tests -n 2 -m long`
@pytest.mark.slow
@pytest.mark.xdist_group("tiny_reference")   # one worker runs the reference once
def test_ctrl_c_stops_cleanly_with_a_checkpoint_and_resume_completes(reference, tmp_path):
    p, ref, _ = reference
    out = tmp_path / "ctrl_c"
    proc = subprocess.Popen([sys.executable, "-m", "ticeboom.cli", "run", str(p), "--out", str(out), "--quiet",
                             "--no-render", "--threads", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    t0 = time.time()
    while not (out / "checkpoint.h5").exists() and proc.poll() is None and time.time() - t0 < 120:
        time.sleep(0.02)
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["stop_reason"].startswith("interrupted (SIGINT)") and not s["complete"]
    assert (out / "checkpoint.h5").is_file() and "Traceback" not in stderr
    run_scene_file(p, out, progress=False, render_final=False, resume=True)
    assert_same_run(ref, out)


@pytest.mark.long       # `python -m pytest tests -n 2 -m long`
@pytest.mark.xdist_group("tiny_reference")
def test_resume_may_raise_max_neighbours_and_gives_the_same_run(reference, tmp_path, monkeypatch):
    """A run stopped by ContactOverflowError resumes with more pair slots:
    the lists are padded, and the run is the uninterrupted one, bit for bit.
    Asked for fewer slots than the checkpoint's, a resume keeps the
    checkpoint's (with_saved_slots), so the case compares equal."""
    p, ref, _ = reference
    out = tmp_path / "grow"
    # stopped after 20 rows, whatever the machine's speed (a counting clock): a
    # wall-clock stop would leave floes in contact on a fast machine and not on a
    # slow one, so a fault in restoring the reverse lists would show only on some
    counting_clock(monkeypatch)
    first = run_scene_file(p, out, progress=False, render_final=False, wall_limit=19.5)
    monkeypatch.undo()
    assert first["stop_reason"].startswith("interrupted (wall limit)") and first["steps"] >= 1000   # 1800 when written
    from ticeboom.flume.checkpoint import with_saved_slots
    from ticeboom.flume.scenefile import load_case
    assert with_saved_slots(load_case(p, {"numerics.max_neighbours": 24}), out).numerics.max_neighbours == 32
    run_scene_file(p, out, {"numerics.max_neighbours": 40}, progress=False, render_final=False, resume=True)
    assert_same_run(ref, out)


@pytest.mark.xdist_group("tiny_reference")
def test_resume_may_raise_the_stopping_rules_and_gives_the_same_run(reference, tmp_path, monkeypatch):
    """The energy guard's threshold and the length of Phase 2 only decide
    when a run stops, so a resume may raise them (a run stopped by a slow
    drift of the balance error, or a jam still creeping, continues);
    lowering them is refused. The run is the one that the raised values
    give from the start."""
    p, _, _ = reference
    longer = {"run.phase2_max": 4.0}
    ref = tmp_path / "ref"
    run_scene_file(p, ref, longer, progress=False, render_final=False)
    out = tmp_path / "tol"
    counting_clock(monkeypatch)
    first = run_scene_file(p, out, progress=False, render_final=False, wall_limit=19.5)
    monkeypatch.undo()
    assert first["stop_reason"].startswith("interrupted (wall limit)")
    for key, value in (("numerics.energy_tolerance", 0.01), ("run.phase2_max", 2.0)):
        with pytest.raises(SceneError, match=rf"changed since it was written: {key.replace('.', '[.]')}"):
            run_scene_file(p, out, {key: value}, progress=False, render_final=False, resume=True)
    s = run_scene_file(p, out, {"numerics.energy_tolerance": 0.2, **longer}, progress=False, render_final=False,
                       resume=True)
    assert s["sim_time_s"] > first["sim_time_s"]
    assert_same_run(ref, out)


@pytest.mark.xdist_group("tiny_reference")
def test_too_few_pair_slots_grow_and_give_the_same_run(reference, tmp_path, caplog):
    """Two slots are too few from the first list build: the run starts again
    with more and is the reference's (32 slots), bit for bit; the summary
    names the slots it ended with."""
    p, ref, ref_summary = reference
    s = run_scene_file(p, tmp_path / "few", {"numerics.max_neighbours": 2}, progress=False, render_final=False)
    err = caplog.text                                      # logged as warnings (ticeboom.flume.run)
    assert "a body has 3 neighbours within reach but numerics.max_neighbours = 2" in err
    assert "continuing from the last checkpoint with numerics.max_neighbours = 11" in err
    assert s["max_neighbours"] == 11 and ref_summary["max_neighbours"] == 32
    assert_same_run(ref, tmp_path / "few")


@pytest.mark.long       # `python -m pytest tests -n 2 -m long`
@pytest.mark.xdist_group("tiny_reference")
def test_slots_outgrown_mid_run_continue_from_the_checkpoint(reference, tmp_path, caplog, monkeypatch):
    """A run that outgrows its slots after checkpoints were written continues
    from the last one with more slots: the same run as the reference. (The
    overflow is raised where the engine raises it, after a list build; the
    tiny flume never needs more than 3 slots by itself.)"""
    from ticeboom.engine.solver import Simulation
    from ticeboom.errors import ContactOverflowError
    p, ref, _ = reference
    build = Simulation._rebuild

    grown_builds = []                            # steps of the list builds with 17 slots

    def rebuild(self):
        build(self)
        if self.max_pairs == 17:
            grown_builds.append(self.step_count)
        if self.max_pairs == 3 and self.step_count >= 2500:
            raise ContactOverflowError("a body has 9 neighbours within reach but numerics.max_neighbours = 3",
                                       field="numerics.max_neighbours", needed=9)
    monkeypatch.setattr(Simulation, "_rebuild", rebuild)
    # one launch a step, so that every rebuild is the host's (fused steps
    # rebuild inside the launch, and the host only where the lists overflowed)
    monkeypatch.setenv("TICEBOOM_FUSED_STEPS", "0")
    s = run_scene_file(p, tmp_path / "mid", {"numerics.max_neighbours": 3}, progress=False, render_final=False)
    assert "continuing from the last checkpoint with numerics.max_neighbours = 17" in caplog.text
    assert s["max_neighbours"] == 17
    # continued from a checkpoint (the build at step 0 comes before the restore), not started again
    assert grown_builds and all(k == 0 or k >= 1000 for k in grown_builds) and max(grown_builds) >= 1000
    assert_same_run(ref, tmp_path / "mid")


def test_a_resume_keeps_the_slots_the_run_grew_to(tmp_path):
    """A run that grew its pair slots (48) and stopped at its wall limit
    resumes from the same command (the scene's 32 slots) with 48; more
    slots than the checkpoint's are kept; no checkpoint changes nothing."""
    from ticeboom.flume.checkpoint import with_saved_slots
    from ticeboom.flume.scenefile import Case, case_to_dict
    case = Case()
    assert with_saved_slots(case, tmp_path) == case                       # no checkpoint
    saved = case_to_dict(case)
    saved["numerics"]["max_neighbours"] = 48
    with h5py.File(tmp_path / "checkpoint.h5", "w") as f:
        f.attrs["case_json"] = json.dumps(saved)
    assert with_saved_slots(case, tmp_path).numerics.max_neighbours == 48
    more = replace(case, numerics=replace(case.numerics, max_neighbours=64))
    assert with_saved_slots(more, tmp_path).numerics.max_neighbours == 64


def test_grown_slots():
    from ticeboom.flume.checkpoint import grown_slots
    assert grown_slots(32, 33) == 48          # 1.5 x
    assert grown_slots(4, 17) == 25           # what was needed, and some
    assert grown_slots(200, 201) == 256       # the scene file's bound


@pytest.mark.xdist_group("tiny_reference")   # one worker runs the reference once
def test_checkpoint_of_another_scene_is_refused(reference, tmp_path, monkeypatch):
    p, _, _ = reference
    out = tmp_path / "other"
    counting_clock(monkeypatch)
    run_scene_file(p, out, progress=False, render_final=False, wall_limit=19.5)
    monkeypatch.undo()
    with pytest.raises(SceneError, match=r"changed since it was written: water\.vw2"):
        run_scene_file(p, out, {"water.vw2": 0.2}, progress=False, render_final=False, resume=True)


# ------------------------------------------------------------------ guard and output errors
@pytest.mark.xdist_group("tiny_reference")   # the tiny layout's kernels are compiled there
def test_instability_guard_stops_before_nan_reaches_the_output(tmp_path, capsys):
    text = TINY.replace("skin = 0.008", "skin = 0.008\ndt = 0.05\ncheck_dt = false") \
               .replace("checkpoint_interval = 1.0", "checkpoint_interval = 0.5\nseries_interval = 0.1")
    p = scene(tmp_path, text)
    rc = cli_main(["run", str(p), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 3
    assert "unstable" in err and "step " in err and "likely cause" in err and "time step" in err
    with h5py.File(tmp_path / "out" / "run.h5", "r") as f:
        assert f.attrs["complete"] == 0
        assert json.loads(f.attrs["summary_json"])["stop_reason"].startswith("unstable")
        assert f["series"]["time"].shape[0] > 0
        for k in ("time", "boom_force", "wall_force", "drag_force", "mean_speed", "energy_balance_error"):
            assert np.all(np.isfinite(f["series"][k][()])), k
        for k in f["snapshots"]:
            assert np.all(np.isfinite(f["snapshots"][k]["x"][()]))


@pytest.mark.xdist_group("tiny_reference")
def test_guard_stops_the_engine_at_the_step_it_blows_up():
    """The in-kernel guard (speed or NaN) with dt far above the limit, on the
    tiny flume's layout (its compiled kernels are reused)."""
    import tomllib
    case = case_from_dict(tomllib.loads(TINY.replace("skin = 0.008", "skin = 0.008\ndt = 0.08\ncheck_dt = false")))
    sb, _ = build_flume(case)
    sim = sb.build()
    sim.set_water(cd=0.05, vw=0.5)
    try:
        with pytest.raises(InstabilityError, match="dt too large|time step too large"):
            sim.advance(2000)
    finally:
        sim.release()


@pytest.mark.xdist_group("tiny_reference")   # one worker runs the reference once
def test_existing_output_folder_is_refused(reference, tmp_path, capsys):
    p, ref, _ = reference
    rc = cli_main(["run", str(p), "--out", str(ref), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "already holds a run" in err and "--overwrite" in err and "--resume" in err
    with pytest.raises(OutputExistsError):
        run_scene_file(p, ref, progress=False)


@pytest.mark.xdist_group("tiny_reference")   # one worker runs the reference once
def test_unwritable_output_folder_is_a_clear_error(reference, tmp_path, capsys):
    p, _, _ = reference
    (tmp_path / "a_file").write_text("x")
    rc = cli_main(["run", str(p), "--out", str(tmp_path / "a_file" / "run"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "not writable" in err and "Traceback" not in err


@pytest.mark.xdist_group("tiny_reference")   # one worker runs the reference once
def test_disk_full_names_the_file_and_keeps_the_checkpoint(reference, tmp_path, monkeypatch):
    """The disk fills up after the first checkpoint: the error says so, the
    checkpoint is intact and --resume completes the run."""
    import ticeboom.io.output as output
    p, ref, _ = reference
    out = tmp_path / "full"
    real = output.h5py.File
    state = {"writes": 0}

    def file(path, mode="r", *a, **k):
        if mode == "a" and (out / "checkpoint.h5").exists():
            state["writes"] += 1
            if state["writes"] > 2:
                raise OSError(28, "No space left on device")
        return real(path, mode, *a, **k)
    monkeypatch.setattr(output.h5py, "File", file)
    with pytest.raises(OutputError, match="No space left.*--resume"):
        run_scene_file(p, out, progress=False, render_final=False)
    monkeypatch.setattr(output.h5py, "File", real)
    assert not (out / "summary.json").exists()
    run_scene_file(p, out, progress=False, render_final=False, resume=True)
    assert_same_run(ref, out)


@pytest.mark.xdist_group("tiny_reference")   # one worker runs the reference once
def test_resume_and_overwrite_together_is_an_error(reference, tmp_path):
    p, _, _ = reference
    with pytest.raises(SceneError, match="--resume/--overwrite"):
        run_case(case_from_dict({"name": "x", "channel": {}, "water": {}}), tmp_path, resume=True, overwrite=True)


# ------------------------------------------------------------------ a reader of a run still going
HOLD = ("import sys, time, h5py\n"
        "f = h5py.File(sys.argv[1], 'r', **({'locking': False} if sys.argv[3] == 'open_run' else {}))\n"
        "print('open', flush=True)\n"
        "time.sleep(float(sys.argv[2]))\n")


def _hold(path, seconds, how):
    """Another process that holds run.h5 open for reading for `seconds`."""
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(path), str(seconds), how], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "open"
    return p


def _writer(path):
    from ticeboom.io.output import RunWriter
    return RunWriter(path, {"name": "locked"}, "", dict(R1=np.zeros(2)), dict(width=1.0), flush_s=0.0)


def test_a_reader_holding_the_lock_delays_the_rows_but_loses_none(tmp_path):
    """h5py.File(path, "r") in another process locks run.h5: the writer keeps
    its rows and writes them all when the file is free; the run is not stopped."""
    from ticeboom.io.output import read_series
    path = tmp_path / "run.h5"
    w = _writer(path)
    holder = _hold(path, 1.5, "locked")
    for k in range(20):                          # each row tries to flush (flush_s = 0) and waits for none
        t0 = time.perf_counter()
        w.add_row(dict(time=0.1 * k, phase=1, boom_force=float(k)))
        assert time.perf_counter() - t0 < 0.5
    assert w.rows == 0 and len(w.pending) == 20   # nothing written yet, nothing lost
    holder.wait()
    w.add_row(dict(time=2.0, phase=1, boom_force=20.0))
    w.close({"stop_reason": "test"})
    s = read_series(path)
    assert np.array_equal(s["boom_force"], np.arange(21.0)) and w.rows == 21


def test_a_reader_without_the_lock_does_not_block_the_writer(tmp_path):
    """ticeboom's readers (output.open_run: locking=False) never block a run."""
    path = tmp_path / "run.h5"
    w = _writer(path)
    holder = _hold(path, 1.5, "open_run")
    w.add_row(dict(time=0.0, phase=1))
    assert w.rows == 1 and not w.pending        # written at once, while the other process has it open
    holder.wait()
    w.close()


def test_a_snapshot_waits_for_the_lock_then_names_the_file(tmp_path, monkeypatch):
    """A snapshot cannot wait in memory for ever: after LOCK_WAIT_S it stops
    with an error that names the file and the way out."""
    from ticeboom.io import output
    path = tmp_path / "run.h5"
    w = _writer(path)
    monkeypatch.setattr(output, "LOCK_WAIT_S", 0.3)
    holder = _hold(path, 3.0, "locked")
    try:
        state = dict(x=np.zeros((2, 3)), q=np.zeros((2, 4)), v=np.zeros((2, 3)), active=np.ones(2))
        t0 = time.perf_counter()
        with pytest.raises(OutputError, match=r"another program holds it open with HDF5's file lock.*locking=False"):
            w.add_snapshot(0.0, 1, "periodic", state)
        assert 0.3 <= time.perf_counter() - t0 < 2.5
        holder.wait()
        w.add_snapshot(0.0, 1, "periodic", state)    # free again: written
    finally:
        holder.kill()
    with output.open_run(path) as f:
        assert list(f["snapshots"]) == ["00000"]
