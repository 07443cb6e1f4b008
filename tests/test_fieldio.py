"""Bulk field copies (engine.fieldio.FieldBlock): the arrays of Taichi's
to_numpy and from_numpy, bit for bit, for every kind of field a simulation
holds, in one kernel per element type."""
import numpy as np
import pytest
import taichi as ti

from ticeboom.engine.fieldio import FieldBlock
from ticeboom.engine.fields import record_fields, slot_field


def _fields():
    """Fields of every shape and type the engine allocates: 0-D to 4-D
    scalars, vectors, a matrix, i32 / i64 / f64, a slot-major field and the
    members of a per-body record."""
    f = {"s0": ti.field(ti.f64, shape=()), "s1": ti.field(ti.i32, shape=5),
         "s2": ti.field(ti.i64, shape=(3, 4)), "s4": ti.field(ti.f64, shape=(2, 3, 2, 3)),
         "v0": ti.Vector.field(3, ti.f64, shape=()), "v1": ti.Vector.field(4, ti.f64, shape=6),
         "v2": ti.Vector.field(3, ti.i64, shape=(4, 2)), "m1": ti.Matrix.field(2, 3, ti.f64, shape=3),
         "slot": slot_field(ti.f64, (7, 5), 3), "slot_i": slot_field(ti.i32, (7, 5))}
    f.update(record_fields(4, {"rec_x": (ti.f64, 3), "rec_k": (ti.i32, 0)}))
    return f


def _random_like(f, rng):
    shape = f.to_numpy().shape
    a = f.to_numpy()
    if np.issubdtype(a.dtype, np.integer):
        return rng.integers(-2**30, 2**30, shape).astype(a.dtype)
    return rng.standard_normal(shape)


@pytest.mark.parametrize("serial", [True, False])       # one serial task (a CPU's), a loop per field (a GPU's)
def test_field_block_copies_as_to_numpy_and_from_numpy(serial):
    rng = np.random.default_rng(5)
    fields = _fields()
    for f in fields.values():
        f.from_numpy(_random_like(f, rng))
    block = FieldBlock(fields, serial=serial)
    assert block.serial == serial
    got = block.to_numpy()
    assert list(got) == list(fields)
    for k, f in fields.items():
        ref = f.to_numpy()
        assert got[k].dtype == ref.dtype and got[k].shape == ref.shape, k
        assert np.array_equal(got[k], ref), k
    new = {k: _random_like(f, rng) for k, f in fields.items()}
    block.from_numpy(new)
    for k, f in fields.items():
        assert np.array_equal(f.to_numpy(), new[k]), k
    assert all(np.array_equal(a, new[k]) for k, a in block.to_numpy().items())
    got["s1"][:] = 0                     # the arrays handed out are the caller's own
    assert np.array_equal(fields["s1"].to_numpy(), new["s1"])
    block.zero()
    assert all(not a.any() for a in block.to_numpy().values())


def test_field_block_names_a_field_given_the_wrong_shape():
    fields = {"a": ti.field(ti.f64, shape=4), "b": ti.Vector.field(3, ti.f64, shape=4)}
    block = FieldBlock(fields)
    with pytest.raises(ValueError, match=r"b: shape \(4,\), the field has \(4, 3\)"):
        block.from_numpy({"a": np.zeros(4), "b": np.zeros(4)})


def test_a_simulation_state_compiles_one_kernel_per_type():
    # full_state and restore go through one block of the simulation's fields:
    # the same arrays as the fields' own to_numpy, and a restore into a
    # second simulation gives back the same state
    from ticeboom.model.builder import Numerics
    from ticeboom.model.packs import dense_pack
    sims = [dense_pack(12, numerics=Numerics(dt=1e-3)).build() for _ in range(2)]
    try:
        sims[0].advance(40, loads=False)
        arrays, host = sims[0].full_state()
        block = sims[0]._field_block(tuple(sims[0]._fields()))
        assert len(block._kernels) == len({a.dtype for a in arrays.values()}) <= 3
        for k, f in sims[0]._fields().items():
            if k not in ("pair_force", "pair_arm_a", "pair_delta"):     # unused slots zeroed (full_state)
                assert np.array_equal(arrays[k], f.to_numpy()), k
        sims[1].restore(arrays, host)
        again, host2 = sims[1].full_state()
        assert host2 == host and all(np.array_equal(again[k], a) for k, a in arrays.items())
        sims[0].advance(30, loads=False)
        sims[1].advance(30, loads=False)
        assert np.array_equal(sims[0].body_x.to_numpy(), sims[1].body_x.to_numpy())
    finally:
        for s in sims:
            s.release()
