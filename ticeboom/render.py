"""Offscreen pictures of a run: PNG frames and an MP4 movie from run.h5, and
a VTK export (ParaView) of the snapshots.

Everything is SI: lengths [m], times [s], speeds [m/s], forces [N]. The
channel frame is the run's: x downstream, y across in [0, width], z up,
water surface z = 0, bed z = -depth.

Bodies are drawn as their true shapes, one template mesh per body size
placed at every body by glyphing (not one actor per body):

    floe   dilated disk: a disk of radius R1 swept by a sphere of radius R2
           (outer radius R1 + R2, thickness 2 R2), axis = body +z
    log    capsule: a segment of half-length R1 along body +z swept by a
           sphere of radius R2

Views (`render_run(view=...)`):

    fig3   oblique perspective like the paper's Fig. 3: from above one bank,
           looking across the channel and a little downstream, so that the
           boom is at the left of the picture. Since x, y, z is right-handed
           with z up, that camera stands beyond the far bank y = width:
           the wall on the camera's side (y = width) and its roughness
           cylinders are cut away, the other wall (y = 0) is a translucent
           grey plane. Default x window: boom_x - 12 m .. boom_x + 1 m.
    plan   orthographic, from above, x to the right and y up; whole channel
           by default.
    side   orthographic elevation from the y < 0 side (x to the right,
           wall y = 0 cut away); default x window as fig3.

The wall cut away is always the one on the camera's side (a camera with
y < width / 2 and outside the channel cuts y = 0; one beyond y = width cuts
y = width; a camera above the channel cuts none), so a `camera=` override
from either bank gives a sensible picture.

Rendering never needs a display: the VTK window class is chosen before the
first window is made (EGL when there is no DISPLAY, OSMesa when only that
is installed) unless VTK_DEFAULT_OPENGL_WINDOW is already set.
"""
from __future__ import annotations

import ctypes.util
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import h5py
import numpy as np

from .errors import SceneError
from .output import open_run

VIEWS = ("fig3", "plan", "side")
QUANTITIES = {            # color_by: (scalar bar title, colour map)
    "height": ("height of centre z [m]", "viridis"),
    "speed": ("speed [m/s]", "plasma"),
    "load": ("contact load [N]", "inferno"),
}
BACKGROUND = "white"
WATER = dict(color="#1f6fd6", opacity=0.35)
WALL = dict(color="#9a9a9a", opacity=0.30)
BED = dict(color="#e8e2d4", opacity=1.0)
CYLINDER = dict(color="#8c8c8c")
LOG = dict(color="#8b5a2b")
FIG3_UPSTREAM, FIG3_DOWNSTREAM = 12.0, 1.0     # default fig3 / side x window around boom_x [m]
FIG3_AZIMUTH, FIG3_ELEVATION = 35.0, 30.0      # fig3 camera: upstream of across-channel, above water [deg]
MAX_SIZE = 8192                                # largest frame side [pixels]


# ----------------------------------------------------------------------------- offscreen VTK

def _choose_offscreen_backend() -> None:
    """Pick a VTK render window that needs no X server (before any window exists)."""
    if os.environ.get("VTK_DEFAULT_OPENGL_WINDOW") or os.environ.get("DISPLAY"):
        return
    if ctypes.util.find_library("EGL"):
        os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkEGLRenderWindow"
    elif ctypes.util.find_library("OSMesa"):
        os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkOSOpenGLRenderWindow"


def _pyvista():
    """pyvista, imported lazily (it is slow to import), set up for offscreen use."""
    _choose_offscreen_backend()
    import pyvista as pv
    pv.OFF_SCREEN = True
    return pv


# ----------------------------------------------------------------------------- reading run.h5

@dataclass
class Scene:
    """Static data of a run (/scene). Lengths [m]."""
    length: float
    width: float
    depth: float
    boom_x: float
    barrier_x: float
    walls: str
    body_kind: np.ndarray       # (n,) 0 floe disk, 1 log segment
    R1: np.ndarray              # (n,) disk core radius / log core half-length
    R2: np.ndarray              # (n,) disk half-thickness / log radius
    floe_index: np.ndarray
    boom_index: np.ndarray
    plane_point: np.ndarray     # (p, 3)
    plane_normal: np.ndarray    # (p, 3)
    seg_a: np.ndarray           # (s, 3) static cylinder axis ends
    seg_b: np.ndarray
    seg_radius: np.ndarray      # (s,)
    static_names: list[str]


@dataclass
class Snapshot:
    """One /snapshots/NNNNN group. axis: rotated body +z (disk normal / log axis)."""
    name: str                   # "snapshots/00030"
    number: int                 # 30
    time: float                 # [s]
    phase: int
    label: str
    x: np.ndarray               # (n, 3) centres [m]
    v: np.ndarray               # (n, 3) [m/s]
    axis: np.ndarray            # (n, 3) unit vectors
    active: np.ndarray          # (n,) bool
    load: np.ndarray | None     # (n,) sum of contact force magnitudes [N]; None without contacts/


def run_h5_path(run_dir_or_h5) -> Path:
    """DIR/run.h5 or the given .h5 file; SceneError if it does not exist."""
    p = Path(run_dir_or_h5)
    h5 = p / "run.h5" if p.is_dir() else p
    if not h5.is_file():
        raise SceneError("run", str(run_dir_or_h5), "a run directory holding run.h5, or a run.h5 file")
    return h5


def _strings(a) -> list[str]:
    return [s.decode() if isinstance(s, bytes) else str(s) for s in a]


def read_scene(f: h5py.File) -> Scene:
    g = f["scene"]
    a = g.attrs
    arr = lambda k, shape: g[k][()] if k in g else np.zeros(shape)  # noqa: E731
    return Scene(length=float(a["length"]), width=float(a["width"]), depth=float(a["depth"]),
                 boom_x=float(a.get("boom_x", a["length"])), barrier_x=float(a.get("barrier_x", 0.0)),
                 walls=str(a.get("walls", "smooth")), body_kind=g["body_kind"][()].astype(int),
                 R1=g["R1"][()].astype(float), R2=g["R2"][()].astype(float),
                 floe_index=arr("floe_index", (0,)).astype(int), boom_index=arr("boom_index", (0,)).astype(int),
                 plane_point=arr("plane_point", (0, 3)), plane_normal=arr("plane_normal", (0, 3)),
                 seg_a=arr("seg_a", (0, 3)).reshape(-1, 3), seg_b=arr("seg_b", (0, 3)).reshape(-1, 3),
                 seg_radius=arr("seg_radius", (0,)).reshape(-1),
                 static_names=_strings(g["static_names"][()]) if "static_names" in g else [])


def rotate_z(q: np.ndarray) -> np.ndarray:
    """World direction of body +z for unit quaternions q (n, 4) = (w, x, y, z)."""
    w, x, y, z = np.asarray(q, float).T
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)


def contact_load(contacts: h5py.Group, n: int) -> np.ndarray:
    """Per body: sum of |pair_force| over its body-body contacts (as i or j)
    plus |static_force| over its wall/bed/cylinder contacts [N]."""
    load = np.zeros(n)
    mag = np.linalg.norm(contacts["pair_force"][()].reshape(-1, 3), axis=1)
    np.add.at(load, contacts["pair_i"][()].astype(int), mag)
    np.add.at(load, contacts["pair_j"][()].astype(int), mag)
    if "static_body" in contacts and "static_force" in contacts:
        np.add.at(load, contacts["static_body"][()].astype(int),
                  np.linalg.norm(contacts["static_force"][()].reshape(-1, 3), axis=1))
    return load


def read_snapshot(f: h5py.File, name: str, with_load: bool = True) -> Snapshot:
    g = f[name]
    x = g["x"][()].astype(float)
    load = contact_load(g["contacts"], len(x)) if with_load and "contacts" in g else None
    return Snapshot(name=name, number=int(name.rsplit("/", 1)[-1]), time=float(g.attrs["time"]),
                    phase=int(g.attrs.get("phase", 0)), label=str(g.attrs.get("label", "")),
                    x=x, v=g["v"][()].astype(float), axis=rotate_z(g["q"][()]),
                    active=g["active"][()].astype(bool), load=load)


def select_snapshots(f: h5py.File, t_range=None, every: int = 1, labels=None) -> list[str]:
    """Snapshot group names, in order, with label in labels, time in t_range
    (t0, t1) [s] inclusive, then every `every`-th; SceneError when none is left."""
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise SceneError("every", every, "an integer >= 1")
    snaps = [(f"snapshots/{k}", float(f["snapshots"][k].attrs["time"]), str(f["snapshots"][k].attrs["label"]))
             for k in sorted(f["snapshots"])] if "snapshots" in f else []
    if not snaps:
        raise SceneError("snapshots", 0, "a run.h5 with at least one snapshot")
    if labels is not None:
        labels = {labels} if isinstance(labels, str) else set(labels)
        snaps = [s for s in snaps if s[2] in labels]
        if not snaps:
            raise SceneError("labels", sorted(labels), f"labels present in the run: {_labels(f)}")
    if t_range is not None:
        try:
            t0, t1 = (float(t) for t in t_range)
        except (TypeError, ValueError):
            raise SceneError("t_range", t_range, "a pair (t0, t1) of times [s]") from None
        eps = 1e-9 * max(1.0, abs(t1))
        chosen = [s for s in snaps if t0 - eps <= s[1] <= t1 + eps]
        if not chosen:
            raise SceneError("t_range", t_range,
                             f"a range holding a snapshot: snapshots from t = {snaps[0][1]:g} s to {snaps[-1][1]:g} s")
        snaps = chosen
    return [s[0] for s in snaps[::every]]


def _labels(f) -> list[str]:
    return sorted({str(f["snapshots"][k].attrs["label"]) for k in f["snapshots"]})


# ----------------------------------------------------------------------------- template meshes

def _revolve(r: np.ndarray, z: np.ndarray, n_theta: int):
    """Closed surface of revolution about z of the profile (r, z) [m], which runs
    from a pole (r = 0) to a pole; returned with its axis along +x, because
    vtkGlyph3D turns a glyph's x axis onto the orientation vector."""
    pv = _pyvista()
    inner = np.arange(1, len(r) - 1)
    th = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    ring = np.stack([np.outer(r[inner], np.cos(th)), np.outer(r[inner], np.sin(th)),
                     np.repeat(z[inner, None], n_theta, axis=1)], axis=-1).reshape(-1, 3)
    pts = np.vstack([[0.0, 0.0, z[0]], ring, [0.0, 0.0, z[-1]]])
    nr, last = len(inner), 1 + len(inner) * n_theta
    k = np.arange(n_theta)
    k1 = (k + 1) % n_theta
    tris = [np.stack([np.zeros(n_theta, int), 1 + k1, 1 + k], axis=1)]
    for i in range(nr - 1):
        a, b = 1 + i * n_theta, 1 + (i + 1) * n_theta
        tris += [np.stack([a + k, a + k1, b + k1], axis=1), np.stack([a + k, b + k1, b + k], axis=1)]
    a = 1 + (nr - 1) * n_theta
    tris.append(np.stack([a + k, a + k1, np.full(n_theta, last)], axis=1))
    tris = np.vstack(tris)
    faces = np.hstack([np.full((len(tris), 1), 3), tris]).ravel()
    mesh = pv.PolyData(pts, faces).rotate_y(90.0)       # axis z -> x
    return mesh.compute_normals(auto_orient_normals=True, split_vertices=False)


def _arc(cx, cz, radius, a0, a1, n):
    a = np.linspace(a0, a1, n)
    return cx + radius * np.cos(a), cz + radius * np.sin(a)


@lru_cache(maxsize=64)
def disk_template(R1: float, R2: float, n_theta: int = 16, n_arc: int = 5):
    """Dilated disk, axis along +x (see _revolve): flat faces of radius R1 at
    +-R2 and a half-torus rim of tube radius R2 [m]. R1 = 0 gives a sphere."""
    ar, az = _arc(R1, 0.0, R2, np.pi / 2, -np.pi / 2, n_arc)
    if R1 > 0:
        r = np.concatenate([[0.0], ar, [0.0]])
        z = np.concatenate([[R2], az, [-R2]])
    else:
        r, z = ar, az
    return _revolve(r, z, n_theta)


@lru_cache(maxsize=64)
def capsule_template(R1: float, R2: float, n_theta: int = 12, n_arc: int = 4):
    """Capsule along +x: a segment of half-length R1 swept by a sphere of radius R2 [m]."""
    r1, z1 = _arc(0.0, R1, R2, np.pi / 2, 0.0, n_arc)
    r2, z2 = _arc(0.0, -R1, R2, 0.0, -np.pi / 2, n_arc)
    return _revolve(np.concatenate([r1, r2]), np.concatenate([z1, z2]), n_theta)


def _size_groups(R1: np.ndarray, R2: np.ndarray, rel: float = 0.01):
    """Bodies grouped by size (R1, R2 equal within `rel`): [((R1, R2), indices)].
    One template per group; the group's median size is used."""
    key = np.stack([np.round(np.log(np.maximum(R, 1e-9)) / np.log1p(rel)) for R in (R1, R2)], axis=1)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    out = []
    for g in range(inv.max() + 1 if len(inv) else 0):
        idx = np.nonzero(inv == g)[0]
        out.append(((float(np.median(R1[idx])), float(np.median(R2[idx]))), idx))
    return out


def glyph_mesh(centres, axes, R1, R2, template, point_data: dict | None = None):
    """One PolyData of all bodies: template(R1, R2) placed at each centre [m]
    with its axis along axes (n, 3). point_data arrays (n,) are carried to
    every glyph vertex (for colouring). None when there are no bodies."""
    pv = _pyvista()
    parts = []
    for (r1, r2), idx in _size_groups(np.asarray(R1, float), np.asarray(R2, float)):
        pts = pv.PolyData(np.asarray(centres, float)[idx])
        pts["axis"] = np.asarray(axes, float)[idx]
        for k, val in (point_data or {}).items():
            pts[k] = np.asarray(val)[idx]
        parts.append(pts.glyph(orient="axis", scale=False, geom=template(r1, r2)))
    if not parts:
        return None
    return parts[0].append_polydata(*parts[1:]) if len(parts) > 1 else parts[0]


# ----------------------------------------------------------------------------- cameras

@dataclass
class Camera:
    """A view: position, focal_point, up (world, [m]); parallel (orthographic)
    with parallel_scale = half the picture height [m]; view_angle = vertical
    angle of a perspective view [deg]; x_window (x0, x1) [m]: the part of the
    channel drawn (bodies with centres outside it are left out)."""
    position: tuple
    focal_point: tuple
    up: tuple
    x_window: tuple
    parallel: bool = False
    parallel_scale: float = 1.0
    view_angle: float = 30.0


def default_x_window(view: str, scene: Scene) -> tuple[float, float]:
    if view == "plan":
        return (0.0, scene.length)
    return (max(0.0, scene.boom_x - FIG3_UPSTREAM), min(scene.length, scene.boom_x + FIG3_DOWNSTREAM))


def _basis(position, focal, up):
    f = np.asarray(focal, float) - np.asarray(position, float)
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    return r, np.cross(r, f), f


def _fit_distance(direction, focal, corners, view_angle, aspect, up=(0, 0, 1), margin=1.04):
    """Distance from focal along direction (unit, focal -> camera) at which a
    perspective camera sees all corners."""
    r, u, f = _basis(np.asarray(focal) + direction, focal, up)
    d = corners - np.asarray(focal)
    tv = np.tan(np.radians(view_angle) / 2)
    th = tv * aspect
    w = d @ f                                      # depth beyond the focal point
    need = np.maximum(np.abs(d @ r) * margin / th, np.abs(d @ u) * margin / tv) - w
    return float(need.max())


def view_camera(view: str, scene: Scene, size=(1280, 720), x_window=None) -> Camera:
    """The default camera of a view, framing x_window (x0, x1) [m]."""
    _check_view(view)
    x0, x1 = x_window if x_window is not None else default_x_window(view, scene)
    W, D = scene.width, scene.depth
    aspect = size[0] / size[1]
    xc, top = 0.5 * (x0 + x1), 0.3 * D
    if view == "plan":
        ps = 1.04 * max(0.5 * W, 0.5 * (x1 - x0) / aspect)
        return Camera((xc, 0.5 * W, 10 * (x1 - x0 + W)), (xc, 0.5 * W, 0.0), (0.0, 1.0, 0.0), (x0, x1),
                      parallel=True, parallel_scale=ps)
    if view == "side":
        ps = 1.04 * max(0.5 * (D + top), 0.5 * (x1 - x0) / aspect)
        zc = 0.5 * (top - D)
        return Camera((xc, -10 * (x1 - x0 + W), zc), (xc, 0.5 * W, zc), (0.0, 0.0, 1.0), (x0, x1),
                      parallel=True, parallel_scale=ps)
    # fig3: camera beyond y = width, above the water, a little upstream of the focal point
    focal = np.array([xc - 0.05 * (x1 - x0), 0.45 * W, -0.25 * D])
    az, el = np.radians(FIG3_AZIMUTH), np.radians(FIG3_ELEVATION)
    direction = np.array([-np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])
    corners = np.array([[x, y, z] for x in (x0, x1) for y in (0.0, W) for z in (-D, 0.0)])
    dist = _fit_distance(direction, focal, corners, 30.0, aspect)
    return Camera(tuple(focal + dist * direction), tuple(focal), (0.0, 0.0, 1.0), (x0, x1))


def _camera_from(user, view, scene, size, x_window) -> Camera:
    """Default camera, with the fields given in `user` (a Camera or a dict with
    keys of Camera) replacing the defaults."""
    cam = view_camera(view, scene, size, x_window)
    if user is None:
        return cam
    if isinstance(user, Camera):
        return user
    if not isinstance(user, dict) or not set(user) <= set(Camera.__dataclass_fields__):
        raise SceneError("camera", user, f"a dict with keys among {sorted(Camera.__dataclass_fields__)}")
    fields = {k: tuple(float(c) for c in v) if k in ("position", "focal_point", "up", "x_window") else v
              for k, v in user.items()}
    return replace(cam, **fields)


def project(camera: Camera, size, points) -> np.ndarray:
    """Pixel (column, row from the top) of world points (m, 3) [m] in a frame
    of size (width, height) drawn with camera."""
    W, H = size
    r, u, f = _basis(camera.position, camera.focal_point, camera.up)
    d = np.atleast_2d(points) - np.asarray(camera.position, float)
    xc, yc, zc = d @ r, d @ u, d @ f
    if camera.parallel:
        ny, nx = yc / camera.parallel_scale, xc / (camera.parallel_scale * W / H)
    else:
        t = np.tan(np.radians(camera.view_angle) / 2)
        ny, nx = yc / (zc * t), xc / (zc * t * W / H)
    return np.stack([(nx + 1) * W / 2, (1 - ny) * H / 2], axis=1)


def _cut_side(camera: Camera, scene: Scene) -> str | None:
    """'low' (wall y = 0), 'high' (wall y = width) or None: the wall on the camera's side."""
    y = camera.position[1]
    if y < 0:
        return "low"
    if y > scene.width:
        return "high"
    return None


# ----------------------------------------------------------------------------- static scene

def _quad(p0, du, dv):
    pv = _pyvista()
    p0, du, dv = (np.asarray(a, float) for a in (p0, du, dv))
    return pv.PolyData(np.array([p0, p0 + du, p0 + du + dv, p0 + dv]), np.array([4, 0, 1, 2, 3]))


def _cylinders_in(scene: Scene, x_window, cut: str | None):
    """Indices of static cylinders inside x_window, leaving out the cut side."""
    if not len(scene.seg_radius):
        return np.zeros(0, int)
    mid = 0.5 * (scene.seg_a + scene.seg_b)
    keep = (mid[:, 0] >= x_window[0] - scene.seg_radius) & (mid[:, 0] <= x_window[1] + scene.seg_radius)
    if cut == "low":
        keep &= mid[:, 1] > 0.5 * scene.width
    elif cut == "high":
        keep &= mid[:, 1] < 0.5 * scene.width
    return np.nonzero(keep)[0]


def _cylinder_mesh(scene: Scene, idx):
    pv = _pyvista()
    parts = []
    for r in np.unique(np.round(scene.seg_radius[idx], 9)):
        sel = idx[np.isclose(scene.seg_radius[idx], r)]
        pts = np.empty((2 * len(sel), 3))
        pts[0::2], pts[1::2] = scene.seg_a[sel], scene.seg_b[sel]
        lines = np.hstack([np.full((len(sel), 1), 2), np.arange(2 * len(sel)).reshape(-1, 2)]).ravel()
        parts.append(pv.PolyData(pts, lines=lines).tube(radius=float(r), n_sides=16, capping=True))
    return parts[0].append_polydata(*parts[1:]) if len(parts) > 1 else parts[0] if parts else None


def _wall_top(scene: Scene) -> float:
    top = 0.3 * scene.depth
    if len(scene.seg_b):
        top = max(top, float(np.max(np.maximum(scene.seg_a[:, 2], scene.seg_b[:, 2]))))
    return top


def add_static(plotter, scene: Scene, camera: Camera, show_bed: bool = True) -> None:
    """Water surface, bed, the wall(s) not cut away and the roughness cylinders, within x_window."""
    x0, x1 = camera.x_window
    W, D, dx = scene.width, scene.depth, x1 - x0
    cut, top = _cut_side(camera, scene), _wall_top(scene)
    if show_bed:
        plotter.add_mesh(_quad((x0, 0, -D), (dx, 0, 0), (0, W, 0)), name="bed", **BED)
    for y, side in ((0.0, "low"), (W, "high")):
        if cut != side:
            plotter.add_mesh(_quad((x0, y, -D), (dx, 0, 0), (0, 0, D + top)), name=f"wall_{side}", **WALL)
    idx = _cylinders_in(scene, camera.x_window, cut)
    cyl = _cylinder_mesh(scene, idx) if len(idx) else None
    if cyl is not None:
        plotter.add_mesh(cyl, name="cylinders", smooth_shading=True, **CYLINDER)
    plotter.add_mesh(_quad((x0, 0, 0), (dx, 0, 0), (0, W, 0)), name="water", **WATER)


# ----------------------------------------------------------------------------- bodies

def _in_window(scene: Scene, snap: Snapshot, which: np.ndarray, x_window) -> np.ndarray:
    idx = which[snap.active[which]]
    x = snap.x[idx, 0]
    return idx[(x >= x_window[0]) & (x <= x_window[1])]


def _values(snap: Snapshot, idx: np.ndarray, quantity: str) -> np.ndarray:
    if quantity == "height":
        return snap.x[idx, 2]
    if quantity == "speed":
        return np.linalg.norm(snap.v[idx], axis=1)
    return snap.load[idx]


def _quantity(color_by: str, snap: Snapshot) -> str:
    return "height" if color_by == "load" and snap.load is None else color_by


def colour_limits(f, names, scene: Scene, quantity: str, x_window) -> tuple[float, float]:
    """Colour range over the floes drawn in all selected snapshots: min..max
    for height, 0..99.5th percentile for speed and load."""
    lo, hi = np.inf, -np.inf
    for name in names:
        snap = read_snapshot(f, name, with_load=quantity == "load")
        if quantity == "load" and snap.load is None:
            continue
        vals = _values(snap, _in_window(scene, snap, scene.floe_index, x_window), quantity)
        if len(vals):
            if quantity == "height":
                lo, hi = min(lo, vals.min()), max(hi, vals.max())
            else:
                lo, hi = 0.0, max(hi, float(np.percentile(vals, 99.5)))
    if not np.isfinite(lo) or not np.isfinite(hi):
        return (0.0, 1.0)
    if hi - lo < 1e-12:
        pad = max(abs(hi), 1.0) * 1e-3
        return (lo - pad, hi + pad)
    return (float(lo), float(hi))


def draw_bodies(plotter, scene: Scene, snap: Snapshot, quantity: str, clim, x_window) -> None:
    """Replace the floe and log actors by this snapshot's, colour the floes by quantity."""
    title, cmap = QUANTITIES[quantity]
    for name in list(plotter.scalar_bars.keys()):
        plotter.remove_scalar_bar(name, render=False)
    idx = _in_window(scene, snap, scene.floe_index, x_window)
    floes = glyph_mesh(snap.x[idx], snap.axis[idx], scene.R1[idx], scene.R2[idx], disk_template,
                       {"value": _values(snap, idx, quantity)})
    if floes is None:
        plotter.remove_actor("floes", render=False)
    else:
        actor = plotter.add_mesh(floes, name="floes", scalars="value", cmap=cmap, clim=clim,
                                 show_scalar_bar=False, render=False)
        actor.prop.interpolation = "gouraud"        # with the template's normals: smooth, no recomputing
        plotter.add_scalar_bar(title=title, mapper=actor.mapper, color="black",
                               position_x=0.56, position_y=0.82, width=0.4, height=0.09, n_labels=5,
                               fmt="%.3g", title_font_size=16, label_font_size=14, render=False)
    ib = _in_window(scene, snap, scene.boom_index, x_window)
    logs = glyph_mesh(snap.x[ib], snap.axis[ib], scene.R1[ib], scene.R2[ib], capsule_template)
    if logs is None:
        plotter.remove_actor("logs", render=False)
    else:
        plotter.add_mesh(logs, name="logs", render=False, **LOG).prop.interpolation = "gouraud"
    plotter.add_text(f"t = {snap.time:.2f} s   phase {snap.phase}   {snap.label}   {len(idx)} floes shown",
                     position="upper_left", font_size=11, color="black", name="time", render=False)


# ----------------------------------------------------------------------------- frames and movie

def _check_view(view):
    if view not in VIEWS:
        raise SceneError("view", view, f"one of {', '.join(VIEWS)}")


def _check_size(size, movie) -> tuple[int, int]:
    try:
        w, h = (int(s) for s in size)
        ok = all(float(s) == int(s) for s in size) and 16 <= w <= MAX_SIZE and 16 <= h <= MAX_SIZE
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise SceneError("size", size, f"(width, height) in pixels, integers from 16 to {MAX_SIZE}")
    if movie is not None and (w % 2 or h % 2):
        raise SceneError("size", size, "even width and height for an .mp4 movie (H.264, yuv420p)")
    return w, h


def _new_plotter(size, camera: Camera):
    pv = _pyvista()
    p = pv.Plotter(off_screen=True, window_size=list(size))
    p.set_background(BACKGROUND)
    c = p.camera
    c.position, c.focal_point, c.up = camera.position, camera.focal_point, camera.up
    if camera.parallel:
        p.enable_parallel_projection()
        c.parallel_scale = camera.parallel_scale
    else:
        c.view_angle = camera.view_angle
    return p


def _restore_camera(plotter, camera: Camera):
    """Put the camera back where the view wants it (adding actors must not move
    it) and fit the near/far clipping planes to this frame's actors."""
    plotter.renderer.ResetCameraClippingRange()
    c = plotter.camera
    c.position, c.focal_point, c.up = camera.position, camera.focal_point, camera.up
    if camera.parallel:
        c.parallel_scale = camera.parallel_scale


def render_run(run_dir_or_h5, out_dir=None, view: str = "fig3", color_by: str = "height", t_range=None,
               every: int = 1, size=(1280, 720), movie=None, labels=None, camera=None, x_window=None,
               clim=None, fps: float = 10.0, show_bed: bool = True) -> list[Path]:
    """Draw the selected snapshots of a run offscreen; return the PNG paths.

    run_dir_or_h5: a run directory (holding run.h5) or the run.h5 file.
    out_dir: where frames go, default <run dir>/frames/; frame_NNNNN.png is
        snapshot NNNNN (so a subset overwrites only its own frames).
    view: "fig3", "plan" or "side" (module docstring). color_by: "height"
        (z of centre [m]), "speed" (|v| [m/s]) or "load" (sum of contact
        force magnitudes [N], key snapshots only; snapshots without contacts
        are coloured by height, with one warning).
    t_range: (t0, t1) [s], inclusive. every: keep every n-th selected snapshot.
    labels: a set of snapshot labels ("periodic", "end of phase 1", "end of run").
    size: (width, height) [pixels]. movie: path of an .mp4 written frame by frame
        (fps frames per second).
    x_window: (x0, x1) [m], the part of the channel drawn and framed;
        camera: a Camera or a dict of some of its fields (position, focal_point,
        up, parallel_scale, view_angle, x_window) replacing the view's default.
    clim: (lo, hi) colour range; default from all selected frames.
    Each frame is written as soon as it is drawn; an interrupted render keeps them.
    """
    h5 = run_h5_path(run_dir_or_h5)
    _check_view(view)
    if color_by not in QUANTITIES:
        raise SceneError("color_by", color_by, f"one of {', '.join(QUANTITIES)}")
    size = _check_size(size, movie)
    out = Path(out_dir) if out_dir is not None else h5.parent / "frames"
    with open_run(h5) as f:
        scene = read_scene(f)
        names = select_snapshots(f, t_range, every, labels)
        cam = _camera_from(camera, view, scene, size, x_window)
        out.mkdir(parents=True, exist_ok=True)
        limits, warned = {}, False
        plotter = _new_plotter(size, cam)
        writer = _movie_writer(movie, fps) if movie is not None else None
        written = []
        try:
            add_static(plotter, scene, cam, show_bed)
            for name in names:
                snap = read_snapshot(f, name, with_load=color_by == "load")
                quantity = _quantity(color_by, snap)
                if quantity != color_by and not warned:
                    print(f"ticeboom render: warning: {name} (t = {snap.time:g} s) has no contacts; "
                          "frames without contact data are coloured by height", file=sys.stderr)
                    warned = True
                if quantity not in limits:
                    limits[quantity] = tuple(clim) if clim is not None and quantity == color_by else \
                        colour_limits(f, names, scene, quantity, cam.x_window)
                draw_bodies(plotter, scene, snap, quantity, limits[quantity], cam.x_window)
                _restore_camera(plotter, cam)
                plotter.render()            # the updates above do not render; screenshot() would not either
                path = out / f"frame_{snap.number:05d}.png"
                img = plotter.screenshot(str(path), return_img=True)
                written.append(path)
                if writer is not None:
                    writer.append_data(img)
        finally:
            if writer is not None:
                writer.close()
            plotter.close()
    return written


def _movie_writer(movie, fps):
    import imageio.v2 as imageio
    path = Path(movie)
    path.parent.mkdir(parents=True, exist_ok=True)
    return imageio.get_writer(str(path), format="FFMPEG", mode="I", fps=fps, codec="libx264",
                              pixelformat="yuv420p", macro_block_size=1, quality=8)


# ----------------------------------------------------------------------------- VTK export

def _points(pv, x, arrays: dict):
    mesh = pv.PolyData(np.asarray(x, float).reshape(-1, 3))
    for k, v in arrays.items():
        mesh.point_data[k] = np.asarray(v)
    return mesh


def _plane_quad(point, normal, scene: Scene, top: float):
    """The plane (point, normal) clipped to the channel box [0, length] x
    [0, width] x [-depth, top] [m], as 4 corners (n dominant-axis planes)."""
    n = np.asarray(normal, float)
    ax = int(np.argmax(np.abs(n)))
    lo = np.array([0.0, 0.0, -scene.depth])
    hi = np.array([scene.length, scene.width, top])
    u, w = [a for a in range(3) if a != ax]
    corners = []
    for cu, cw in ((lo[u], lo[w]), (hi[u], lo[w]), (hi[u], hi[w]), (lo[u], hi[w])):
        p = np.zeros(3)
        p[u], p[w] = cu, cw
        p[ax] = point[ax] - (n[u] * (cu - point[u]) + n[w] * (cw - point[w])) / n[ax]
        corners.append(p)
    return np.array(corners)


def walls_mesh(scene: Scene):
    """Static geometry: cylinders as line segments (cell data radius [m]) and the
    planes (walls, bed, inlet, barrier) as quads; cell data static_id indexes
    static_names, kind is 0 for a cylinder, 1 for a plane."""
    pv = _pyvista()
    ns, npl = len(scene.seg_radius), len(scene.plane_point)
    top = _wall_top(scene)
    quads = [_plane_quad(p, n, scene, top) for p, n in zip(scene.plane_point, scene.plane_normal)]
    pts = np.vstack([scene.seg_a, scene.seg_b, *quads]) if ns or npl else np.zeros((0, 3))
    lines = np.hstack([np.full((ns, 1), 2), np.stack([np.arange(ns), ns + np.arange(ns)], axis=1)]).ravel()
    faces = np.hstack([np.full((npl, 1), 4), 2 * ns + np.arange(4 * npl).reshape(-1, 4)]).ravel()
    mesh = pv.PolyData(pts, faces=faces if npl else None, lines=lines if ns else None)
    # VTK cell order: lines before polygons
    mesh.cell_data["radius"] = np.concatenate([scene.seg_radius, np.zeros(npl)])
    mesh.cell_data["static_id"] = np.concatenate([npl + np.arange(ns), np.arange(npl)]).astype(np.int32)
    mesh.cell_data["kind"] = np.concatenate([np.zeros(ns), np.ones(npl)]).astype(np.int32)
    return mesh


def _write_pvd(path: Path, entries) -> None:
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    col = ET.SubElement(root, "Collection")
    for t, file in entries:
        ET.SubElement(col, "DataSet", timestep=repr(float(t)), group="", part="0", file=file)
    ET.indent(root)
    ET.ElementTree(root).write(path, xml_declaration=True, encoding="utf-8")


def export_vtk(run_dir_or_h5, out_dir=None) -> Path:
    """Write the run for ParaView; return the path of run.pvd.

    Per snapshot NNNNN: floes_NNNNN.vtp (points at the active floe centres [m];
    point data: id (body index), normal, velocity [m/s], speed [m/s], R1, R2 [m],
    height [m] and, for key snapshots with contacts, load [N]) and
    boom_NNNNN.vtp (active log centres; axis, velocity, R1 = half-length,
    R2 = radius [m]). Once: walls.vtp (walls_mesh). Collections: run.pvd
    (the floe files, one DataSet per snapshot with its time [s]) and
    boom.pvd (the log files). Default out_dir: <run dir>/vtk/.
    """
    pv = _pyvista()
    h5 = run_h5_path(run_dir_or_h5)
    out = Path(out_dir) if out_dir is not None else h5.parent / "vtk"
    out.mkdir(parents=True, exist_ok=True)
    floe_entries, boom_entries = [], []
    with open_run(h5) as f:
        scene = read_scene(f)
        walls_mesh(scene).save(str(out / "walls.vtp"))
        for name in select_snapshots(f):
            snap = read_snapshot(f, name)
            i = scene.floe_index[snap.active[scene.floe_index]]
            arrays = dict(id=i.astype(np.int32), normal=snap.axis[i], velocity=snap.v[i],
                          speed=np.linalg.norm(snap.v[i], axis=1), R1=scene.R1[i], R2=scene.R2[i],
                          height=snap.x[i, 2])
            if snap.load is not None:
                arrays["load"] = snap.load[i]
            file = f"floes_{snap.number:05d}.vtp"
            _points(pv, snap.x[i], arrays).save(str(out / file))
            floe_entries.append((snap.time, file))
            b = scene.boom_index[snap.active[scene.boom_index]]
            file = f"boom_{snap.number:05d}.vtp"
            _points(pv, snap.x[b], dict(id=b.astype(np.int32), axis=snap.axis[b], velocity=snap.v[b],
                                        R1=scene.R1[b], R2=scene.R2[b])).save(str(out / file))
            boom_entries.append((snap.time, file))
    _write_pvd(out / "run.pvd", floe_entries)
    _write_pvd(out / "boom.pvd", boom_entries)
    return out / "run.pvd"
