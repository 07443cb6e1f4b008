"""References shared by the buoyancy table tests (tests/test_buoyancy_floes.py,
tests/test_buoyancy_capsules.py): the spherical cap and the test of
exponential convergence."""
import math

import numpy as np


def cap(R, zc):
    """Spherical cap below z = 0 of a sphere of radius R centred at height zc:
    height h = R - zc, volume pi h^2 (3R - h)/3, centroid at distance
    3 (2R - h)^2 / (4 (3R - h)) below the centre."""
    h = R - zc
    return math.pi * h ** 2 * (3 * R - h) / 3, 3 * (2 * R - h) ** 2 / (4 * (3 * R - h))


def assert_exponential(ns, err, floor=1e-13):
    """Error falls by >= 50x per 4 extra nodes until round-off, and the fitted
    log10(err) ~ -k n has k > 0.5 (exponential, i.e. faster than any power)."""
    for a, b in zip(err[:-1], err[1:]):
        if a > floor:
            assert b < a / 50, err
    m = err > floor
    k = -np.polyfit(np.asarray(ns)[m], np.log10(err[m]), 1)[0]
    assert k > 0.5, (k, err)
    return k
