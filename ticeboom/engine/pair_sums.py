"""The pair forces and moments on each body, summed in integer fixed point
(fix, pair_sum_scale), so that their sum does not depend on the order of
its terms: in stage 1 (contacts.body_contacts, spheres.sphere_pairs) body i
adds its own pairs' share to body_f_pair[i] and, where j lies in the same
task's range of bodies (all of them in the serial fused step, a team
member's share in the team step), the reaction to body_f_pair[j]
(add_pair_sums); stage 2 gathers the rest from the slots
(motion.gather_forces). So the serial step, the team step on any number of
threads and the parallel step give the same sums bit for bit.
"""
import math

import taichi as ti

PAIR_SUM_TERMS = 256      # pairs summed into one body, far above any packing's touching neighbours


def pair_sum_scale(kn, eta, mu_max, reach_max, lever_max) -> float:
    """The power of two by which pair forces [N] and moments [N m] are
    scaled to i64 for their sums (fix): the largest that keeps a sum of
    PAIR_SUM_TERMS contributions below 2^62 when each is at the bound
    (1 + mu) (k_n reach + eta 100 m/s) [N] times an arm of lever_max [m]
    (overlaps up to the cores touching, a relative speed of twice the
    default speed guard). It depends on the contact law and the bodies'
    sizes only, not on the slots or guards a resumed run may change. For
    the paper's floes and for the bench's spheres (k_n = 2000 N/m,
    eta = 5.15 kg/s, mu up to 1) 2^43: a resolution of 1.1e-13 N, against
    contact forces of 0.1-100 N."""
    fn = kn * reach_max + eta * 100.0
    bound = PAIR_SUM_TERMS * (1.0 + mu_max) * fn * max(1.0, lever_max)
    return 2.0 ** math.floor(62 - math.log2(max(bound, 1e-300)))


@ti.func
def fix(v, scale):
    """A force or moment in the fixed point of the pair sums (i64 per
    component; truncation, so fix(-v) = -fix(v) and a pair's two shares
    cancel exactly)."""
    return ti.cast(v * scale, ti.i64)


@ti.func
def add_pair_sums(s: ti.template(), j, hi, scale, f, m_i, m_j, f_own, t_own):
    """A touching pair's force f and moments m_i, m_j (on i, on j) [N, N m]
    in fixed point: i's share onto (f_own, t_own), returned; the reaction
    onto j's accumulators where j lies in the task's range (j < hi; the
    gather reads the others from the slot)."""
    fk = fix(f, scale)
    f_own += fk
    t_own += fix(m_i, scale)
    if j < hi:                                # j is this task's too, later (scatter: hi = n)
        s.body_f_pair[j] = s.body_f_pair[j] - fk
        s.body_t_pair[j] = s.body_t_pair[j] + fix(m_j, scale)
    return f_own, t_own
