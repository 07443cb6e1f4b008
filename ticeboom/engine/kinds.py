"""Enumerations for bodies, contact sides and options (no magic integers)."""
from enum import IntEnum


class BodyKind(IntEnum):
    """Dynamic body shapes. Both are dilated primitives with a core and R2."""
    DISK = 0      #: floe: core disk of radius R1, dilation R2 (R1 = 0 is a sphere)
    SEGMENT = 1   #: boom log: core segment of half-length R1 along body z, radius R2


class StaticKind(IntEnum):
    PLANE = 0
    SEGMENT = 1


class EdgeRule(IntEnum):
    """Which ice/ice friction applies (docs/physics.md, "Edge or flat")."""
    BOTH = 0      #: mu_edge only when both sides touch on their rims (default)
    EITHER = 1    #: mu_edge when either side touches on its rim


class RotationScheme(IntEnum):
    WALTON_BRAUN = 0   #: paper: predictor-corrector Euler eqs + central-difference quaternion
    EXPONENTIAL = 1    #: same angular velocity update, exact exponential quaternion map
