"""The built-in demo (shortened) and the command line."""
import json
import subprocess
import sys

import numpy as np
import pytest

from ticeboom.buoyancy_tables import draft_flat
from ticeboom.demo import run_demo


def test_demo_floes_float_drift_and_pile_up(tmp_path):
    # 200 floes, 10 s: all float at the Archimedes height, drift to the barrier and load it;
    # the energy balance closes under 0.5 %.
    s = run_demo(tmp_path, floes=200, seconds=10.0, progress=False)
    assert s["floes_in_single_layer"] == 200
    assert s["centre_height_median_m"] == pytest.approx(draft_flat(0.0625, 0.0075), abs=1e-4)
    assert s["barrier_force_x_N"] > 0.05
    assert s["energy_balance_error"] < 5e-3
    assert json.loads((tmp_path / "summary.json").read_text()) == s
    rows = np.loadtxt(tmp_path / "loads.csv", delimiter=",", skiprows=1)
    assert rows.shape[0] == 100 and np.isfinite(rows).all()


def test_cli_reports_bad_input_with_exit_status_2():
    out = subprocess.run([sys.executable, "-m", "ticeboom.cli", "demo", "--floes", "0", "--quiet"],
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert "ticeboom: error:" in out.stderr and "Traceback" not in out.stderr
