"""Floe sizes: the size distribution of a scene's floes (the `[ice]` table
of a scene file) as a few shape classes (docs/physics.md, "Floe sizes").

A floe is a dilated disk of diameter d = 2 (R1 + R2) and thickness
h = 2 R2 [m]. `ice.distribution` sets the floes' (d, h):

    "uniform"          every floe ice.diameter x ice.thickness (the default; the paper's simulations)
    "quantiles"        diameters through ice.d15, d50, d85; thicknesses log-normal with the mean
                       ice.thickness and the coefficient of variation ice.thickness_cv
    "sizes"            the classes ice.sizes = [[d, h], ...], drawn with the probabilities ice.weights
    "crrel_model_ice"  "quantiles" with Table 1's model ice: D15/D50/D85 = 75/135/185 mm, mean
                       thickness 15 mm, thickness CV 0.05 (assumed: the paper says "fairly uniform")
    "missouri_river"   "quantiles" with Table 1's Missouri River ice: 1/3/7 m, 0.25 m, CV 0.05 in a
                       scene of length_scale 25 (the river), 40/120/280 mm and 10 mm at length_scale 1

A preset's sizes are stated at its own length scale (`at_scale`: 1 for the
model ice, 25 for the river's) and multiplied by length_scale / at_scale,
so a scene of length_scale 25 (the flume's prototype) gets the river's ice
as measured and one of length_scale 1 gets it at the flume's 1:25.

The diameter fit is a two-piece log-normal: ln d = ln D50 + z s, z a
standard normal deviate, with s = s_lo = ln(D50/D15)/z85 below the median
and s = s_hi = ln(D85/D50)/z85 above it (z85 = 1.0364, the normal 85 %
quantile). It passes through all three quantiles; a log-normal with one
sigma cannot where ln D50 - ln D15 differs from ln D85 - ln D50 (Table 1's
model ice: 0.588 against 0.315). The thickness is log-normal with
sigma^2 = ln(1 + cv^2) and median mean / sqrt(1 + cv^2).

Each fit is clipped to [Q15 / 2, 2 Q85] (Q15, Q85 its 15 % and 85 %
quantiles) and quantised into equal-probability classes over what is left,
each class at its quantile mid-point: `ice.classes` diameters times
`ice.thickness_classes` thicknesses, every pairing equally likely (d and h
independent). A class is one buoyancy table (a table per distinct
(R1, R2), engine/fields.py), so the classes bound the tables' memory and
build time whatever the number of floes.

Each floe of the pool draws its class from a stream of its own, seeded by
the scene seed (`draw_classes`): the size draws take no numbers from the
stream of the flume's other draws (prefill jitter, feed positions, probes),
and "uniform" draws nothing.

Froude scaling (ticeboom.flume.scaling): the size keys are lengths and scale as
such; a preset's sizes, fixed in the code, scale with the scene's
`length_scale`.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from ..errors import SceneError

Z85 = NormalDist().inv_cdf(0.85)          # 1.0364: the normal 85 % quantile
SIZE_STREAM = 0x51_2E5                    # the size draws' own random stream (with the scene seed)
MAX_CLASSES = 64                          # shape classes (buoyancy tables) at most
DISTRIBUTIONS = ("uniform", "quantiles", "sizes", "crrel_model_ice", "missouri_river")
# Table 1 of the paper; the thickness CV is assumed (docs/physics.md, "Parameters the paper does not give")
# at_scale: the scene length_scale at which these sizes hold (the model ice in the flume, the river's
# ice at the flume's prototype scale 1:25)
PRESETS = {"crrel_model_ice": dict(d15=0.075, d50=0.135, d85=0.185, thickness=0.015, thickness_cv=0.05,
                                   at_scale=1.0),
           "missouri_river": dict(d15=1.0, d50=3.0, d85=7.0, thickness=0.25, thickness_cv=0.05, at_scale=25.0)}
# the [ice] keys each distribution reads (max_floes and distribution always)
KEYS = {"uniform": ("diameter", "thickness"),
        "quantiles": ("d15", "d50", "d85", "thickness", "thickness_cv", "classes", "thickness_classes"),
        "sizes": ("sizes", "weights"),
        "crrel_model_ice": ("classes", "thickness_classes"),
        "missouri_river": ("classes", "thickness_classes")}
ALWAYS = ("distribution", "max_floes")


@dataclass(frozen=True)
class TwoPieceLogNormal:
    """ln x = ln median + z s, s = s_lo for z < 0 and s_hi for z >= 0
    (x [m]; s [-]). s_lo = s_hi is a log-normal; both 0: every x the median."""
    median: float
    s_lo: float
    s_hi: float

    @classmethod
    def through(cls, q15: float, q50: float, q85: float) -> "TwoPieceLogNormal":
        """The fit through the 15, 50 and 85 % quantiles (q15 < q50 < q85)."""
        return cls(q50, math.log(q50 / q15) / Z85, math.log(q85 / q50) / Z85)

    @classmethod
    def of_mean(cls, mean: float, cv: float) -> "TwoPieceLogNormal":
        """The log-normal of this mean and coefficient of variation cv >= 0."""
        s = math.sqrt(math.log1p(cv * cv))
        return cls(mean / math.sqrt(1.0 + cv * cv), s, s)

    def quantile(self, p: float) -> float:
        z = NormalDist().inv_cdf(p)
        return self.median * math.exp(z * (self.s_lo if z < 0 else self.s_hi))

    def cdf(self, x: float) -> float:
        r = math.log(x / self.median)
        s = self.s_lo if r < 0 else self.s_hi
        return NormalDist().cdf(r / s) if s > 0 else float(r >= 0)

    def classes(self, n: int) -> np.ndarray:
        """n equal-probability classes of the fit clipped to [Q15 / 2, 2 Q85],
        each at its quantile mid-point, smallest first [m]."""
        if self.s_lo == self.s_hi == 0:
            return np.full(n, self.median)
        lo = self.cdf(0.5 * self.quantile(0.15))
        hi = self.cdf(2.0 * self.quantile(0.85))
        return np.array([self.quantile(lo + (k + 0.5) * (hi - lo) / n) for k in range(n)])


@dataclass(frozen=True)
class FloeSizes:
    """The shape classes of a scene's floes: class k is a floe of diameter
    d[k] and thickness h[k] [m], drawn with probability p[k]."""
    distribution: str
    d: np.ndarray
    h: np.ndarray
    p: np.ndarray

    @property
    def R1(self) -> np.ndarray:
        """Core radii [m] of the classes."""
        return 0.5 * self.d - 0.5 * self.h

    @property
    def R2(self) -> np.ndarray:
        """Half-thicknesses [m] of the classes."""
        return 0.5 * self.h

    def draw_classes(self, n: int, seed: int) -> np.ndarray:
        """The class of each of n floes (int (n,)), from the size stream of
        `seed`; one class: all 0, nothing drawn."""
        if len(self.p) == 1:
            return np.zeros(n, int)
        return np.random.default_rng([SIZE_STREAM, seed]).choice(len(self.p), size=n, p=self.p)

    def report(self, pool: np.ndarray, fed: np.ndarray) -> dict:
        """For summary.json: the distribution and each class's d_m, h_m,
        probability, floes in the pool and floes fed (counts per class)."""
        pool = np.bincount(pool, minlength=len(self.p))
        fed = np.bincount(fed, minlength=len(self.p))
        return dict(distribution=self.distribution, classes=[
            dict(d_m=float(d), h_m=float(h), probability=float(p), pool=int(a), fed=int(b))
            for d, h, p, a, b in zip(self.d, self.h, self.p, pool, fed)])


def floe_sizes(ice, length_scale: float = 1.0) -> FloeSizes:
    """The shape classes of an `[ice]` table (scenefile.Ice, validated) of a
    scene of this length_scale (a preset's sizes are multiplied by
    length_scale / its at_scale)."""
    name = ice.distribution
    if name == "uniform":
        return FloeSizes(name, np.array([ice.diameter]), np.array([ice.thickness]), np.ones(1))
    if name == "sizes":
        dh = np.array(ice.sizes, float).reshape(-1, 2)
        w = np.array(ice.weights, float) if ice.weights else np.ones(len(dh))
        return FloeSizes(name, dh[:, 0], dh[:, 1], w / w.sum())
    v = PRESETS.get(name)
    if v is not None:
        ls = length_scale / v["at_scale"]
    else:
        v, ls = dict(d15=ice.d15, d50=ice.d50, d85=ice.d85, thickness=ice.thickness, thickness_cv=ice.thickness_cv), 1.0
    d = TwoPieceLogNormal.through(v["d15"] * ls, v["d50"] * ls, v["d85"] * ls).classes(ice.classes)
    h = TwoPieceLogNormal.of_mean(v["thickness"] * ls, v["thickness_cv"]).classes(ice.thickness_classes)
    n = len(d) * len(h)
    return FloeSizes(name, np.repeat(d, len(h)), np.tile(h, len(d)), np.full(n, 1.0 / n))


def check_ice(ice, source=None, length_scale: float = 1.0):
    """Validate the size keys of an `[ice]` table (scenefile.Ice) of a scene
    of this length_scale against each other and return its FloeSizes. A key
    away from its default (a length's default times length_scale) that the
    distribution does not read is refused. SceneError names the key, its
    value and what is allowed."""
    name = ice.distribution
    stated = {f.name for f in dataclasses.fields(ice) if not _at_default(f, getattr(ice, f.name), length_scale)}
    for k in sorted(stated):
        if k not in KEYS[name] + ALWAYS:
            users = [n for n in DISTRIBUTIONS if k in KEYS[n]]
            raise SceneError(f"ice.{k}", getattr(ice, k), f"not read with distribution = {name!r} (only with "
                             + " or ".join(repr(u) for u in users) + ")", source)
    if name == "quantiles":
        for k in ("d15", "d50", "d85"):
            if k not in stated:
                raise SceneError(f"ice.{k}", getattr(ice, k), "> 0 m: distribution = 'quantiles' needs d15, d50 "
                                 "and d85", source)
        if not ice.d15 < ice.d50:
            raise SceneError("ice.d15", ice.d15, f"< ice.d50 = {ice.d50} (the quantiles rise: d15 < d50 < d85)",
                             source)
        if not ice.d50 < ice.d85:
            raise SceneError("ice.d85", ice.d85, f"> ice.d50 = {ice.d50} (the quantiles rise: d15 < d50 < d85)",
                             source)
    if name == "sizes":
        _check_sizes(ice, source)
    if name in ("quantiles", "crrel_model_ice", "missouri_river") and ice.classes * ice.thickness_classes > MAX_CLASSES:
        raise SceneError("ice.classes", ice.classes, f"at most {MAX_CLASSES} shape classes in all: classes x "
                         f"thickness_classes = {ice.classes} x {ice.thickness_classes}", source)
    fs = floe_sizes(ice, length_scale)
    k = int(np.argmax(fs.h - fs.d))
    if not fs.h[k] < fs.d[k]:
        key = "ice.thickness" if name != "sizes" else "ice.sizes"
        raise SceneError(key, getattr(ice, key[4:]), f"floes thinner than they are wide: the class d = "
                         f"{fs.d[k]:.4g} m, h = {fs.h[k]:.4g} m is not", source)
    return fs


def _at_default(f, value, length_scale: float) -> bool:
    """Is value field f's default? A length's (diameter, thickness) counts as
    at its default unscaled (the key not written) or scaled by length_scale
    (as `ticeboom scale` writes it)."""
    if f.name in ("diameter", "thickness"):
        return any(math.isclose(value, f.default * k, rel_tol=1e-9) for k in (1.0, length_scale))
    return value == f.default


def _check_sizes(ice, source):
    rows = ice.sizes
    ok = 1 <= len(rows) <= MAX_CLASSES and all(
        isinstance(r, (list, tuple)) and len(r) == 2 and all(_positive_number(v) for v in r) for r in rows)
    if not ok:
        raise SceneError("ice.sizes", list(rows), f"1 to {MAX_CLASSES} pairs [d, h] of numbers > 0 (m)", source)
    w = ice.weights
    if w and (len(w) != len(rows) or not all(_positive_number(v) for v in w)):
        raise SceneError("ice.weights", list(w), f"{len(rows)} numbers > 0, one for each of ice.sizes "
                         "(or none: equal weights)", source)


def _positive_number(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and v > 0
