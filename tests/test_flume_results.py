"""Jam theory on hand-made arrangements (ticeboom.analysis.jamtheory: the section
force, Eq. 7) and the tables of runs (Table 4's start column, the physics a
run changed on its scene file, Table 5's failed runs)."""
import json
from pathlib import Path

import numpy as np
import pytest

from ticeboom.flume.scenefile import case_from_dict


def test_section_force_counts_only_contacts_that_cross_the_section():
    from ticeboom.analysis.jamtheory import section_force
    x = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    pi, pj = np.array([0, 1]), np.array([1, 2])
    pf = np.array([[-2.0, 0.3, 0], [-5.0, 0, 0]])     # force on i from j: pushing i upstream (compression)
    assert section_force(x, pi, pj, pf, 0.05) == pytest.approx(2.0)
    assert section_force(x, pi, pj, pf, 0.15) == pytest.approx(5.0)
    assert section_force(x, pi, pj, pf, 0.5) == 0.0
    assert section_force(x, pj, pi, -pf, 0.15) == pytest.approx(5.0)   # either owner order


def test_eq7_limits():
    from ticeboom.analysis.jamtheory import eq7
    mu1 = 0.375
    assert eq7(np.log(10) / (2 * mu1), mu1) == pytest.approx(0.9 / (2 * mu1))
    assert eq7(1e3, mu1) == pytest.approx(1 / (2 * mu1)) and eq7(0.0, mu1) == 0.0


def test_table4_start_column_names_each_seed_when_they_differ(tmp_path):
    # The "start" column of Table 4 comes from the runs' own parameters: one
    # word when all seeds agree, each seed's start when they do not.
    import json

    import h5py
    from ticeboom.analysis.table4 import _start_of
    for seed, start in ((1, "prefill"), (2, "feed")):
        d = tmp_path / "case" / f"seed{seed}"
        d.mkdir(parents=True)
        with h5py.File(d / "run.h5", "w") as f:
            f.attrs["case_json"] = json.dumps({"feed": {"start": start}})
    assert _start_of(tmp_path / "case", "feed") == "seed1 prefill, seed2 feed"
    (tmp_path / "case" / "seed2" / "run.h5").unlink()
    assert _start_of(tmp_path / "case", "feed") == "prefill"
    assert _start_of(tmp_path / "none", "feed") == "feed"


def _fake_run(d, toml_text, case):
    import json

    import h5py
    from ticeboom.flume.scenefile import case_to_dict
    d.mkdir(parents=True)
    with h5py.File(d / "run.h5", "w") as f:
        f.attrs["case_json"] = json.dumps(case_to_dict(case))
        f.attrs["scene_toml"] = toml_text


def test_physics_changes_name_what_a_run_set_on_its_scene_file(tmp_path):
    # Table 4 and 5 rows say which physical parameters a run changed with
    # --set (seeds, numerics and outputs are not physics).
    import dataclasses
    import tomllib

    from ticeboom.analysis.table4 import physics_changes
    text = (Path(__file__).parents[1] / "scenes" / "crrel_smooth_q053.toml").read_text()
    case = case_from_dict(tomllib.loads(text))
    _fake_run(tmp_path / "same", text, dataclasses.replace(
        case, seed=2, numerics=dataclasses.replace(case.numerics, max_neighbours=64)))
    assert physics_changes(tmp_path / "same") == ""
    other_rule = "both" if case.friction.edge_rule == "either" else "either"
    _fake_run(tmp_path / "heavy", text, dataclasses.replace(
        case, boom=dataclasses.replace(case.boom, density=900.0),
        friction=dataclasses.replace(case.friction, edge_rule=other_rule)))
    assert physics_changes(tmp_path / "heavy") == f"friction.edge_rule={other_rule} boom.density=900"
    # a table made after the scene file changed labels the run by what it
    # differs in from the file as it is now
    now = tmp_path / "crrel_smooth_q053.toml"
    assert "[boom]" not in text                       # the boom at its default density
    now.write_text(text + "\n[boom]\ndensity = 900.0\n")
    assert physics_changes(tmp_path / "heavy", now) == f"friction.edge_rule={other_rule}"
    assert physics_changes(tmp_path / "same", now) == "boom.density=800"
    assert physics_changes(tmp_path / "same", tmp_path / "missing.toml") == ""


def test_physics_changes_read_a_key_an_older_run_lacks_as_its_default(tmp_path):
    # a run made before a key existed ran with the key's default, so a scene file that
    # now sets the key labels that run by the default
    import json

    import h5py
    from ticeboom.analysis.table4 import physics_changes
    from ticeboom.flume.scenefile import case_to_dict
    rec = case_to_dict(case_from_dict({}))
    del rec["water"]["section_origin"], rec["water"]["cover_fraction"]
    (tmp_path / "old").mkdir()
    with h5py.File(tmp_path / "old" / "run.h5", "w") as f:
        f.attrs["case_json"] = json.dumps(rec)
        f.attrs["scene_toml"] = ""
    now = tmp_path / "now.toml"
    now.write_text("[water]\nsection_origin = 27.13\n")
    assert physics_changes(tmp_path / "old", now) == "water.section_origin=0"
    now.write_text("[water]\nsection_origin = 0.0\n")
    assert physics_changes(tmp_path / "old", now) == ""


def test_table5_lists_failed_runs_of_every_runs_folder_with_their_changes(tmp_path, capsys):
    import argparse
    import dataclasses
    import json
    import tomllib

    from ticeboom.analysis.jamtheory import table5_main
    text = (Path(__file__).parents[1] / "scenes" / "crrel_smooth_q053.toml").read_text()
    case = case_from_dict(tomllib.loads(text))
    for root, rho in (("a", case.boom.density), ("b", 900.0)):         # the scene file's density, then another
        d = tmp_path / root / "crrel_smooth_q053" / "seed2"
        _fake_run(d, text, dataclasses.replace(case, boom=dataclasses.replace(case.boom, density=rho)))
        (d / "summary.json").write_text(json.dumps({"boom_held": False, "stop_reason": "boom failed", "seed": 2}))
    rc = table5_main(argparse.Namespace(runs=[str(tmp_path / "a"), str(tmp_path / "b")], out=str(tmp_path / "out")))
    md = (tmp_path / "out" / "table5.md").read_text()
    assert rc == 0 and "crrel_smooth_q053 seed 2, crrel_smooth_q053 seed 2 (boom.density=900)." in md
    assert "| changed |" in md and (tmp_path / "out" / "table5.csv").read_text().startswith(
        "discharge,walls,source,seed,changed,K1")


def test_table4_error_line_compares_held_cases_with_the_experiments_beside_the_paper():
    from ticeboom.analysis.table4 import error_lines, run_lines
    run = dict(seed=1, dt_s=1e-3, boom_held=False, stop_reason="boom failed", floes_passed=170, floes_passed_under=170,
               floes_passed_over=0, floes_fed=1600, phase1_length_m=17.2, H1_m=0.015, boom_force_N=9.9,
               wall_force_N=7.6, H2_m=0.045, length_m=6.5)
    ours = dict(source="ticeboom", discharge=0.043, walls="rough", dt=1e-3, boom_held="2/3", changed="",
                F_boom=2.6 * 1.1, F_wall=9.2 * 0.8, runs=[run])
    lines = error_lines([ours,
                         dict(ours, F_boom=2.6 * 1.5, changed="water.drag_point=centre"),  # other physics: apart
                         dict(ours, discharge=0.053, F_boom=100.0, boom_held="1/3")])   # held in a minority
    lines = [x for x in lines if x]
    # ticeboom: (10 % + 20 %) / 2; the paper's rough 0.043 row (3.8, 10.8 N against 2.6, 9.2 N): 32 %
    assert lines[0] == ("Mean |error| of F_boom and F_wall against the experiments, dt = 0.001 s, over the cases "
                        "held in a majority of runs (rough 0.043): ticeboom 15 %, the paper's simulations 32 % "
                        "on the same cells.")
    # the changed physics on a line of its own: (50 % + 20 %) / 2
    assert lines[1].startswith("Mean |error| of F_boom and F_wall against the experiments, dt = 0.001 s, with "
                               "water.drag_point=centre, over the cases held in a majority of runs (rough 0.043): "
                               "ticeboom 35 %,") and len(lines) == 2
    table = run_lines([ours])
    assert table[-1].startswith("| 0.043 | rough | 0.001 | 1 | failed (boom failed) | 170 (170, 0) | 1600 | 17.20 |")


def test_figures_are_titled_by_the_run_case_and_seed(tmp_path):
    from ticeboom.analysis.jamtheory import _run_title
    run = tmp_path / "runs" / "seed2"
    run.mkdir(parents=True)
    assert _run_title(run) == str(run)                        # no summary yet: the folder
    (run / "summary.json").write_text(json.dumps({"scene": "crrel_rough_q043", "seed": 2}))
    assert _run_title(run) == "crrel_rough_q043, seed 2"
    assert _run_title(run / "run.h5") == "crrel_rough_q043, seed 2"


def test_covers_table_reads_a_summary_or_a_kept_covers_json_and_names_what_is_missing(tmp_path):
    from types import SimpleNamespace

    from ticeboom.analysis.covers import covers_main, covers_of
    from ticeboom.errors import SceneError
    p1 = dict(floes=1600, area_fraction=0.75, profile_x_m=[19.39, 18.17], profile_H_m=[0.0149, 0.0151])
    base = dict(seed=1, dt_s=1e-3, H1_m=0.0149)
    a = tmp_path / "set" / "crrel_rough_q053" / "seed1"
    b = tmp_path / "set" / "crrel_rough_q053" / "seed2"
    for d in (a, b):
        d.mkdir(parents=True)
    (a / "summary.json").write_text(json.dumps(dict(base, **{f"phase1_{k}": v for k, v in p1.items()},
                                                    **{f"cover_{k}": v for k, v in p1.items()})))
    (b / "summary.json").write_text(json.dumps(dict(base, seed=2)))
    with pytest.raises(SceneError, match="covers.json"):
        covers_of(b)
    (b / "covers.json").write_text(json.dumps({"phase1": dict(p1, floes=1650, area_fraction=0.77), "cover": None}))
    assert covers_of(a)["phase1"] == p1
    covers_main(SimpleNamespace(runs=[str(tmp_path / "set")], out=str(tmp_path / "out")))
    md = (tmp_path / "out" / "phase1.md").read_text()
    row = [r for r in md.splitlines() if r.startswith("| crrel_rough_q053")][0]
    assert "| 2 | 1,600-1,650 | 0.76 ± 0.014 | 14.9 " in row and row.endswith("| 31 | 26 |")
    assert len((tmp_path / "out" / "phase1.csv").read_text().splitlines()) == 3
