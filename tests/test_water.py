"""Water: buoyancy tables in the engine, Eq. 4 section drag with the visibility
rule, Eq. 5 drag, and the full energy balance."""
import numpy as np
import pytest

import ticeboom as tb
from physics_helpers import R1, R2, tilt_q
from ticeboom.engine.buoyancy_tables import draft_flat
from ticeboom.model.materials import add_paper_materials
from ticeboom.engine.shapes import disk_mass_properties

M = disk_mass_properties(R1, R2, 920.0).mass
ZC = draft_flat(R1, R2, 920.0, 1000.0)        # -6.19 mm: centre height of a floating flat floe


def water_builder(cd=0.05, vw=0.0, area="section", dt=1e-3, x_range=(-1.0, 9.0), width=1.95, drag_point="centre",
                  cover_fraction=1.0, drag_scheme="explicit"):
    sb = tb.SceneBuilder(numerics=tb.Numerics(dt=dt))
    add_paper_materials(sb)
    sb.set_water(cd=cd, vw=vw, width=width, x_range=x_range, area=area, drag_point=drag_point,
                 cover_fraction=cover_fraction, drag_scheme=drag_scheme)
    return sb


def settled_heights(sim, settle=6000, samples=200, every=10):
    """Centre heights of body 0 [m], sampled every `every` steps after `settle` steps."""
    sim.advance(settle, loads=False)
    z = []
    for _ in range(samples):
        sim.advance(every, loads=False)
        z.append(sim.state()["x"][0, 2])
    return np.array(z)


def test_floe_settles_at_the_draft_of_archimedes():
    # rho_w V_sub = rho_i V: centre at -6.19 mm (draft 13.69 mm). Released flat at the
    # surface with a strong drag (Cd = 1) so that it settles in a few seconds.
    assert ZC == pytest.approx(-0.00619, abs=1e-5)
    # Quadratic drag damps slowly at small speeds (amplitude ~ 1/t), so the test takes the
    # mean height over the last 2 s and demands that the 6 mm release offset has decayed.
    sb = water_builder(cd=1.0)
    sb.add_floes([[0.5, 0.5, 0.0]], R1, R2)
    sim = sb.build()
    z = settled_heights(sim)
    assert z.mean() == pytest.approx(ZC, abs=5e-5)
    assert z.max() - z.min() < 1.5e-3
    assert sim.energy().balance_error < 5e-3


def test_boom_log_floats_at_its_draft():
    # A horizontal capsule (28 mm x 305 mm log) floats where 1000 V_sub = rho V:
    # centre at -1.0885 mm for 550 kg/m^3 (capsule table, tests/test_buoyancy_capsules.py);
    # the boom material of add_paper_materials is materials.BOOM_DENSITY.
    from ticeboom.engine.buoyancy_tables import draft_capsule_horizontal
    from ticeboom.model.materials import BOOM_DENSITY
    L, r = 0.1385, 0.014
    assert draft_capsule_horizontal(L, r, 550.0, 1000.0) == pytest.approx(-1.0885e-3, abs=2e-6)
    zc = draft_capsule_horizontal(L, r, BOOM_DENSITY, 1000.0)
    assert -2 * r < zc < -1.0885e-3
    sb = water_builder(cd=1.0)
    sb.add_segment((0.5, 0.5, zc + 3e-3), (0, 1, 0), L, r, "boom")
    sim = sb.build()
    z = settled_heights(sim)
    assert np.mean(z) == pytest.approx(zc, abs=1e-4)
    assert abs(sim.state()["normal"][0, 2]) < 1e-3        # still horizontal


def test_tilted_floe_rights_itself():
    sb = water_builder(cd=1.0)
    sb.add_floes([[0.5, 0.5, ZC]], R1, R2, q=[tilt_q(0.4, (1, 1, 0))])
    sim = sb.build()
    sim.advance(8000, loads=False)
    st = sim.state()
    assert st["normal"][0, 2] > np.cos(np.radians(1.0))
    assert st["x"][0, 2] == pytest.approx(ZC, abs=1e-3)


@pytest.mark.parametrize("area, phi", [("section", 1.0), ("covered", 1.0), ("covered", 0.7)])
def test_floe_accelerates_to_the_water_speed_as_eq4(area, phi):
    # One visible floe in its section: m dv/dt = 1/2 A Cd rho_w (Vw - v)^2 (Eq. 4) with
    # A = w dx (paper) or the floe's planar area over the cover fraction phi (covered),
    # so u = Vw - v obeys u(t) = u0 / (1 + k u0 t), k = A Cd rho_w / (2 m).
    cd, vw = 0.05, 0.15
    sb = water_builder(cd=cd, vw=vw, area=area, dt=2.5e-4, x_range=(-5, 5), cover_fraction=phi)
    sb.add_floes([[0.0, 0.5, ZC]], R1, R2)
    sim = sb.build()
    A = 1.95 * 1.0 if area == "section" else np.pi * (R1 + R2) ** 2 / phi
    k = A * cd * 1000.0 / (2 * M)
    tau = 1 / (k * vw)
    for t in (0.5 * tau, 2 * tau, 6 * tau):
        sim.advance(int(round(t / 2.5e-4)) - sim.step_count, loads=False)
        u = vw - sim.state()["v"][0, 0]
        assert u == pytest.approx(vw / (1 + k * vw * sim.time), rel=0.02, abs=2e-4)


def test_a_lone_floe_under_a_strong_drag_is_stable_with_the_implicit_share():
    # One floe alone in its 1.95 m^2 section, Cd = 1, V_w = 1 m/s, dt = 1 ms:
    # dt rho_w Cd w dx |V_w - u| / m = 9.6 at the start, so the explicit share,
    # which lags a step, throws the floe back and forth until the speed guard
    # stops the run; the implicit share follows u(t) = u0 / (1 + k u0 t), late
    # by about a dozen steps (its slope is taken at the floe's velocity of the
    # last step, far from the new one while the speed falls tenfold a step).
    cd, vw, dt = 1.0, 1.0, 1e-3
    k = 1.95 * cd * 1000.0 / (2 * M)
    assert dt * 2 * k * vw > 9
    explicit = water_builder(cd=cd, vw=vw, dt=dt, x_range=(-5, 5))
    explicit.add_floes([[0.0, 0.5, ZC]], R1, R2)
    sim = explicit.build()
    with pytest.raises(tb.InstabilityError):
        sim.advance(200, loads=False)
    implicit = water_builder(cd=cd, vw=vw, dt=dt, x_range=(-5, 5), drag_scheme="implicit")
    implicit.add_floes([[0.0, 0.5, ZC]], R1, R2)
    sim = implicit.build()
    for t in (0.4, 0.8, 1.6):
        sim.advance(int(round(t / dt)) - sim.step_count, loads=False)
        u = vw - sim.state()["v"][0, 0]
        assert u == pytest.approx(vw / (1 + k * vw * sim.time), rel=0.035)
        assert (1 / u - 1 / vw) / k == pytest.approx(sim.time, abs=15 * dt)


def test_the_implicit_share_is_the_explicit_one_where_both_are_stable():
    # A floe with its section to itself at the test above's Eq. 4 (Cd 0.05,
    # V_w 0.15 m/s, dt 0.25 ms: 0.018 of the explicit bound): the two schemes
    # differ by O(dt) in the approach to the water speed.
    runs = []
    for scheme in ("explicit", "implicit"):
        sb = water_builder(cd=0.05, vw=0.15, dt=2.5e-4, x_range=(-5, 5), drag_scheme=scheme)
        sb.add_floes([[0.0, 0.5, ZC]], R1, R2)
        sim = sb.build()
        sim.advance(4000, loads=False)
        runs.append(sim.state()["v"][0, 0])
    assert runs[1] == pytest.approx(runs[0], rel=1e-3)
    with pytest.raises(tb.SceneError, match="water.drag_scheme"):
        water_builder(drag_scheme="backward")


def test_cross_stream_motion_decays_as_eq5():
    # Still water: m dv/dt = -1/2 A Cd rho_w f v|v|, A = pi (R1 + R2)^2, f = V_sub/V = 0.92
    # (floating), so v(t) = v0 / (1 + k v0 t), k = A Cd rho_w f / (2 m).
    cd, v0 = 0.5, 0.1
    sb = water_builder(cd=cd, x_range=(5, 6))      # no section under the floe: no Eq. 4 drag
    sb.add_floes([[0.0, 0.5, ZC]], R1, R2, v=[[0, v0, 0]])
    sim = sb.build()
    k = np.pi * (R1 + R2) ** 2 * cd * 1000.0 * 0.92 / (2 * M)
    sim.advance(2000, loads=False)
    assert sim.state()["v"][0, 1] == pytest.approx(v0 / (1 + k * v0 * sim.time), rel=0.01)


def test_visibility_rule_and_section_total():
    # A floe resting on another is not visible from the bed and gets no Eq. 4 drag;
    # the drag of a section is shared by its visible floes and sums to Eq. 4
    # (mean ice velocity 0 at the start: D = 1/2 w dx Cd rho_w Vw^2) whatever their number.
    cd, vw = 0.05, 0.15
    D = 0.5 * 1.95 * 1.0 * cd * 1000.0 * vw**2
    for n_free in (1, 4, 9):
        sb = water_builder(cd=cd, vw=vw, x_range=(0.0, 1.0))
        x = [[0.5, 0.5, ZC], [0.52, 0.5, ZC + 2 * R2 + 1e-4]]          # a stacked pair
        x += [[0.1 + 0.16 * (k % 5), 1.0 + 0.16 * (k // 5), ZC] for k in range(n_free - 1)]
        sb.add_floes(x, R1, R2)
        sim = sb.build()
        sim.advance(2, loads=False)
        vis = sim.body_vis.to_numpy()
        assert vis[0] == 1 and vis[1] == 0 and vis[2:].all()
        fx = sim.body_f_static.to_numpy()[:, 0] - sim.pair_force.to_numpy()[:, :, 0].sum(1)
        fx[1] += sim.pair_force.to_numpy()[0, 0, 0]                    # reaction on the upper floe
        assert fx[1] == pytest.approx(0.0, abs=1e-12)
        # the section mean velocity after one step is tiny, so the drag is D within 1e-3
        assert fx.sum() == pytest.approx(D, rel=1e-3)
        assert np.allclose(fx[vis == 1], fx[0])


def test_unequal_floes_share_the_section_drag_by_planar_area():
    # Floes of two sizes side by side in one section: each visible floe's share of
    # Eq. 4 is its planar area over the visible area, and the shares sum to Eq. 4.
    cd, vw = 0.05, 0.15
    D = 0.5 * 1.95 * 1.0 * cd * 1000.0 * vw**2
    sb = water_builder(cd=cd, vw=vw, x_range=(0.0, 1.0))
    r1 = np.array([R1, 2.5 * R1, R1, 2.5 * R1])
    x = [[0.15, 0.3, ZC], [0.6, 0.4, ZC], [0.15, 1.2, ZC], [0.6, 1.4, ZC]]
    sb.add_floes(x, r1, R2)
    sim = sb.build()
    sim.advance(2, loads=False)
    assert sim.body_vis.to_numpy()[:4].all()
    fx = sim.body_f_static.to_numpy()[:4, 0]
    a = np.pi * (r1 + R2) ** 2
    assert fx.sum() == pytest.approx(D, rel=1e-3)                  # mean ice velocity ~0 after one step
    assert fx / fx.sum() == pytest.approx(a / a.sum(), rel=1e-6)


@pytest.mark.parametrize("flip", [False, True])
def test_eq4_share_at_the_underside_carries_its_moment(flip):
    # water.drag_point = "underside": the share F = (Fx, 0, 0) acts at r = -R2 n_up from the
    # centre, so the moment is r x F = (0, -R2 Fx, 0) for a flat floe, whichever way its
    # normal points; at the centre ("centre") there is none. A flat floe at its draft has
    # no buoyancy moment and, at rest, no rotational drag.
    q = [[0.0, 1.0, 0.0, 0.0]] if flip else None         # upside down: normal -z
    out = {}
    for point in ("centre", "underside"):
        sb = water_builder(cd=0.05, vw=0.15, x_range=(0.0, 1.0), drag_point=point)
        sb.add_floes([[0.5, 0.5, ZC]], R1, R2, q=q)
        sim = sb.build()
        sim.advance(2, loads=False)                    # the share reads the sums of the step before
        out[point] = sim.body_f_static.to_numpy()[0], sim.body_t_static.to_numpy()[0]
    f, t = out["underside"]
    assert f[0] > 0.01 and np.allclose(f, out["centre"][0], rtol=0, atol=1e-15)
    assert np.abs(out["centre"][1]).max() < 1e-15
    assert t == pytest.approx([0.0, -R2 * f[0], 0.0], abs=1e-15)


def test_visibility_sees_a_floe_below_beyond_the_skin():
    """A floe 40 mm above another (a gap wider than any skin: no contact is
    possible before the next rebuild) is still covered from the bed; one
    offset horizontally by more than the lower floe's radius is not."""
    gap = 0.04
    for dx, covered in ((0.0, True), (0.06, True), (0.075, False)):
        sb = water_builder(cd=0.05, vw=0.1, x_range=(0.0, 1.0))
        sb.add_floes([[0.5, 0.5, ZC], [0.5 + dx, 0.5, ZC + 2 * R2 + gap]], R1, R2)
        sim = sb.build()
        assert sim.skin[None] < gap
        sim.advance(2, loads=False)
        vis = sim.body_vis.to_numpy()
        assert vis[0] == 1 and vis[1] == (0 if covered else 1), (dx, vis)


def test_cd_and_vw_change_during_a_run():
    sb = water_builder(cd=0.05, vw=0.15)
    sb.add_floes([[0.0, 0.5, ZC]], R1, R2)
    sim = sb.build()
    sim.advance(2, loads=False)
    f1 = sim.body_f_static.to_numpy()[0, 0]
    sim.set_water(cd=0.1, vw=0.3)
    sim.advance(1, loads=False)
    f2 = sim.body_f_static.to_numpy()[0, 0]
    assert f2 / f1 == pytest.approx(2 * 4, rel=0.02)
    with pytest.raises(tb.SceneError, match="water.cd"):
        sim.set_water(cd=-1)


def drifting_jam(n=40, seed=2, dt=1e-3, drag_point="centre", drag_scheme="explicit"):
    """n floes on a 0.15 m/s current in a 0.8 m wide walled channel, piling up against
    a barrier plane at x = 2 m."""
    rng = np.random.default_rng(seed)
    sb = water_builder(cd=0.05, vw=0.15, x_range=(-0.5, 2.5), width=0.8, dt=dt, drag_point=drag_point,
                       drag_scheme=drag_scheme)
    sb.add_plane((0, 0, 0), (0, 1, 0), "wall", name="wall_left")
    sb.add_plane((0, 0.8, 0), (0, -1, 0), "wall", name="wall_right")
    sb.add_plane((2.0, 0, 0), (-1, 0, 0), "barrier", name="barrier")
    sb.add_plane((0, 0, -0.18), (0, 0, 1), "bed", name="bed")
    cols = 4
    x = np.array([[0.1 + 0.16 * (k // cols), 0.1 + 0.19 * (k % cols), ZC] for k in range(n)])
    x[:, :2] += rng.uniform(-0.01, 0.01, (n, 2))
    sb.add_floes(x, R1, R2, v=np.c_[rng.uniform(0.05, 0.15, n), rng.normal(scale=0.02, size=(n, 2))])
    sb.set_domain((-0.5, -0.2, -0.3), (2.5, 1.0, 0.3))
    return sb.build()


@pytest.mark.parametrize("drag_point, scheme", [("centre", "explicit"), ("underside", "explicit"),
                                               ("underside", "implicit")])
def test_floating_drifting_colliding_group_closes_the_energy_balance(drag_point, scheme):
    # Drag drives the floes into the barrier; the balance includes the buoyancy potential
    # and the signed drag work (force and, at the underside, moment; with the implicit
    # share its part solved with the velocity update): error under 0.5 % at the paper's
    # dt = 1 ms.
    sim = drifting_jam(drag_point=drag_point, drag_scheme=scheme)
    loads = sim.advance(12000)
    e = sim.energy()
    st = sim.state()
    assert e.drag_work > 0 and e.dissipated > 0
    assert e.balance_error < 5e-3
    # the floes reached the barrier and press on it; at rest the barrier load balances
    # the drag (walls carry the rest)
    b = sim.static_names().index("barrier")
    assert st["x"][:, 0].max() > 2.0 - 0.08
    assert loads[-500:, b, 0].mean() > 0.01
    assert np.all(st["x"][:, 2] < 0.05)          # all still floating


def test_spin_decays_as_the_rotational_drag_law():
    # Floating flat floe spinning about its normal in still water:
    # I_axis dw/dt = -(pi/5) Cd rho_w R^5 f w|w|  (R = R1 + R2, f = V_sub/V = 0.92), so
    # w(t) = w0 / (1 + k w0 t), k = (pi/5) Cd rho_w R^5 f / I_axis.
    cd, w0 = 0.5, 5.0
    sb = water_builder(cd=cd, x_range=(5, 6))
    sb.add_floes([[0.0, 0.5, ZC]], R1, R2, w=[[0, 0, w0]])
    sim = sb.build()
    I_axis = disk_mass_properties(R1, R2, 920.0).inertia_axis
    k = np.pi / 5 * cd * 1000.0 * (R1 + R2) ** 5 * 0.92 / I_axis
    sim.advance(3000, loads=False)
    assert sim.state()["w"][0, 2] == pytest.approx(w0 / (1 + k * w0 * sim.time), rel=0.01)
