"""Parameter sweeps on Dask: sweep files, a local cluster of two
worker processes, skipping finished runs, retrying a killed worker's run,
results independent of where a run ran, table4 through the same machinery,
and a clear error for a missing GPU backend.

The cluster checks are one test (one cluster, four tiny runs, each a few
seconds): pytest-xdist may send the tests of a module to different
processes, and a second cluster would double the cost."""
import csv
import functools
import json
import math
import os
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import pytest

import ticeboom.tools.sweep
from physics_helpers import tiny_flume_toml
from ticeboom.cli import main
from ticeboom.errors import SceneError
from ticeboom.tools.cluster import cluster_client, execute, prepare_workers, summary_complete
from ticeboom.tools.sweep import collect, load_sweep, run_id_of, run_sweep, write_tables

REPO = Path(__file__).resolve().parents[1]
TEST_KILL_MARKER = ".ticeboom-test-kill-worker"


def _kill_worker_hook():
    """A before_run for the sweep runner (ticeboom.tools.cluster.execute): a file
    named TEST_KILL_MARKER in a run folder makes the next attempt of that
    run, inside a Dask worker only, call os._exit(1) before anything else
    (the file holds how many attempts to kill, default 1, and is counted
    down; "checkpoint": the worker dies once the run has written its first
    checkpoint, so the retry resumes from it). Made inside this function, so
    that it travels to the workers by value."""
    marker = TEST_KILL_MARKER

    def kill(out):
        import os
        import threading
        import time
        from pathlib import Path
        try:
            from distributed import get_worker
            get_worker()
        except (ImportError, ValueError):
            return                                  # not in a Dask worker
        out = Path(out)
        m = out / marker
        if not m.is_file():
            return
        try:
            n = int(m.read_text().strip() or "1")
        except ValueError:
            n = 1 if m.read_text().strip() != "checkpoint" else 0
        text = m.read_text().strip()
        if text == "checkpoint":            # die in the middle of the run, once its first checkpoint is written
            m.unlink()

            def watch():
                while not (out / "checkpoint.h5").exists():
                    time.sleep(0.01)
                os._exit(1)
            threading.Thread(target=watch, daemon=True).start()
            return
        if n <= 1:
            m.unlink()
        else:
            m.write_text(str(n - 1))
        os._exit(1)
    return kill

# the tiny flume with rough walls, ~40 floes; 1.4 s of simulated time at dt = 2 ms
TINY = tiny_flume_toml(**{"seed": 1, "channel.walls": "rough", "run.phase1_max": 0.6, "run.phase2_max": 0.6,
                          "run.rest_hold": 0.3, "run.average": 0.3, "run.settle": 0.2, "numerics.dt": 0.002,
                          "output.checkpoint_interval": 0.5})

SWEEP = """
scene = "tiny.toml"
seeds = [1]
[parameters]
"water.vw2" = [0.12, 0.15]
"""


def _write(d: Path, sweep: str = SWEEP) -> Path:
    (d / "tiny.toml").write_text(TINY)
    (d / "sw.toml").write_text(sweep)
    return d / "sw.toml"


def _same(a: dict, b: dict):
    """Equal summaries, bit for bit, apart from the wall time. (The
    buoyancy-table cache is keyed on exact shape values: a key rounded to
    fewer digits would hand a log the table of a length 3e-17 m off, built
    by another test, and the summaries would differ by 1e-11 to 1e-10
    relative in the energy balance error and the boom heave; running the
    capsule-table test first checks this.)"""
    assert set(a) == set(b)
    for k in a:
        if k in ("wall_time_s", "wall_time_by_stage_s", "provenance"):   # timings; provenance: start, end, command
            continue
        x, y = a[k], b[k]
        if isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), k
        else:
            assert x == y, (k, x, y)


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.long       # 97 s on the 2-core VM: `python -m pytest tests -n 2 -m long`
def test_sweep_on_a_local_cluster(tmp_path, monkeypatch):
    sw = load_sweep(_write(tmp_path))
    out = tmp_path / "out"
    ids = [t.run_id for t in sw.tasks(out)]
    assert ids == ["water.vw2=0.12_seed=1", "water.vw2=0.15_seed=1"]
    killed = out / "water.vw2=0.15_seed=1"          # its first attempt kills its worker mid-run (_kill_worker_hook)
    killed.mkdir(parents=True)
    (killed / TEST_KILL_MARKER).write_text("checkpoint")
    with cluster_client(workers=2, threads=1, quiet=True) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        prepare_workers(client, "cpu", 1)
        kill = _kill_worker_hook()
        rows = run_sweep(sw, out, client=client, retries=2, progress=False, before_run=kill)
        # every combination ran; the killed worker's run was retried and finished
        assert [r["run_id"] for r in rows] == ids
        assert [(r["water.vw2"], r["seed"]) for r in rows] == [(0.12, 1), (0.15, 1)]
        st = {r["run_id"]: r["status"] for r in rows}
        assert st == {ids[0]: "done", ids[1]: "retried 1"}, st
        assert not (killed / TEST_KILL_MARKER).exists()
        tries = (killed / "sweep_attempts.txt").read_text().splitlines()
        assert len(tries) == 2 and "resumed from its checkpoint" in tries[1], tries   # retried from the checkpoint
        for r in rows:
            assert r["stop_reason"] and r["floe_count"] > 20 and r["H1_m"] > 0
            assert r["vw2_m_s"] == r["water.vw2"] and (Path(out) / r["run_id"] / "run.h5").is_file()
        cols = write_tables(rows, out, list(sw.parameters), "tiny", "test")
        assert cols[:5] == ["run_id", "water.vw2", "seed", "status", "attempts"]
        assert "boom_force_N" in cols and "wall_time_s" in cols
        text = (out / "sweep.csv").read_text().splitlines()
        assert len(text) == 3 and "retried 1" in text[2]
        md = (out / "sweep.md").read_text()
        assert "| water.vw2 | seed | boom_force_N |" in md and md.count("| done |") == 1

        # a rerun skips the finished runs (nothing rewritten)
        mtimes = {i: (out / i / "summary.json").stat().st_mtime_ns for i in ids}
        outcome = execute(sw.tasks(out), client, progress=False)
        assert all(o.skipped and o.attempts == 0 for o in outcome.values())
        assert {i: (out / i / "summary.json").stat().st_mtime_ns for i in ids} == mtimes
        assert [r["status"] for r in collect(sw, out)] == ["done", "retried 1"]

        # a run whose worker dies on every attempt is reported as failed, not left out
        out2 = tmp_path / "out2"
        (out2 / ids[0]).mkdir(parents=True)
        (out2 / ids[0] / TEST_KILL_MARKER).write_text("2")
        (out2 / ids[1]).mkdir()
        for f in ("summary.json", "run.h5"):                    # the other run: finished (copied)
            (out2 / ids[1] / f).write_bytes((out / ids[1] / f).read_bytes())
        # the CLI, on an existing scheduler (this one), with the same hook
        monkeypatch.setattr(ticeboom.tools.sweep, "run_sweep", functools.partial(ticeboom.tools.sweep.run_sweep, before_run=kill))
        assert main(["sweep", str(tmp_path / "sw.toml"), "--out", str(out2), "--scheduler", client.scheduler.address,
                     "--retries", "1", "--quiet"]) == 1            # 1: a run did not finish
        with open(out2 / "sweep.csv") as f:
            rows2 = list(csv.DictReader(f))
        assert rows2[0]["status"].startswith("failed: KilledWorker") and rows2[0]["attempts"] == "2", rows2[0]
        assert rows2[1]["status"] == "done" and float(rows2[1]["boom_force_N"]) == rows[1]["boom_force_N"]
        assert "failed: KilledWorker" in (out2 / "sweep.md").read_text()

        # table4 goes through the same machinery: RUNS/<case>/seed<k>/ and its table
        scenes = tmp_path / "scenes"
        scenes.mkdir()
        (scenes / "crrel_rough_q043.toml").write_text(TINY.replace('name = "tiny"', 'name = "crrel_rough_q043"'))
        @contextmanager
        def shared(*a, **k):                       # the cluster above, not a second one
            yield client
        monkeypatch.setattr(ticeboom.tools.sweep, "cluster_client", shared)
        argv = ["table4", "--scenes", str(scenes), "--seeds", "1", "--runs", str(tmp_path / "t4"),
                "--out", str(tmp_path / "t4res"), "--quiet", "--workers", "2"]
        assert main(argv) == 0
    assert summary_complete(tmp_path / "t4" / "crrel_rough_q043" / "seed1") is not None
    t4 = (tmp_path / "t4res" / "table4.csv").read_text()
    assert "ticeboom" in t4 and "paper_simulation" in t4

    # the same numbers as a run on its own (here, in the test process) and as table4's run of the same case
    from ticeboom.flume.run import run_scene_file
    alone = run_scene_file(tmp_path / "tiny.toml", tmp_path / "alone", {"water.vw2": 0.12, "seed": 1},
                           progress=False, render_final=False)
    _same(alone, json.loads((out / "water.vw2=0.12_seed=1" / "summary.json").read_text()))
    t4s = json.loads((tmp_path / "t4" / "crrel_rough_q043" / "seed1" / "summary.json").read_text())
    sweep_s = json.loads((out / "water.vw2=0.15_seed=1" / "summary.json").read_text())   # vw2 = 0.15 as the scene
    _same({**t4s, "scene": "tiny"}, sweep_s)

    # the CLI rebuilds the tables and draws the plot without running anything
    assert main(["sweep", str(tmp_path / "sw.toml"), "--out", str(out), "--collect-only", "--quiet",
                 "--plot", "boom_force_N:water.vw2"]) == 0
    assert (out / "plot_boom_force_N_vs_water.vw2.png").stat().st_size > 1000


@pytest.mark.parametrize("text, field", [
    ('scene = "tiny.toml"\nsweeps = [1]\n', "sweeps"),                                     # unknown top key
    ('seeds = [1]\n', "scene"),                                                            # no base scene
    ('scene = "nope.toml"\n', "scene"),
    ('scene = "tiny.toml"\n[parameters]\n"water.vw9" = [0.1]\n', "parameters.water.vw9"),  # unknown scene key
    ('scene = "tiny.toml"\n[parameters]\n"water.vw2" = []\n', "parameters.water.vw2"),
    ('scene = "tiny.toml"\n[parameters]\n"water.vw2" = {start = 0.1, stop = 0.2}\n', "parameters.water.vw2"),
    ('scene = "tiny.toml"\n[parameters]\n"water.vw2" = {start = 0.1, stop = 0.2, num = 0}\n',
     "parameters.water.vw2.num"),
    ('scene = "tiny.toml"\n[parameters]\n"water.vw2" = {start = 0.2, stop = 0.1, step = 0.05}\n',
     "parameters.water.vw2.step"),
    ('scene = "tiny.toml"\n[parameters]\n"water.vw2" = [0.1, -0.1]\n', "water.vw2"),       # a case out of range
    ('scene = "tiny.toml"\n[parameters]\n"channel.walls" = ["rough", "grassy"]\n', "channel.walls"),
    ('scene = "tiny.toml"\nseeds = [1]\n[parameters]\nseed = [2]\n', "seeds"),
    ('scene = "tiny.toml"\n[set]\n"water.cd9" = 1.0\n', "set.water.cd9"),
    ('scene = "tiny.toml"\n[parameters]\n"boom.sag" = [0.2, 0.05]\n', "boom.sag"),         # the builder refuses it
    ('scene = "tiny.toml"\n[parameters]\n"numerics.threads" = [1, 2]\n', "parameters.numerics.threads"),
])
def test_bad_sweep_files_name_the_key(tmp_path, text, field):
    p = _write(tmp_path, text)
    with pytest.raises(SceneError) as e:
        load_sweep(p)
    assert e.value.field == field, e.value
    if field.startswith(("parameters", "set", "seeds", "sweeps")):
        assert e.value.source == str(p)


def test_ranges_nested_keys_and_run_ids(tmp_path):
    sw = load_sweep(_write(tmp_path, 'scene = "tiny.toml"\nseeds = {start = 1, stop = 3, step = 1}\n'
                                     '[set]\n"run.phase2_max" = 0.5\n'
                                     '[parameters]\n"boom.sag" = {start = 0.2, stop = 0.3, num = 3}\n'
                                     '[parameters.water]\ncd2 = {start = 0.05, stop = 0.07, step = 0.01}\n'))
    assert sw.parameters == {"boom.sag": [0.2, 0.25, 0.3], "water.cd2": [0.05, 0.06, 0.07], "seed": [1, 2, 3]}
    tasks = sw.tasks(tmp_path)
    assert len(tasks) == 27 and tasks[0].overrides == {"run.phase2_max": 0.5, "boom.sag": 0.2,
                                                       "water.cd2": 0.05, "seed": 1}
    assert tasks[-1].run_id == "boom.sag=0.3_water.cd2=0.07_seed=3"
    assert run_id_of({"channel.walls": "smooth / x", "output.probes": 10}) == \
        "channel.walls=smooth---x_output.probes=10"
    assert run_id_of({}) == "base"


def test_set_and_run_folders_made_for_another_case(tmp_path):
    from ticeboom.tools.cluster import CASE_RECORD, check_records
    sw = load_sweep(_write(tmp_path), {"run.phase2_max": 0.5})
    assert sw.fixed == {"run.phase2_max": 0.5} and sw.tasks(tmp_path)[0].overrides["run.phase2_max"] == 0.5
    with pytest.raises(SceneError) as e:
        load_sweep(_write(tmp_path), {"water.vw2": 0.1})          # also a parameter
    assert e.value.field == "parameters.water.vw2"
    t = sw.tasks(tmp_path / "out")[0]
    recs = check_records([t])                                      # a new folder: fine
    Path(t.out).mkdir(parents=True)
    (Path(t.out) / CASE_RECORD).write_text(json.dumps(recs[t.run_id]))
    check_records([t])                                             # the same case: fine
    other = load_sweep(tmp_path / "sw.toml").tasks(tmp_path / "out")[0]   # phase2_max 0.6: refused
    with pytest.raises(SceneError) as e:
        check_records([other])
    assert e.value.field == "--out" and "run.phase2_max = 0.5" in str(e.value)


def test_missing_gpu_backend_exits_2(tmp_path):
    (tmp_path / "tiny.toml").write_text(TINY)
    p = subprocess.run([sys.executable, "-m", "ticeboom.cli", "run", str(tmp_path / "tiny.toml"), "--out",
                        str(tmp_path / "o"), "--arch", "cuda", "--quiet"], capture_output=True, text=True,
                       env=_env(), timeout=120)
    if "arch=cuda" in p.stdout + p.stderr and p.returncode == 0:      # a machine with a GPU
        pytest.skip("CUDA is available here")
    assert p.returncode == 2, p.stderr
    assert "error: arch = 'cuda': this machine has no working cuda backend" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "o" / "run.h5").exists()
