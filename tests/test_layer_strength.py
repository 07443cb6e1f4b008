"""The layer-strength strip (ticeboom.flume.layer_strength): a single layer of
paper floes pushed onto a barrier by Eq. 4."""
import pytest

from ticeboom.flume.layer_strength import StrengthCase, run_strength


def test_a_lightly_loaded_layer_stays_one_floe_thick():
    # tau Lc = 1/2 0.035 1000 0.1^2 x 1 m = 0.18 N/m: far below any rafting load
    r = run_strength(StrengthCase(vw=0.1, width=0.5, length=1.0, seconds=3.0))
    assert r.case.load_per_width == pytest.approx(0.175)
    assert r.floes > 15 and r.off_layer == 0
    assert r.H == pytest.approx(0.015, abs=2e-4)           # the flat-ended probes read one layer
    assert r.energy_balance_error < 5e-3


@pytest.mark.slow
def test_only_the_underside_drag_lets_an_overloaded_layer_raft():
    # 11 N/m on a 1 m layer: with Eq. 4's share at the centre a layer of identical flat
    # floes has no moment to start a raft and stays one floe thick; at the underside the
    # share tilts the floes and the layer thickens.
    kw = dict(vw=0.8, width=0.5, length=1.0, seconds=6.0)
    centre = run_strength(StrengthCase(drag_point="centre", **kw))
    under = run_strength(StrengthCase(drag_point="underside", **kw))
    assert centre.off_layer == 0
    assert under.off_layer >= 3 and under.H > centre.H + 2e-3


def test_the_command_line_leaves_unstated_options_at_the_strips_defaults():
    from ticeboom.cli import build_parser, strength_cases
    args = build_parser().parse_args(["layer-strength", "--vw", "0.2", "0.3", "--seeds", "1", "2"])
    cases = strength_cases(args)
    assert [(c.vw, c.seed) for c in cases] == [(0.2, 1), (0.2, 2), (0.3, 1), (0.3, 2)]
    assert cases[0] == StrengthCase(vw=0.2, seed=1)
    args = build_parser().parse_args(["layer-strength", "--vw", "0.2", "--kt-ratio", "0.3", "--dt", "5e-4",
                                      "--edge-rule", "either"])
    (c,) = strength_cases(args)
    assert (c.kt_ratio, c.dt, c.edge_rule, c.ice_edge) == (0.3, 5e-4, "either", StrengthCase.ice_edge)


def test_a_strip_of_model_ice_sizes_is_a_layer_of_several_sizes_at_their_own_drafts():
    import warnings
    case = StrengthCase(vw=0.1, width=0.5, length=0.6, seconds=0.5, dt=2.5e-4,
                        ice=(("distribution", "crrel_model_ice"), ("classes", 4), ("thickness_classes", 1)))
    fs = case.sizes()
    assert len(fs.p) == 4
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = run_strength(case)
    assert r.floes > 8 and r.off_layer == 0                        # each floe at its own floating height
    assert r.H == pytest.approx(0.015, abs=1e-3)


def test_a_bad_ice_key_of_the_strip_is_named():
    from ticeboom import SceneError
    with pytest.raises(SceneError, match="ice.colour"):
        StrengthCase(vw=0.1, ice=(("colour", 1),)).sizes()
    with pytest.raises(SceneError, match="ice.distribution"):
        StrengthCase(vw=0.1, ice=(("distribution", "cubes"),)).sizes()


def test_floes_of_one_diameter_and_two_thicknesses_keep_the_hexagonal_rows():
    kw = dict(vw=0.1, width=0.5, length=0.6, seconds=0.5)
    two = run_strength(StrengthCase(ice=(("distribution", "sizes"), ("sizes", [[0.14, 0.013], [0.14, 0.017]])), **kw))
    one = run_strength(StrengthCase(**kw))
    assert two.floes == one.floes and two.off_layer == 0
