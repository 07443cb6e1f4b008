"""The probability that the boom holds (analysis/outcomes.py): exact
intervals and Fisher's test against SciPy, bad counts, and table4.md's
outcome section grouping one case's runs by time step."""
import pytest
from scipy import stats

from ticeboom.analysis.outcomes import binom_cdf, fisher_exact, held_interval, outcome_lines


@pytest.mark.parametrize("n", [1, 3, 6, 10])
def test_held_interval_is_the_exact_clopper_pearson_interval(n):
    for k in range(n + 1):
        lo, hi = held_interval(k, n, 0.9)
        ref = stats.binomtest(k, n).proportion_ci(0.9, "exact")
        assert lo == pytest.approx(ref.low, abs=1e-9) and hi == pytest.approx(ref.high, abs=1e-9)
    assert held_interval(0, n)[0] == 0.0 and held_interval(n, n)[1] == 1.0


def test_binom_cdf_matches_scipy():
    for k in range(-1, 8):
        assert binom_cdf(k, 6, 0.3) == pytest.approx(stats.binom.cdf(k, 6, 0.3), abs=1e-12)


@pytest.mark.parametrize("k1,n1,k2,n2", [(1, 3, 2, 3), (0, 6, 6, 6), (3, 6, 2, 6), (1, 3, 0, 3), (5, 9, 1, 7),
                                         (3, 3, 0, 3)])
def test_fisher_exact_matches_scipy_two_sided(k1, n1, k2, n2):
    ref = stats.fisher_exact([[k1, n1 - k1], [k2, n2 - k2]]).pvalue
    assert fisher_exact(k1, n1, k2, n2) == pytest.approx(ref, abs=1e-12)


def test_bad_counts_name_the_value_and_what_is_allowed():
    with pytest.raises(ValueError, match=r"k = 4 of n = 3: need integers with 0 <= k <= n"):
        held_interval(4, 3)
    with pytest.raises(ValueError, match=r"level = 1.5: need 0 < level < 1"):
        held_interval(1, 3, 1.5)
    with pytest.raises(ValueError, match=r"k2 = -1 of 3"):
        fisher_exact(1, 3, -1, 3)


def test_outcome_section_groups_a_case_by_time_step_and_keeps_other_physics_apart():
    def runs(held):
        return [dict(seed=i + 1, boom_held=h) for i, h in enumerate(held)]
    base = dict(source="ticeboom", discharge=0.058, walls="rough", changed="")
    rows = [dict(base, dt=1e-3, runs=runs([True, False, False])),
            dict(base, dt=5e-4, runs=runs([False, True, True])),
            dict(base, dt=1e-3, changed="water.section_origin=0", runs=runs([False] * 3)),
            dict(source="paper_simulation", discharge=0.058, walls="rough")]
    lines = outcome_lines(rows)
    body = [ln for ln in lines if ln.startswith("| 0.058")]
    assert body[0] == "| 0.058 | rough |  | 0.001: 1/3, 0.02-0.86; 0.0005: 2/3, 0.14-0.98 | 1.00 |"
    assert body[1] == "| 0.058 | rough | water.section_origin=0 | 0.001: 0/3, 0.00-0.63 |  |"


def test_outcome_section_keeps_runs_of_another_feed_start_apart():
    base = dict(source="ticeboom", discharge=0.043, walls="rough", changed="", dt=1e-3)
    rows = [dict(base, start="feed", runs=[dict(seed=1, boom_held=True)]),
            dict(base, start="prefill", runs=[dict(seed=1, boom_held=False)])]
    body = [ln for ln in outcome_lines(rows) if ln.startswith("| 0.043")]
    assert body == ["| 0.043 | rough |  | 0.001: 1/1, 0.05-1.00 |  |", "| 0.043 | rough |  | 0.001: 0/1, 0.00-0.95 |  |"]
