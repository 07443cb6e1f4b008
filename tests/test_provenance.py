"""Provenance of a run (summary.json, run.h5), a batch log without carriage
returns, and checkpoints that resume only under the code that wrote them."""
import json
import os
import subprocess
import sys

import h5py
import pytest

from physics_helpers import counting_clock, tiny_flume_toml
from ticeboom import SceneError, __version__
from ticeboom.io import provenance
from ticeboom.flume.run import run_scene_file

FIELDS = {"ticeboom_version", "source_hash", "git_revision", "git_dirty", "python", "taichi", "numpy", "h5py",
          "arch", "threads", "host", "command", "scene_hash", "started_utc", "finished_utc"}


def test_git_revision_is_none_outside_a_checkout_and_never_fails(tmp_path, monkeypatch):
    (tmp_path / "pkg").mkdir()
    assert provenance.git_revision(tmp_path / "pkg") == (None, None)
    monkeypatch.setenv("PATH", str(tmp_path))                     # no git at all
    assert provenance.git_revision() == (None, None)


def test_scene_hash_depends_on_the_values_not_their_order():
    a = {"name": "x", "water": {"vw1": 0.1, "cd1": 0.05}}
    b = {"water": {"cd1": 0.05, "vw1": 0.1}, "name": "x"}
    assert provenance.scene_hash(a) == provenance.scene_hash(b) != provenance.scene_hash({**a, "seed": 2})


def test_a_batch_run_logs_plain_lines_and_records_its_provenance(tmp_path):
    """`ticeboom run ... > log.txt 2>&1`: progress lines without carriage
    returns; summary.json and run.h5 carry the provenance record."""
    scene = tmp_path / "tiny.toml"
    scene.write_text(tiny_flume_toml())
    out = tmp_path / "run"
    with open(tmp_path / "log.txt", "w") as log:
        rc = subprocess.run([sys.executable, "-m", "ticeboom.cli", "run", str(scene), "--out", str(out),
                             "--no-render", "--threads", "1"], stdout=log, stderr=subprocess.STDOUT,
                            env={**os.environ, "COLUMNS": "120"}).returncode
    text = (tmp_path / "log.txt").read_text()
    assert rc == 0, text
    assert "\r" not in text and "phase 1  t = " in text and "phase 2  t = " in text and "ETA <= " in text
    prov = json.loads((out / "summary.json").read_text())["provenance"]
    assert set(prov) == FIELDS
    assert prov["ticeboom_version"] == __version__ and prov["source_hash"] == provenance.source_hash()
    assert prov["arch"] == "x64" and prov["threads"] == 1 and " run " in prov["command"]
    assert prov["started_utc"] <= prov["finished_utc"] and prov["finished_utc"].endswith("Z")
    rev, dirty = provenance.git_revision()
    assert (prov["git_revision"], prov["git_dirty"]) == (rev, dirty)
    with h5py.File(out / "run.h5", "r") as f:
        assert json.loads(f.attrs["provenance_json"]) == prov
        assert f.attrs["source_hash"] == prov["source_hash"] and f.attrs["scene_hash"] == prov["scene_hash"]
        assert f.attrs["finished_utc"] == prov["finished_utc"]
        assert ("git_revision" in f.attrs) == (rev is not None)
        for k in f["snapshots"]:                                      # snapshots hold the angular velocity
            w = f["snapshots"][k]["w"]
            assert w.shape == f["snapshots"][k]["v"].shape and w.attrs["units"] == "rad/s"


def test_a_checkpoint_of_other_code_is_refused_unless_forced(tmp_path, monkeypatch):
    scene = tmp_path / "tiny.toml"
    scene.write_text(tiny_flume_toml())
    out = tmp_path / "run"
    counting_clock(monkeypatch)
    first = run_scene_file(scene, out, progress=False, render_final=False, wall_limit=19.5)
    monkeypatch.undo()
    assert not first["complete"] and (out / "checkpoint.h5").is_file()
    monkeypatch.setattr(provenance, "source_hash", lambda: "0123456789ab")     # the code changed since
    with pytest.raises(SceneError, match=r"written by other code.*source 0123456789ab.*--force-resume"):
        run_scene_file(scene, out, progress=False, render_final=False, resume=True)
    done = run_scene_file(scene, out, progress=False, render_final=False, resume=True, force_resume=True)
    assert done["complete"] and done["provenance"]["source_hash"] == "0123456789ab"
    with h5py.File(out / "run.h5", "r") as f:                  # the start of the first invocation
        assert json.loads(f.attrs["provenance_json"])["started_utc"] == first["provenance"]["started_utc"]
