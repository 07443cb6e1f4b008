"""What a step reports to the host: the StepStatus bits, the code a launch
of several steps returns, and the errors the host raises from them."""
from enum import IntFlag

import taichi as ti

from ..errors import InstabilityError


class StepStatus(IntFlag):
    """Bits of a step's status (Simulation.status), or-ed by the stages."""
    REBUILD = 1     #: a body moved half the skin since the last list build (motion.move_body)
    SPEED = 2       #: a body faster than numerics.max_speed, or NaN (motion.move_body)
    OVERLAP = 4     #: an overlap beyond numerics.max_overlap of the dilation radii (contacts)
    STALLED = 16    #: a member of the team step waited seconds at a barrier (team)


# the bits as plain ints, for the kernels (a Python global is read once, at compile time)
REBUILD = int(StepStatus.REBUILD)
STALLED = int(StepStatus.STALLED)
STATUS_BITS = 5          # bits of the status in a launch code


@ti.func
def launch_code(done, st, built):
    """What a launch of several steps returns (one i64): the steps done,
    the last step's status (STATUS_BITS bits) and the lists it built itself."""
    return (ti.cast(built, ti.i64) << 32) | (ti.cast(done, ti.i64) << STATUS_BITS) | ti.cast(st, ti.i64)


def read_launch_code(code: int) -> tuple[int, int, int]:
    """(steps done, status, lists built) from launch_code."""
    return (code >> STATUS_BITS) & ((1 << 27) - 1), code & ((1 << STATUS_BITS) - 1), code >> 32


def raise_for_status(sim, st: int):
    """Raise the error a step's status st reports, if any (the list rebuild
    it may ask for is the caller's): InstabilityError for a body too fast or
    an overlap too deep, RuntimeError for a stalled team step."""
    if st & StepStatus.SPEED:
        raise InstabilityError(
            f"step {sim.step_count} (t = {sim.time:.6g} s): body {sim.bad_body[None]} "
            f"moves faster than numerics.max_speed = {sim.max_speed[None]} m/s or is NaN; "
            f"the likely cause is a time step too large for the contact stiffness")
    if st & StepStatus.OVERLAP:
        raise InstabilityError(
            f"step {sim.step_count} (t = {sim.time:.6g} s): body {sim.bad_body[None]} overlaps "
            f"another body beyond numerics.max_overlap = {sim.max_overlap[None]} of their dilation "
            f"radii (cores nearly through each other); likely causes: bodies placed overlapping "
            f"or on the wrong side of a plane, impacts too fast for k_n, or dt too large")
    if st & StepStatus.STALLED:
        raise RuntimeError(f"step {sim.step_count}: a thread of the team step waited seconds at a "
                           f"barrier for the others (machine overloaded?); TICEBOOM_TEAM=0 turns "
                           f"the team step off")
