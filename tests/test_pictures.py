"""Pictures: the heart's own view frame, round colour-bar ticks, and off-screen PNGs that are not blank.

Every render is checked for its size in pixels, for content (a real spread of pixel values and
enough non-background pixels) and, where it says so, for its colours.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_fibers, shared_heart
from otrbm.cli.main import main
from otrbm.io import read_mesh, write_mesh
from otrbm.viz import scene

pytest.importorskip("pyvista")


def _pixels(path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.float64)


def _check_png(path, size: tuple[int, int], min_content: float = 0.15) -> np.ndarray:
    """The PNG exists, is ``size`` (width, height), and is not blank: returns its pixels."""
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = _pixels(path)
    assert img.shape[:2] == (size[1], size[0])
    assert img.std() > 20.0, "an almost uniform picture"
    content = (np.abs(img - 255.0).max(axis=2) > 12).mean()  # not the white background
    assert content > min_content, f"only {content:.1%} of the picture is drawn"
    return img


def _saturated(img: np.ndarray) -> float:
    """Share of clearly coloured (not grey) pixels."""
    return float((img.max(axis=2) - img.min(axis=2) > 60).mean())


# ----------------------------------------------------------------------------- the frame and the ticks
def test_heart_frame_is_a_rotation_with_the_rv_on_the_picture_x_side():
    mesh = shared_heart(3.0)
    hv = scene.heart_view(mesh)
    assert hv.anatomical and hv.triad == ("RV", "ANT", "BASE")
    assert np.allclose(hv.rotation @ hv.rotation.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(hv.rotation) == pytest.approx(1.0)
    pts = hv.points(mesh.points)
    lv, rv = (pts[mesh.nodes(t)].mean(axis=0) for t in ("lv_endo", "rv_endo"))
    assert rv[0] > lv[0] + 5.0  # x: septal direction LV -> RV
    base = pts[np.concatenate([mesh.nodes(t) for t in ("mv", "av", "tv", "pv")])].mean(axis=0)
    assert base[2] > pts[mesh.nodes("lv_apex")].mean(axis=0)[2] + 20.0  # z: apex -> base
    anchors, texts = scene.chamber_labels(mesh, hv)
    assert texts == ["LV", "RV", "LVOT", "RVOT"] and anchors.shape == (4, 3)


def test_rotated_mesh_gives_the_same_picture_frame():
    mesh = shared_heart(3.0)
    c, s = np.cos(0.9), np.sin(0.9)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    turned = mesh.copy()
    turned.points = mesh.points @ rot.T + np.array([40.0, -7.0, 3.0])
    a, b = scene.heart_view(mesh), scene.heart_view(turned)
    assert np.allclose(a.points(mesh.points), b.points(turned.points), atol=1e-6)


def test_bar_ranges_are_whole_round_ticks():
    from otrbm.viz.activation import tick_range

    lo, hi, step = scene.fitted_range(-1.83, 0.97)
    assert step in (0.5, 1.0) and lo <= -1.83 and hi >= 0.97
    assert np.allclose(np.array([lo, hi]) / step, np.round(np.array([lo, hi]) / step))
    assert (hi - lo) / step <= 8
    lo, hi, tick = tick_range(3.2, 187.0, 10.0)
    assert tick % 10 == 0 and lo == 0.0 and hi >= 187.0 and (hi - lo) / tick <= 8
    assert scene.nice_step(7.0) == 1.0 and scene.nice_step(180.0, 6) == 50.0
    assert scene.fit_font(["x" * 40], 200.0, 20) < scene.fit_font(["x" * 10], 200.0, 20) == 19


# ----------------------------------------------------------------------------- renders
def test_fibre_picture(tmp_path):
    from otrbm.viz.render import render_fibers

    mesh, r = shared_heart(3.0), shared_fibers(3.0)
    out = render_fibers(mesh, r.fiber, tmp_path / "f.png", color=r.helix, n_glyphs=900, window_size=(900, 720))
    img = _check_png(out, (900, 720), 0.3)
    assert _saturated(img) > 0.05  # glyphs and the cut face in helix colours
    plain = render_fibers(mesh, r.fiber, tmp_path / "g.png", n_glyphs=300, window_size=(500, 400))
    assert _saturated(_check_png(plain, (500, 400), 0.2)) < 0.01  # black glyphs on grey, no colour bar


def test_activation_picture_marks_unreached_tissue_grey(tmp_path):
    from otrbm.viz.activation import render_activation

    mesh = shared_heart(3.0)
    apex = mesh.points[mesh.nodes("lv_apex")[0]]
    t = np.linalg.norm(mesh.points - apex, axis=1) / 0.6
    reached = render_activation(mesh, t, tmp_path / "a.png", sites=[("apex", apex)], window_size=(900, 420))
    full = _check_png(reached, (900, 420))
    t[mesh.points[:, 2] > np.quantile(mesh.points[:, 2], 0.7)] = np.nan
    part = render_activation(mesh, t, tmp_path / "b.png", sites=[("apex", apex)], window_size=(900, 420))
    grey = _check_png(part, (900, 420))
    assert _saturated(grey) < _saturated(full) - 0.02  # the unreached base is drawn grey


def test_region_and_scalar_pictures(tmp_path):
    from otrbm.compare.regions import assign_regions
    from otrbm.viz.regions import render_regions
    from otrbm.viz.render import render_scalar

    mesh, r = shared_heart(3.0), shared_fibers(3.0)
    seg = assign_regions(r.to_mesh(mesh)).segment
    out = render_regions(mesh, seg, tmp_path / "r.png", window_size=(1200, 500))
    img = _check_png(out, (1200 + 760, 500), 0.25)
    assert _saturated(img) > 0.1
    _check_png(render_scalar(mesh, r.depth, tmp_path / "s.png", "depth", window_size=(900, 420)), (900, 420))


def test_pictures_give_vtk_its_warning_display_back(tmp_path):
    # the plotter silences VTK's global warnings while it renders headless; afterwards the caller's setting is
    # back (otrbm's file checks read VTK's messages, and a user's own VTK code should see them too)
    from vtkmodules.vtkCommonCore import vtkObject

    from otrbm.viz.render import render_scalar

    mesh, r = shared_heart(3.0), shared_fibers(3.0)
    shown = vtkObject.GetGlobalWarningDisplay()
    try:
        for setting in (1, 0):
            vtkObject.SetGlobalWarningDisplay(setting)
            render_scalar(mesh, r.depth, tmp_path / f"s{setting}.png", "depth", window_size=(300, 200))
            assert vtkObject.GetGlobalWarningDisplay() == setting
        vtkObject.SetGlobalWarningDisplay(1)
        with pytest.raises(ValueError):  # a failed render still closes the plotter and restores the setting
            pl = scene.plotter(window_size=(100, 100))
            try:
                raise ValueError("drawing failed")
            finally:
                scene.close(pl)
        assert vtkObject.GetGlobalWarningDisplay() == 1
    finally:
        vtkObject.SetGlobalWarningDisplay(shown)


def test_cli_png_options(tmp_path):
    heart = tmp_path / "heart.vtu"
    write_mesh(shared_heart(3.0), heart)
    fib, png = tmp_path / "fib.vtu", tmp_path / "fib.png"
    assert main(["fibers", str(heart), "-o", str(fib), "--png", str(png), "-q"]) == 0
    _check_png(png, (1500, 1180), 0.3)
    assert "fiber" in read_mesh(fib).point_data
    act, act_png = tmp_path / "act.vtu", tmp_path / "act.png"
    assert main(["simulate", str(fib), "--model", "eikonal", "--stimulus-tag", "lv_apex", "-o", str(act),
                 "--png", str(act_png), "-q"]) == 0
    _check_png(act_png, (640 * 3 + 150, 760))
    assert main(["regions", str(fib), "-o", str(tmp_path / "seg.vtu"), "--png", str(tmp_path / "seg.txt")]) == 2
    assert not (tmp_path / "seg.vtu").exists()  # a bad --png name is refused before any work
    _paraview_script_names_exist(fib, tmp_path)


def _paraview_script_names_exist(fib, tmp_path):
    """scripts/paraview_fibers.py (README "ParaView") names arrays an otrbm file really has; it runs where
    pvpython is installed."""
    import shutil
    import subprocess
    from pathlib import Path

    import pyvista as pv

    script = Path(__file__).resolve().parents[1] / "scripts" / "paraview_fibers.py"
    text = script.read_text(encoding="utf-8")
    compile(text, str(script), "exec")
    grid = pv.read(fib)
    kind = np.asarray(grid.cell_data["cell_kind"])
    assert (kind == 0).sum() == read_mesh(fib).n_tets and set(np.unique(kind)) <= {0, 1, 2}
    for name in ("helix", "fiber", "segment" if "segment" in grid.point_data else "helix"):
        assert name in grid.point_data and f'"{name}"' in text
    pvpython = shutil.which("pvpython")
    if pvpython:
        shot = tmp_path / "pv.png"
        subprocess.run([pvpython, str(script), str(fib), "--screenshot", str(shot)], check=True, timeout=300)
        _check_png(shot, (1600, 1000), 0.05)
