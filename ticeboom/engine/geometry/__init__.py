"""Narrow phase: closest points between the core surfaces of dilated primitives.

Every body is a core (flat disk, segment, plane) swept by a sphere, so two
bodies touch when the distance between their cores is below the sum of their
dilation radii (paper, "Mechanics of Simulation"; docs/physics.md, "Contact
detection"). Each function returns the closest point on each core; the
caller forms normal, overlap and contact point. Lengths in m, angles in rad.

Instead of the paper's iterative elastic band, the same fixed point to
1e-12 rad, by these methods:
- point to disk: closed form (project to the plane, clamp to the rim);
- disk to disk: if the closest points have positive distance and the disks
  are not parallel, one of them lies on a rim (two interior points would need
  a segment normal to both faces). So the distance is the smaller of
  min_theta dist(rim_A(theta), disk B) and the same with A and B swapped.
  A closed form (rim_over_face) gives it when one disk lies on one side of
  the other's plane with its nearest rim point over the other's face; that
  side then needs no rim search (and the other side neither: its value
  cannot be smaller). Otherwise each 1-D minimum is located by sampling the
  rim (or, proven equivalent by a ball bound, only the arc facing the other
  disk: rim_window) and refined by safeguarded Newton on the exact
  derivatives g' = 2 (p - P_B(p)) . dp/dtheta and g''. When A's minimum is
  also a fixed point of the projections back onto A, it is the closest pair
  of the two (convex) disks and B's rim is not searched. A pair's warm
  start (the rim direction of its last closest point) is searched first.
  The tests compare it with a reference evaluation (both rims always,
  Illinois false position, tests/geometry_reference.py): the same minimum
  to 1e-13 rad (tests/test_geometry_disk_disk.py);
- parallel (or nearly, angle < par_tol) disks whose faces overlap: a whole
  region is closest; the contact point is put at the middle of the lens where
  the projected faces overlap (no spurious torque, no dependence on a guess).
- disk to segment: the distance to a convex set is convex along a line, so
  the minimum over the segment parameter is bracketed by the slopes at the
  ends and refined by safeguarded Newton on the exact derivatives; a
  segment lying parallel over a face uses the middle of the covered
  interval (as the closest pair too, where the minimum is flat).
- segment to segment and to plane: closed forms (parallel: middle of overlap).

Modules: primitives (single cores, disk-segment, segment-segment, planes),
rim (the rim searches of a disk pair), warm (the warm search and the
fixed-point certificate), disk_disk (the disk pair), dispatch (by body kind).
The names are re-exported here; a tuning constant (WARM_ITERS, ...) is read
by the kernels from its own module when they compile.
"""
from .disk_disk import closed_forms, disk_disk, disk_disk_warm, face_lens, nearer_side
from .dispatch import body_body, body_plane, body_static_segment
from .primitives import (EDGE_FRAC, SEG_ITERS, SMALL_TURN, _disk_residual, _newton_bracket_step, _refine_segment,
                         _seg_eval2, _seg_slope, disk_plane, disk_segment, on_rim, perpendicular_basis, point_disk,
                         segment_ends, segment_plane, segment_segment, turn_to, vec2, vec3)
from .rim import (RIM_ITERS, RIM_SAMPLES, _refine_rim, _rim_eval, _rim_eval2, rim_direction, rim_over_face, rim_scan,
                  rim_window)
from .warm import (FIXED_POINT_TOL, WARM_CERTIFY_STEP, WARM_FLAT, WARM_FLAT_PROBE, WARM_ITERS, WARM_STEP_TOL,
                   _certified_rim_point, _flat_probe, has_warm, is_fixed_point, rim_warm, rim_warm_flat, warm_none)

__all__ = ["closed_forms", "disk_disk", "disk_disk_warm", "face_lens", "nearer_side", "body_body", "body_plane",
           "body_static_segment",
           "EDGE_FRAC", "SEG_ITERS", "SMALL_TURN", "_disk_residual", "_newton_bracket_step", "_refine_segment",
           "_seg_eval2", "_seg_slope", "disk_plane", "disk_segment", "on_rim", "perpendicular_basis", "point_disk",
           "segment_ends", "segment_plane", "segment_segment", "turn_to", "vec2", "vec3", "RIM_ITERS", "RIM_SAMPLES",
           "_refine_rim", "_rim_eval", "_rim_eval2", "rim_direction", "rim_over_face", "rim_scan", "rim_window",
           "FIXED_POINT_TOL", "WARM_CERTIFY_STEP", "WARM_FLAT", "WARM_FLAT_PROBE", "WARM_ITERS", "WARM_STEP_TOL",
           "_certified_rim_point", "_flat_probe", "has_warm", "is_fixed_point", "rim_warm", "rim_warm_flat",
           "warm_none"]
