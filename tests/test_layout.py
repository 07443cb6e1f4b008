"""Memory layout of the engine's fields (fields.slot_field, fields.record_fields).

The layout enters no result (indexing, to_numpy and from_numpy are those of
any field of the same shape); it decides what a step streams through the
caches (docs/performance.md). These tests pin the layout
itself, so that a rewrite of the allocation does not silently undo it."""
import numpy as np
import pytest
import taichi as ti

from ticeboom.engine.fields import record_fields, slot_field
from ticeboom.model.packs import dense_pack


def _record_id(f) -> int:
    """The SNode that holds f's elements (one cell per body for a record)."""
    return f.snode.parent().ptr.id


@pytest.mark.parametrize("comps", [0, 3, 4])
def test_slot_field_indexes_as_a_field_of_its_shape(comps):
    n, m = 7, 5
    f = slot_field(ti.f64, (n, m), comps)
    assert f.shape == (n, m)
    rng = np.random.default_rng(3)
    x = rng.random((n, m, comps) if comps else (n, m))
    f.from_numpy(x)
    assert np.array_equal(f.to_numpy(), x)
    ref = ti.Vector.field(comps, ti.f64, shape=(n, m)) if comps else ti.field(ti.f64, shape=(n, m))
    ref.from_numpy(x)

    @ti.kernel
    def differences() -> ti.f64:
        d = 0.0
        for i, k in ti.ndrange(n, m):          # element by element, through the kernel's indexing
            if ti.static(comps == 0):
                d += ti.abs(f[i, k] - ref[i, k])
            else:
                d += (f[i, k] - ref[i, k]).norm()
        return d

    assert differences() == 0.0


def test_slot_field_puts_the_slot_axis_outside_the_body_axis():
    n, m = 7, 5
    f = slot_field(ti.i32, (n, m))
    row_major = ti.field(ti.i32, shape=(n, m))
    # slot-major: the outer dense level spans the slots alone, the inner one the bodies
    assert f.snode.parent().parent().shape == (m,)
    assert row_major.snode.parent().parent().shape == ()
    # a field with one slot or one body keeps the plain layout
    one = slot_field(ti.f64, (1, 1), 3)
    assert one.shape == (1, 1)
    assert one.snode.parent().parent().shape == ()


def test_record_fields_share_one_cell_per_body():
    rec = record_fields(6, dict(a=(ti.f64, 3), b=(ti.f64, 0), c=(ti.i32, 0)))
    assert len({_record_id(f) for f in rec.values()}) == 1
    assert all(f.shape == (6,) for f in rec.values())
    rec["a"].from_numpy(np.arange(18.0).reshape(6, 3))
    rec["c"].from_numpy(np.arange(6, dtype=np.int32))
    assert np.array_equal(rec["a"].to_numpy(), np.arange(18.0).reshape(6, 3))
    assert np.array_equal(rec["c"].to_numpy(), np.arange(6))


@pytest.mark.parametrize("sphere", [True, False])
def test_simulation_fields_are_laid_out_for_the_step(sphere):
    sim = dense_pack(64, sphere=sphere).build()
    try:
        m = sim.max_pairs
        for name in ("pair_j", "pair_ft", "pair_force", "pair_delta", "rev_ref", "old_j", "old_ft"):
            f = getattr(sim, name)
            assert f.shape == (sim.n, m) and f.snode.parent().parent().shape == (m,), name
        partner = ["body_x", "body_vp", "body_wp", "body_R2", "body_rho", "body_material"]
        planes = sim.plane_ft.shape[1]
        for name in ("plane_ft", "plane_delta", "plane_force", "plane_cp"):
            assert getattr(sim, name).snode.parent().parent().shape == (planes,), name
        if not sphere:
            partner += ["body_n", "body_R1", "body_kind"]
            assert sim.pair_warm.snode.parent().parent().shape == (m,)
        assert len({_record_id(getattr(sim, k)) for k in partner}) == 1
        assert _record_id(sim.body_f_pair) == _record_id(sim.body_t_pair)
        assert _record_id(sim.body_v) != _record_id(sim.body_x)      # stage 2's state stays apart
        if sphere:                  # no pair of spheres reads a partner's axis: not in the record
            assert _record_id(sim.body_n) != _record_id(sim.body_x)
    finally:
        sim.release()


@pytest.mark.parametrize("sphere", [True, False])
def test_cfg_optimisation_is_chosen_by_the_scene(sphere, monkeypatch):
    # Taichi's CFG passes are set before a Simulation's kernels compile: on
    # for a scene of spheres, off where the narrow phase makes the step
    # kernel large (runtime.cfg_optimization); TICEBOOM_CFG_OPT forces it.
    from ticeboom import runtime
    cfg = ti.lang.impl.current_cfg()
    monkeypatch.delenv("TICEBOOM_CFG_OPT", raising=False)
    sim = dense_pack(64, sphere=sphere).build()
    try:
        assert cfg.cfg_optimization == sphere
        cfg.cfg_optimization = not sphere            # as another Simulation of the process may leave it
        sim.advance(0)
        assert cfg.cfg_optimization == sphere
        for mode in ("0", "1"):
            monkeypatch.setenv("TICEBOOM_CFG_OPT", mode)
            assert runtime.cfg_optimization(sphere) == (mode == "1")
    finally:
        sim.release()
        cfg.cfg_optimization = True


def _compile_error_of_a_broken_kernel() -> str:
    """The message of a kernel that reads an undefined name, compiled afresh."""
    f = ti.field(ti.f64, shape=2)

    @ti.kernel
    def broken():
        for i in range(2):
            f[i] = undefined_name  # noqa: F821

    with pytest.raises(Exception, match="undefined_name") as e:
        broken()
    return str(e.value)


def test_a_kernel_compile_error_names_its_file_line_and_function():
    # runtime.short_source_positions (on by default: init) keeps Taichi's
    # error position to file, line and function, without the source
    # excerpt whose formatting was half of the step kernel's front end
    from ticeboom import runtime
    assert runtime.short_source_positions(True)
    msg = _compile_error_of_a_broken_kernel()
    assert f'File "{__file__}", line' in msg and "in broken" in msg
    assert "^^^" not in msg
    runtime.short_source_positions(False)           # Taichi's own again: the excerpt and its carets
    try:
        assert "^^^" in _compile_error_of_a_broken_kernel()
    finally:
        runtime.short_source_positions(True)
