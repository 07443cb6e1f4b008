"""The share of floe time below given speeds (ticeboom.analysis.resting), on
a hand-made run.h5 whose answer is known."""
import json

import h5py
import numpy as np
import pytest

from ticeboom.analysis.resting import resting_shares, sleep_bound
from ticeboom.cli import main
from ticeboom.errors import SceneError

R1, R2 = 0.0625, 0.0075


def _snapshot(f, k, phase, label, v, w, active):
    g = f.create_group(f"snapshots/{k:05d}")
    g.attrs.update(time=float(k), phase=phase, label=label)
    n = len(active)
    g["v"] = np.asarray(v, float).reshape(n, 3)
    g["w"] = np.asarray(w, float).reshape(n, 3)
    g["active"] = np.asarray(active, np.int8)


def _run(tmp_path, stages=None):
    """Three floes and one log (body 3, never counted). Phase 1: one periodic
    snapshot with floe speeds 0.1, 0.3 and 2 mm/s; phase 2: two, the first
    with floe 0 inactive and the others resting only by translation
    (floe 1 spins: rim speed (R1 + R2) * 0.01 = 0.7 mm/s), the second all
    at rest; a key snapshot that must be ignored."""
    with h5py.File(tmp_path / "run.h5", "w") as f:
        f["scene/floe_index"] = np.array([0, 1, 2])
        f["scene/R1"] = np.array([R1, R1, R1, 0.4])
        f["scene/R2"] = np.array([R2, R2, R2, 0.02])
        z = np.zeros((4, 3))
        _snapshot(f, 0, 1, "periodic", [[1e-4, 0, 0], [0, 3e-4, 0], [2e-3, 0, 0], [5, 0, 0]], z, [1, 1, 1, 1])
        spin = z.copy()
        spin[1, 2] = 0.01
        _snapshot(f, 1, 2, "periodic", z, spin, [0, 1, 1, 1])
        _snapshot(f, 2, 2, "end of phase 1", np.full((4, 3), 9.0), z, [1, 1, 1, 1])
        _snapshot(f, 3, 2, "periodic", z, z, [1, 1, 1, 1])
    if stages is not None:
        (tmp_path / "summary.json").write_text(json.dumps({"wall_time_by_stage_s": stages}))
    return tmp_path


def test_shares_by_phase(tmp_path):
    s = resting_shares(_run(tmp_path), speeds=(2e-4, 5e-4, 1e-3))
    assert s[1]["snapshots"] == 1 and s[1]["floe_samples"] == 3
    assert s[1]["below"] == pytest.approx({2e-4: 1 / 3, 5e-4: 2 / 3, 1e-3: 2 / 3})
    assert s[2]["snapshots"] == 2 and s[2]["floe_samples"] == 5          # the key snapshot is not read
    assert s[2]["below"] == pytest.approx({2e-4: 4 / 5, 5e-4: 4 / 5, 1e-3: 5 / 5})
    assert s["all"]["floe_samples"] == 8
    assert s["all"]["below"][2e-4] == pytest.approx(5 / 8)


def test_sleep_bound_weighs_each_stage(tmp_path):
    run = _run(tmp_path, {"first_interval": {"engine_s": 7.0}, "phase1_feeding": {"engine_s": 30.0},
                          "phase1_coming_to_rest": {"engine_s": 30.0}, "phase2_moving": {"engine_s": 50.0}})
    s = resting_shares(run, speeds=(2e-4,))
    b = sleep_bound(run, s)
    assert b["engine_s"] == pytest.approx(117.0)
    assert b["saved_s"][2e-4] == pytest.approx(60.0 / 3 + 50.0 * 4 / 5)     # the first interval saves nothing
    bare = tmp_path / "no_summary"
    bare.mkdir()
    assert sleep_bound(_run(bare), s) is None


@pytest.mark.parametrize("speeds", [(), (0.0,), (-1e-3,), ("fast",)])
def test_bad_speeds_name_the_field(tmp_path, speeds):
    with pytest.raises(SceneError, match="speeds"):
        resting_shares(_run(tmp_path), speeds=speeds)


def test_no_periodic_snapshot_is_an_error(tmp_path):
    with h5py.File(tmp_path / "run.h5", "w") as f:
        f["scene/floe_index"] = np.array([0])
        f["scene/R1"] = np.array([R1])
        f["scene/R2"] = np.array([R2])
    with pytest.raises(SceneError, match="periodic snapshots"):
        resting_shares(tmp_path)


def test_cli_prints_the_table_and_json(tmp_path, capsys):
    (tmp_path / "r").mkdir()
    run = _run(tmp_path / "r", {"phase2_moving": {"engine_s": 10.0}})
    out = tmp_path / "shares.json"
    assert main(["resting", str(run), "--speeds", "2e-4", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "below 0.2 mm/s" in text and "| all | 3 | 8 | 0.625 | 10 | 8 |" in text
    rows = json.loads(out.read_text())
    assert rows[str(run)]["shares"]["2"]["below"]["0.0002"] == pytest.approx(0.8)
