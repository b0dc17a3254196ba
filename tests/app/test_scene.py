"""The 3-D view logic on a plain off-screen pyvista Plotter (no Qt widget)."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from ttbtf_app.gui.renderer import PyVistaRenderer, load_mesh, make_mesh
from ttbtf_app.gui.scene import INFO, MESHES, STALE_TEXT, Scene, default_slots, error_slot


@pytest.fixture
def scene():
    cells = len(default_slots())
    p = pv.Plotter(off_screen=True, shape=(1, cells), border=False, window_size=(720, 480))
    s = Scene(PyVistaRenderer(p))
    yield s
    s.close()


@pytest.mark.parametrize("name", MESHES)
def test_meshes_have_texture_coordinates_and_normals(name):
    m = make_mesh(name)
    tc = m.active_texture_coordinates
    assert tc is not None and tc.shape == (m.n_points, 2)
    assert tc.min() >= 0 and tc.max() > 0.9
    assert "Normals" in m.point_data and m.n_cells > 0
    assert np.isfinite(m.points).all()


def test_unknown_mesh_is_refused():
    with pytest.raises(ValueError, match="unknown mesh 'torus'"):
        make_mesh("torus")


def test_texture_upload_is_shown_in_its_viewport(scene):
    red = np.zeros((8, 8, 3), np.uint8)
    red[..., 0] = 255
    scene.set_texture("tt", red, "test")
    np.testing.assert_array_equal(scene.texture_image("tt"), red)
    tt = scene.slot_image("tt")
    reddish = (tt[..., 0] > 200) & (tt[..., 1] < 60) & (tt[..., 2] < 60)
    assert reddish.mean() > 0.1
    other = scene.slot_image("tucker")[60:]  # untextured grey there, no red (below the caption)
    assert ((other[..., 0] > 200) & (other[..., 1] < 60)).mean() == 0
    with pytest.raises(ValueError, match="uint8"):
        scene.set_texture("tt", red.astype(np.float32))


def test_image_rows_run_top_to_bottom_on_the_plane(scene):
    img = np.zeros((8, 8, 3), np.uint8)
    img[:4] = (255, 0, 0)  # top half red
    img[4:] = (0, 0, 255)  # bottom half blue
    scene.set_texture("original", img)
    scene.set_layout("original")
    shot = scene.image()
    red_rows = np.flatnonzero(((shot[..., 0] > 200) & (shot[..., 2] < 60)).any(axis=1))
    blue_rows = np.flatnonzero(((shot[..., 2] > 200) & (shot[..., 0] < 60)).any(axis=1))
    assert red_rows.size and blue_rows.size and red_rows.mean() < blue_rows.mean()


def test_layouts_and_mesh_changes_keep_textures(scene):
    img = np.full((4, 4, 3), 120, np.uint8)
    scene.set_texture(error_slot("tt"), img)
    scene.set_mesh("sphere")
    assert scene.mesh_name == "sphere"
    np.testing.assert_array_equal(scene.texture_image(error_slot("tt")), img)
    for layout in ("compare", *(s for s in scene.slots if s != INFO)):
        scene.set_layout(layout)
        assert scene.layout == layout
    for bad in ("grid", INFO):
        with pytest.raises(ValueError):
            scene.set_layout(bad)


def test_cameras_are_linked(scene):
    cams = {id(r.camera) for r in scene.renderer.plotter.renderers}
    assert len(cams) == 1


def test_scene_mode_shows_atlas_coordinates_unlit_and_reports_camera_moves(scene):
    scene.set_mesh("sphere")
    tiled = scene.texture_coordinates().max(axis=0)
    moves = []
    scene.on_camera_changed = lambda: moves.append(1)
    scene.set_scene_mode(True)
    assert scene.scene_mode
    atlas = scene.texture_coordinates()
    assert atlas.max() <= 1.0 + 1e-6 and tiled.max() > 1.5  # one atlas, not tiles
    assert not scene.renderer.lit(scene.slots.index("tt"))  # the BTF holds the shading
    cam = scene.camera_state()
    vtk_cam = scene.renderer.plotter.renderers[0].camera
    np.testing.assert_allclose(cam.position, vtk_cam.position)
    assert cam.view_angle == vtk_cam.view_angle and 0 < cam.aspect < 2  # a narrow viewport
    vtk_cam.Azimuth(30)
    assert moves  # the window hears of every orbit
    scene.set_scene_mode(False)
    assert scene.texture_coordinates().max() > 1.5


def test_load_mesh_checks_texture_coordinates(tmp_path):
    sphere = pv.Sphere(theta_resolution=16, phi_resolution=8)
    with pytest.raises(ValueError, match="no texture coordinates"):
        sphere.save(tmp_path / "bare.vtp")
        load_mesh(str(tmp_path / "bare.vtp"))
    tiled = sphere.texture_map_to_sphere()
    tiled.active_texture_coordinates = tiled.active_texture_coordinates * 3
    tiled.save(tmp_path / "tiled.vtp")
    with pytest.raises(ValueError, match=r"needs a UV atlas in \[0, 1\]"):
        load_mesh(str(tmp_path / "tiled.vtp"))
    (tmp_path / "junk.obj").write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match="junk.obj"):
        load_mesh(str(tmp_path / "junk.obj"))
    ok = sphere.texture_map_to_sphere()
    ok.save(tmp_path / "ok.vtp")
    m = load_mesh(str(tmp_path / "ok.vtp"))
    assert m.triangles.shape[1] == 3 and np.abs(m.points).max() <= 0.5 + 1e-6


def test_scene_renderer_reports_texels_hidden_by_nearer_parts():
    """The cloth seen from low down: folds hide folds, and the summary says how many."""
    from ttbtf_app.frames import SceneOptions, SceneRenderer
    from ttcore import render
    from ttcore.btf import bonn81

    d81 = bonn81()
    data = np.random.default_rng(0).integers(1, 256, (8, 8, 3, 81, 81)).astype(np.uint8)
    cam = render.Camera(position=(1.6, 0.3, -0.15), up=(0, 0, 1), view_angle=35, aspect=4 / 3)
    out = SceneRenderer().frame(render.builtin_mesh("cloth"), "cloth", {"original": data},
                                cam, render.Light.from_angles(20.0, 50.0), d81, d81,
                                "srgb8", 255.0, SceneOptions(texture=128, fill=0.0))
    st = out.stats["plan"]
    assert st["texels_occluded"] > 0
    assert f"{st['texels_occluded']:,} hidden behind nearer parts" in out.summary
    # the status line counts what the captions count: decodes per viewport
    assert out.stats["original"]["decodes"] <= st["texels_visible"]
    assert f"{out.stats['original']['decodes']:,} texel decodes per viewport" in out.summary


def test_viewports_follow_the_registry_and_the_shown_methods(scene):
    from matplotlib.colors import to_rgb

    import ttcore

    names = ttcore.methods.names()
    assert scene.slots == ("original", *names, INFO, *(error_slot(n) for n in names))
    for m in ttcore.methods.all_methods():
        assert scene.caption(m.name).startswith(m.label)
        np.testing.assert_allclose(scene.renderer.text_colour(scene.slots.index(m.name)),
                                   to_rgb(m.colour))
    red = np.zeros((8, 8, 3), np.uint8)
    red[..., 0] = 255
    scene.set_texture("tt", red)
    full = scene.image()
    scene.set_methods(["tt"])  # one method chosen: a 2 x 2 grid
    assert scene.shown == ("original", "tt", INFO, error_slot("tt"))
    tt = scene.slot_image("tt")
    assert abs(tt.shape[1] - full.shape[1] / 2) <= 1 and abs(tt.shape[0] - full.shape[0] / 2) <= 1
    assert (tt[:, :, 0] > 200).mean() > 0.3  # the slice fills its viewport
    assert scene.slot_image("tucker").size == 0
    scene.set_layout("tt")
    scene.set_methods([])  # the layout showed a hidden slot: back to the grid
    assert scene.layout == "compare" and scene.shown == ("original", INFO)


def test_captions_use_the_given_pixel_size_and_a_stale_notice_covers_every_picture(scene):
    scene.set_font_size(17)
    assert scene.renderer.text_size(scene.slots.index("tt")) == 17
    grey = np.full((8, 8, 3), 200, np.uint8)
    scene.set_texture("original", grey, "line two")
    assert scene.renderer.text(scene.slots.index("original")) == "Original\nline two"
    before = scene.slot_image("original").astype(int)
    scene.set_stale(True)
    assert scene.stale
    assert all(scene.overlay(s) == STALE_TEXT for s in scene.slots if s != INFO)
    dimmed = scene.slot_image("original").astype(int)
    assert np.abs(dimmed - before).mean() > 5  # the old picture is visibly marked
    scene.set_stale(False)
    assert all(scene.overlay(s) is None for s in scene.slots)
    np.testing.assert_allclose(scene.slot_image("original").astype(int), before, atol=2)


def test_colour_bars_sit_in_the_info_cell(scene):
    scene.set_colour_bars([("all methods", 12.5)])
    assert scene.renderer.colour_bars(scene.slots.index(INFO)) == [("all methods", (0.0, 12.5))]
    scene.set_colour_bars([("TT", 3.0), ("Tucker", 9.0)])
    assert [r for _t, r in scene.renderer.colour_bars(scene.slots.index(INFO))] == [
        (0.0, 3.0), (0.0, 9.0)]


def test_slice_and_scene_agree_at_a_sampled_view():
    """One image convention: on a plane seen from straight above (view 0) under a sampled
    light, the scene mode's atlas shows the slice itself - x right, y down - with the
    light's azimuth measured the way the slice's directions are."""
    from ttbtf_app import frames
    from ttcore import render
    from ttcore.btf import bonn81

    d81 = bonn81()
    rng = np.random.default_rng(3)
    data = rng.integers(0, 256, (16, 12, 3, 81, 81)).astype(np.uint8)
    # a material that is not symmetric in x, y or the light's azimuth
    data[:, :, :, 0, :] = rng.integers(0, 256, (16, 12, 3, 81)).astype(np.uint8)
    plane = render.builtin_mesh("plane")
    cam = render.Camera(position=(0, 0, 3), up=(0, 1, 0), parallel=True, parallel_scale=0.6)
    for light in (23, 40, 64):  # theta 45, 60 and 75: azimuths all round
        th, ph = d81.theta[light], d81.phi[light]
        key = render.Light.from_angles(-ph, 90 - th)  # the azimuth runs towards +y = down
        f = frames.SceneRenderer().frame(plane, "plane", {"original": data}, cam, key, d81, d81,
                                         "srgb8", 255.0, frames.SceneOptions(texture=16, fill=0))
        assert f.atlas == (12, 16)
        atlas = f.rgb["original"][::-1]  # atlas rows run up the texture; the screen down it
        slice_ = np.ascontiguousarray(data[:, :, :, 0, light].transpose(1, 0, 2))  # (Y, X, C)
        np.testing.assert_array_equal(atlas, slice_)


def test_captions_are_broken_between_words_to_stay_inside_narrow_viewports():
    cells = len(default_slots())
    p = pv.Plotter(off_screen=True, shape=(1, cells), border=False, window_size=(640, 400))
    s = Scene(PyVistaRenderer(p), font_size=14)
    try:
        long = "eps 0.05, order xycvl\n34 KB, 33.5 dB (newest); 8,603 texel decodes, 23 ms"
        s.set_texture("tt", np.zeros((4, 4, 3), np.uint8), long)
        s.render()
        k = s.slots.index("tt")
        ren = p.renderers[k]
        x0, _ = ren.GetOrigin()
        width = ren.GetSize()[0]
        shown = s.renderer.text(k)
        assert s.caption("tt").split() == shown.split()  # every word, in order
        assert shown.count("\n") > long.count("\n") + 1  # broken to fit about 160 px
        bx0, bx1, _, _ = s.renderer.text_box(k)
        assert x0 <= bx0 and bx1 <= x0 + width
        s.set_layout("tt")  # the whole window: the lines join again
        s.render()
        assert s.renderer.text(k).count("\n") == s.caption("tt").count("\n")
    finally:
        s.close()


def test_captions_sit_in_a_band_above_the_pictures_never_over_them():
    """A narrow window with long captions and a sphere (which fills its cell's height): every
    caption lies above its picture, the pictures are alike (one band height) and the
    mesh is drawn below the band, fitted into what is left."""
    cells = len(default_slots())
    p = pv.Plotter(off_screen=True, shape=(1, cells), border=False, window_size=(560, 320))
    s = Scene(PyVistaRenderer(p), font_size=13)
    try:
        s.set_mesh("sphere")
        s.set_scene_mode(True)  # unlit: the texture's own colour
        red = np.zeros((8, 8, 3), np.uint8)
        red[..., 0] = 255
        for slot in s.shown:
            if slot != INFO:
                s.set_texture(slot, red, "eps 0.05, order xycvl\n34 KB, 33.5 dB (newest)\n"
                                         "decoded in 23 ms")
        s.render()
        band = s.renderer.caption_band()
        assert band >= 4 * 13  # the captions' lines, broken to the cells' width
        pictures = set()
        for slot in s.shown:
            k = s.slots.index(slot)
            ren = p.renderers[k]
            (ox, oy), (w, h) = ren.GetOrigin(), ren.GetSize()
            _x0, _x1, y0, y1 = s.renderer.text_box(k)
            if slot == INFO:  # no mesh: its caption in the cell itself
                assert oy <= y0 and y1 <= oy + h
                continue
            pictures.add((w, h))
            assert y0 >= oy + h - 1, slot  # the caption's bottom above the picture's top
            assert y1 <= oy + h + band + 1
        assert len(pictures) == 1  # the linked camera sees the same picture in each
        shot = s.image()
        height = shot.shape[0]
        k = s.slots.index("tt")
        (ox, oy), (w, h) = p.renderers[k].GetOrigin(), p.renderers[k].GetSize()
        cell = shot[height - (oy + h + band):height - oy, ox:ox + w]
        reddish = (cell[..., 0] > 200) & (cell[..., 1] < 80) & (cell[..., 2] < 80)
        rows = np.flatnonzero(reddish.any(axis=1))
        assert rows.size and rows.min() >= band  # the sphere starts below the band
        assert rows.max() - rows.min() > 0.6 * min(w, h)  # and is fitted, not shrunk away
    finally:
        s.close()


@pytest.mark.parametrize("name", MESHES)
@pytest.mark.parametrize("methods", [["tt"], ["tt", "tucker", "pca"]])
def test_every_mesh_is_fitted_whole_into_its_pictures(name, methods):
    """Wide cells (one method) and narrow ones (three): the mesh's outline fills most of
    the picture's width or height and touches none of its edges (the cloth's folds hang
    lower than its bounding sphere suggests, a sphere is smaller than its box)."""
    cells = len(default_slots())
    p = pv.Plotter(off_screen=True, shape=(1, cells), border=False, window_size=(900, 520))
    s = Scene(PyVistaRenderer(p), font_size=13)
    try:
        s.set_methods(methods)
        s.set_mesh(name)
        for slot in s.shown:
            if slot != INFO:
                s.set_texture(slot, None, "eps 0.05, order xycvl\n34 KB, 33.5 dB (newest)")
        s.render()
        shot = s.image()
        k = s.slots.index("tt")
        (ox, oy), (w, h) = p.renderers[k].GetOrigin(), p.renderers[k].GetSize()
        pic = shot[shot.shape[0] - (oy + h):shot.shape[0] - oy, ox:ox + w].astype(int)
        mesh = np.abs(pic - 255).sum(axis=2) > 30  # grey mesh on white
        rows, cols = np.flatnonzero(mesh.any(axis=1)), np.flatnonzero(mesh.any(axis=0))
        assert rows.size and cols.size
        assert rows.min() > 0 and rows.max() < h - 1 and cols.min() > 0 and cols.max() < w - 1
        span = max((rows.max() - rows.min() + 1) / h, (cols.max() - cols.min() + 1) / w)
        assert span > 0.8, span
    finally:
        s.close()
