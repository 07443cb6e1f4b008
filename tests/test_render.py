"""Offscreen renderer and VTK export (ticeboom.io.render) on a tiny synthetic run.h5."""
import xml.etree.ElementTree as ET

import h5py
import imageio.v2 as imageio
import numpy as np
import pytest

from ticeboom.io import output, render, render_meshes, vtk_export
from ticeboom.model.builder import quaternion_from_z
from ticeboom.errors import SceneError
from ticeboom.io.output import SERIES, VECTORS, RunWriter
from ticeboom.io.render_meshes import offscreen_unavailable

# tests that draw pictures need an OpenGL library (EGL, OSMesa, or GL with a display)
needs_gl = pytest.mark.skipif(offscreen_unavailable() is not None,
                              reason=f"cannot render here: {offscreen_unavailable()}")

LENGTH, WIDTH, DEPTH, BOOM_X = 4.0, 1.0, 0.2, 3.0
FR1, FR2 = 0.08, 0.01                   # floe core radius, half-thickness [m]
# body 0: the log (across the channel); 1..4 floes; floe 4 is inactive
X = np.array([[BOOM_X, 0.5, 0.0], [1.0, 0.3, 0.0], [1.0, 0.7, -0.1], [2.0, 0.5, -0.05], [2.5, 0.5, 0.0]])
ACTIVE = np.array([1, 1, 1, 1, 0])
N_SNAPS = 3


def _write_run(path):
    n = len(X)
    planes = np.array([[0, 0, 0], [0, WIDTH, 0], [0, 0, -DEPTH], [0, 0, 0], [1.0, 0, 0]], float)
    normals = np.array([[0, 1, 0], [0, -1, 0], [0, 0, 1], [1, 0, 0], [-1, 0, 0]], float)
    scene = dict(body_kind=np.array([1, 0, 0, 0, 0]), R1=np.array([0.3] + [FR1] * 4),
                 R2=np.array([0.03] + [FR2] * 4), floe_index=np.arange(1, n), boom_index=np.array([0]),
                 plane_point=planes, plane_normal=normals,
                 seg_a=np.array([[0.5, 0.0, -DEPTH], [0.5, WIDTH, -DEPTH]]),
                 seg_b=np.array([[0.5, 0.0, 0.05], [0.5, WIDTH, 0.05]]), seg_radius=np.array([0.05, 0.05]),
                 static_names=["wall_left", "wall_right", "bed", "inlet", "barrier", "cyl_L0", "cyl_R0"])
    attrs = dict(length=LENGTH, width=WIDTH, depth=DEPTH, boom_x=BOOM_X, barrier_x=1.0, walls="rough")
    w = RunWriter(path, {"name": "synthetic"}, "", scene, attrs)
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    q[0] = quaternion_from_z([0.0, 1.0, 0.0])            # log axis across the channel
    q[3] = quaternion_from_z([0.6, 0.0, 0.8])            # a tilted floe
    contacts = dict(pair_i=np.array([1], np.int32), pair_j=np.array([3], np.int32),
                    pair_force=np.array([[2.0, 0.0, 0.0]]), pair_point=np.array([[1.5, 0.4, 0.0]]),
                    static_body=np.array([0], np.int32), static_id=np.array([4], np.int32),
                    static_force=np.array([[-1.0, 0.0, 0.0]]), static_point=np.array([[BOOM_X, 0.5, 0]]),
                    drag=np.zeros((n, 3)))
    for k, (t, label) in enumerate([(0.0, "periodic"), (1.0, "end of phase 1"), (2.0, "end of run")]):
        v = np.zeros((n, 3))
        v[1:, 0] = 0.1 * (k + 1) * np.arange(1, n)
        state = dict(x=X + [0.01 * k, 0, 0], q=q, v=v, active=ACTIVE)
        w.add_snapshot(t, 1 if k < 2 else 2, label, state, contacts=contacts if k else None)
    w.close()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    _write_run(d / "run.h5")
    return d


def _scene(run_dir):
    with h5py.File(run_dir / "run.h5", "r") as f:
        return output.read_scene(f)


def test_templates_are_closed_dilated_shapes_with_axis_along_x():
    disk = render_meshes.disk_template(FR1, FR2)
    assert disk.n_open_edges == 0
    b = disk.bounds
    assert b[1] - b[0] == pytest.approx(2 * FR2, rel=1e-6)                      # thickness along x
    assert b[3] - b[2] == pytest.approx(2 * (FR1 + FR2), rel=0.03)
    exact = 2 * np.pi * FR1 ** 2 * FR2 + np.pi ** 2 * FR1 * FR2 ** 2 + 4 / 3 * np.pi * FR2 ** 3
    assert disk.volume == pytest.approx(exact, rel=0.06)
    cap = render_meshes.capsule_template(0.3, 0.03)
    assert cap.n_open_edges == 0
    assert cap.bounds[1] - cap.bounds[0] == pytest.approx(2 * (0.3 + 0.03), rel=1e-6)
    assert cap.volume == pytest.approx(2 * np.pi * 0.03 ** 2 * 0.3 + 4 / 3 * np.pi * 0.03 ** 3, rel=0.06)


def test_glyphs_follow_the_body_axis():
    flat = render_meshes.glyph_mesh([[0, 0, 0]], [[0, 0, 1]], [FR1], [FR2], render_meshes.disk_template)
    on_edge = render_meshes.glyph_mesh([[0, 0, 0]], [[1, 0, 0]], [FR1], [FR2], render_meshes.disk_template)
    assert flat.bounds[5] - flat.bounds[4] == pytest.approx(2 * FR2, rel=1e-6)
    assert on_edge.bounds[1] - on_edge.bounds[0] == pytest.approx(2 * FR2, rel=1e-6)
    two_sizes = render_meshes.glyph_mesh([[0, 0, 0], [1, 0, 0]], [[0, 0, 1]] * 2, [FR1, 2 * FR1], [FR2, FR2],
                                  render_meshes.disk_template, {"value": [1.0, 2.0]})
    assert set(np.unique(two_sizes["value"])) == {1.0, 2.0}
    assert two_sizes.bounds[3] == pytest.approx(2 * FR1 + FR2, rel=0.03)


def test_rotate_z_matches_builder_quaternions():
    axes = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0], [0.6, 0, 0.8], [0, 0, -1.0]])
    q = np.array([quaternion_from_z(a) for a in axes])
    assert np.allclose(output.rotate_z(q), axes, atol=1e-12)


@needs_gl
def test_plan_frame_shows_floes_in_their_colours_at_their_places(run_dir, tmp_path):
    size = (640, 320)
    paths = render.render_run(run_dir, out_dir=tmp_path, view="plan", labels={"end of run"}, size=size)
    assert [p.name for p in paths] == ["frame_00002.png"]
    img = imageio.imread(paths[0])[..., :3].astype(float)
    assert img.shape == (size[1], size[0], 3)
    assert img.std() > 10
    cam = render.view_camera("plan", _scene(run_dir), size)
    x = X + [0.02, 0, 0]                                   # the last snapshot's positions
    empty = np.array([[1.6, 0.5, 0.0], [2.6, 0.2, 0.0]])
    px = np.round(render.project(cam, size, np.vstack([x, empty]))).astype(int)
    colour = lambda i: img[px[i, 1] - 1:px[i, 1] + 2, px[i, 0] - 1:px[i, 0] + 2].reshape(-1, 3).mean(0)  # noqa: E731
    top, deep, inactive, water, water2 = colour(1), colour(2), colour(4), colour(5), colour(6)
    # highest floe (z = 0): top of viridis (yellow); deepest (z = -0.1): bottom (dark violet)
    assert top[0] > 120 and top[1] > 120 and top[2] < 100, top
    assert deep[2] > deep[1] and deep.sum() < 350, deep
    assert np.abs(top - deep).sum() > 200
    # empty channel and the inactive floe's place: the same bluish water colour
    assert water[2] > water[0] + 15, water
    assert np.abs(water - water2).max() < 6 and np.abs(water - inactive).max() < 6
    assert np.abs(water - top).sum() > 100 and np.abs(water - deep).sum() > 60
    log = colour(0)                                          # brown log at the boom
    assert log[0] > log[2] + 20, log


@needs_gl
def test_fig3_puts_the_boom_at_the_left_and_draws_the_floes(run_dir, tmp_path):
    size = (480, 270)
    paths = render.render_run(run_dir, out_dir=tmp_path, view="fig3", labels={"end of run"}, size=size)
    img = imageio.imread(paths[0])[..., :3].astype(float)
    assert img.shape == (270, 480, 3) and img.std() > 10
    scene = _scene(run_dir)
    cam = render.view_camera("fig3", scene, size)
    assert cam.position[1] > WIDTH and cam.position[2] > 0      # beyond the far bank, above water
    px = render.project(cam, size, X + [0.02, 0, 0])
    assert px[0, 0] < px[1, 0] and px[0, 0] < px[3, 0]         # boom left of the floes upstream of it
    assert (0 <= px[:, 0]).all() and (px[:, 0] < size[0]).all()
    c, r = np.round(px[3]).astype(int)
    assert np.abs(img[r, c] - 255).sum() > 60                   # not white background


@needs_gl
def test_movie_has_one_frame_per_snapshot(run_dir, tmp_path):
    movie = tmp_path / "x.mp4"
    paths = render.render_run(run_dir, out_dir=tmp_path / "frames", view="plan", size=(320, 180), movie=movie,
                              color_by="speed")
    assert len(paths) == N_SNAPS and all(p.exists() for p in paths)
    with imageio.get_reader(str(movie)) as r:
        frames = [f for f in r]
    assert len(frames) == N_SNAPS
    assert frames[0].shape[:2] == (180, 320)
    pngs = [imageio.imread(p)[..., :3].astype(float) for p in paths]
    for a, b in zip(pngs, pngs[1:]):                  # every frame is drawn anew (speeds change)
        assert np.abs(a - b).max() > 50
    assert np.abs(frames[-1].astype(float) - pngs[-1]).mean() < 8     # the movie holds the same pictures


@needs_gl
def test_interrupted_render_keeps_frames_and_a_readable_movie(run_dir, tmp_path, monkeypatch):
    calls = []
    draw = render.draw_bodies

    def draw_then_stop(*a, **k):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return draw(*a, **k)
    monkeypatch.setattr(render, "draw_bodies", draw_then_stop)
    with pytest.raises(KeyboardInterrupt):
        render.render_run(run_dir, out_dir=tmp_path, view="plan", size=(320, 180), movie=tmp_path / "m.mp4")
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["frame_00000.png", "frame_00001.png"]
    with imageio.get_reader(str(tmp_path / "m.mp4")) as r:
        assert sum(1 for _ in r) == 2


@needs_gl
def test_load_colouring_falls_back_to_height_with_one_warning(run_dir, tmp_path, capfd):
    paths = render.render_run(run_dir, out_dir=tmp_path, view="side", color_by="load", size=(320, 180))
    assert len(paths) == N_SNAPS
    err = capfd.readouterr().err
    assert err.count("has no contacts") == 1


def test_contact_load_sums_force_magnitudes_per_body(run_dir):
    with h5py.File(run_dir / "run.h5", "r") as f:
        snap = output.read_snapshot(f, "snapshots/00002")
        assert output.read_snapshot(f, "snapshots/00000").load is None
    assert snap.load == pytest.approx([1.0, 2.0, 0.0, 2.0, 0.0])


@needs_gl
def test_no_display_warnings_on_stderr(run_dir, tmp_path, capfd):
    render.render_run(run_dir, out_dir=tmp_path, view="fig3", size=(320, 180), labels={"end of run"})
    err = capfd.readouterr().err
    for word in ("DISPLAY", "X server", "XOpenGL", "OSMesa", "WARN"):
        assert word not in err, err


def test_export_vtk_writes_a_collection_and_loadable_files(run_dir, tmp_path):
    import pyvista as pv
    pvd = vtk_export.export_vtk(run_dir, out_dir=tmp_path)
    assert pvd == tmp_path / "run.pvd"
    root = ET.parse(pvd).getroot()
    assert root.get("type") == "Collection"
    sets = root.find("Collection").findall("DataSet")
    assert [float(s.get("timestep")) for s in sets] == [0.0, 1.0, 2.0]
    for k, s in enumerate(sets):
        floes = pv.read(tmp_path / s.get("file"))
        assert floes.n_points == 3                               # the inactive floe is left out
        assert np.allclose(floes.points, X[1:4] + [0.01 * k, 0, 0], atol=1e-6)
        for name in ("normal", "velocity", "speed", "R1", "R2"):
            assert name in floes.point_data
        assert ("load" in floes.point_data) == (k > 0)
        assert np.allclose(floes["normal"][2], [0.6, 0, 0.8], atol=1e-6)
        boom = pv.read(tmp_path / f"boom_{k:05d}.vtp")
        assert boom.n_points == 1 and np.allclose(boom["axis"][0], [0, 1, 0], atol=1e-6)
    walls = pv.read(tmp_path / "walls.vtp")
    assert walls.n_lines == 2 and walls.n_cells == 2 + 5
    assert np.allclose(walls.cell_data["radius"][:2], 0.05)


def test_export_vtk_gives_one_disk_surface_per_floe_and_one_line_per_contact(run_dir, tmp_path):
    import pyvista as pv
    vtk_export.export_vtk(run_dir, out_dir=tmp_path)
    for kind in ("floe_disks", "boom_logs", "contacts", "boom"):
        assert (tmp_path / f"{kind}.pvd").is_file()
    disks = pv.read(tmp_path / "floe_disks_00002.vtp")
    regions = disks.connectivity()["RegionId"]                 # closed surfaces, one per active floe
    assert len(np.unique(regions)) == 3 and sorted(np.unique(disks["id"])) == [1, 2, 3]
    for body in (1, 2, 3):                                     # each surface spans its floe's outer radius
        p = disks.points[disks["id"] == body] - (X[body] + [0.02, 0, 0])
        assert np.linalg.norm(p, axis=1).max() == pytest.approx(FR1 + FR2, rel=0.02)
    logs = pv.read(tmp_path / "boom_logs_00002.vtp")
    assert len(np.unique(logs.connectivity()["RegionId"])) == 1
    lines = pv.read(tmp_path / "contacts_00002.vtp")           # a floe pair and the log on the barrier
    assert lines.n_lines == 2 and list(lines["kind"]) == [0, 1]
    assert lines["force"] == pytest.approx([2.0, 1.0]) and list(lines["i"]) == [1, 0] and list(lines["j"]) == [3, -5]
    assert not (tmp_path / "contacts_00000.vtp").exists()      # a periodic snapshot holds no contacts
    series = pv.get_reader(str(tmp_path / "contacts.pvd"))
    assert series.time_values == [1.0, 2.0]


@pytest.mark.parametrize("kwargs, field", [
    (dict(view="top"), "view"),
    (dict(color_by="temperature"), "color_by"),
    (dict(t_range=(10.0, 20.0)), "t_range"),
    (dict(labels={"no such label"}), "labels"),
    (dict(size=(0, 100)), "size"),
    (dict(size=(320, 181), movie="x.mp4"), "size"),
    (dict(every=0), "every"),
    (dict(camera={"zoom": 2}), "camera"),
])
def test_bad_arguments_raise_scene_errors(run_dir, tmp_path, kwargs, field):
    with pytest.raises(SceneError) as e:
        render.render_run(run_dir, out_dir=tmp_path, **kwargs)
    assert e.value.field == field
    assert not list(tmp_path.glob("*.png"))


def test_missing_run_is_a_scene_error(tmp_path):
    with pytest.raises(SceneError) as e:
        render.render_run(tmp_path)
    assert e.value.field == "run"
    with pytest.raises(SceneError):
        vtk_export.export_vtk(tmp_path / "nothing.h5")


def test_camera_override_and_cut_away_side(run_dir):
    scene = _scene(run_dir)
    size = (320, 180)
    cam = render._camera_from({"position": (2.0, -5.0, 2.0)}, "fig3", scene, size, (0.5, 3.5))
    assert cam.position == (2.0, -5.0, 2.0) and cam.x_window == (0.5, 3.5)
    assert render._cut_side(cam, scene) == "low"
    assert render._cut_side(render.view_camera("fig3", scene, size), scene) == "high"
    assert render._cut_side(render.view_camera("plan", scene, size), scene) is None
    assert render.view_camera("plan", scene, size, x_window=(1.0, 2.0)).x_window == (1.0, 2.0)


def test_continued_file_without_a_newer_series_gets_it_filled_with_nan(tmp_path):
    # a run.h5 written before a series existed (here boom_heave), continued
    # from its checkpoint: the series is added, NaN for the rows it lacks
    path = tmp_path / "run.h5"
    _write_run(path)
    row = {k: 1.0 for k in SERIES} | {k: np.ones(3) for k in VECTORS}
    w = RunWriter.reopen(path, 0, N_SNAPS)
    w.add_row({k: v for k, v in row.items() if k != "boom_heave"})
    w.flush()
    with h5py.File(path, "a") as f:
        del f["series/boom_heave"]
    w = RunWriter.reopen(path, 1, N_SNAPS)
    w.add_row(row)
    w.close()
    with h5py.File(path, "r") as f:
        h = f["series/boom_heave"][()]
        assert f["series/time"].shape == (2,) and f["series/boom_heave"].attrs["units"] == "m"
        assert np.isnan(h[0]) and h[1] == 1.0


def test_without_opengl_a_picture_names_what_to_install(run_dir, tmp_path, monkeypatch):
    import ctypes.util

    from ticeboom.errors import RenderError
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    monkeypatch.delenv("VTK_DEFAULT_OPENGL_WINDOW", raising=False)
    with pytest.raises(RenderError, match="apt-get install -y libgl1 libegl1"):
        render.render_run(run_dir, out_dir=tmp_path, view="plan", size=(64, 64))
    assert not list(tmp_path.glob("*.png"))
