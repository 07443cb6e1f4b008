"""Offscreen pictures of a run: PNG frames and an MP4 movie from run.h5, and
a VTK export (ParaView) of the snapshots.

Everything is SI: lengths [m], times [s], speeds [m/s], forces [N]. The
channel frame is the run's: x downstream, y across in [0, width], z up,
water surface z = 0, bed z = -depth.

Bodies are drawn as their true shapes (floes dilated disks, logs capsules),
one template mesh per body size placed at every body by glyphing; the
meshes are built in ticeboom.io.render_meshes. run.h5 is read through
ticeboom.io.output (read_scene, select_snapshots, read_snapshot).

Views (`render_run(view=...)`):

    fig3   oblique perspective like the paper's Fig. 3: from above one bank,
           looking across the channel and a little downstream, so that the
           boom is at the left of the picture. Since x, y, z is right-handed
           with z up, that camera stands beyond the far bank y = width:
           the wall on the camera's side (y = width) and its roughness
           cylinders are cut away, the other wall (y = 0) is a translucent
           grey plane. Default x window: boom_x - 12 m .. boom_x + 1 m (times the
           scene's length_scale).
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
is installed) unless VTK_DEFAULT_OPENGL_WINDOW is already set. Without any
OpenGL library a picture raises RenderError naming the packages to install
(render_meshes.offscreen_unavailable); the ParaView export needs none.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import SceneError
from .output import (
    Scene,
    Snapshot,
    open_run,
    read_scene,
    read_snapshot,
    run_h5_path,
    select_snapshots,
)
from .render_meshes import (
    _cylinder_mesh,
    _cylinders_in,
    _pyvista,
    _quad,
    _wall_top,
    capsule_template,
    disk_template,
    glyph_mesh,
    require_offscreen,
)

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
    ls = scene.length_scale
    return (max(0.0, scene.boom_x - FIG3_UPSTREAM * ls), min(scene.length, scene.boom_x + FIG3_DOWNSTREAM * ls))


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
    require_offscreen()                              # a clear error, not a crash in VTK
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

