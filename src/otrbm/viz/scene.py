"""Shared pieces of the 3-D pictures: the heart's own view frame, cameras, surfaces, labels, triad, colour bars.

Every picture is drawn in the heart's frame (:func:`heart_view`): the mesh is moved so that
its centre is the origin and turned so that x is the septal direction s (LV → RV), y the
anterior direction a and z the long axis ℓ (apex → base) of
:func:`otrbm.mesh.anatomy.anatomical_frame`. Named views (:data:`VIEWS`) are then the
same on every heart: "anterior" looks at the front with the base up (the RV on the left
of the picture, as on a chest X-ray), "base" looks down onto the valves with the front
up, and so on. A mesh without the tags the frame needs falls back to its own x, y, z
(the triad then says x, y, z). Cameras are parallel projections fitted to the heart.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_path
from ..mesh.core import Mesh

#: view name -> (camera direction, up) in the heart frame (x septal → RV, y anterior, z base); the views are
#: tilted by about 15° (from above for the side views, from the front for the base and apex views), which
#: shows the heart's depth and keeps every arrow of the triad visible
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "anterior": ((0.0, 0.97, 0.26), (0.0, 0.0, 1.0)),
    "posterior": ((0.0, -0.97, 0.26), (0.0, 0.0, 1.0)),
    "base": ((0.0, 0.26, 0.97), (0.0, 1.0, 0.0)),
    "apex": ((0.0, 0.26, -0.97), (0.0, 1.0, 0.0)),
    "right": ((0.97, 0.0, 0.26), (0.0, 0.0, 1.0)),
    "left": ((-0.97, 0.0, 0.26), (0.0, 0.0, 1.0)),
    "outflow": ((0.0, 0.72, 0.69), (0.0, -0.69, 0.72)),
}
#: what the views are called in the pictures
VIEW_NAMES = {"anterior": "anterior", "posterior": "posterior (inferior)", "base": "from the base (anterior up)",
              "apex": "from the apex (anterior up)", "right": "RV free wall", "left": "LV free wall",
              "outflow": "outflow tracts, from above-anterior"}
#: width of a character and height of a line of pyvista's text, in font sizes (pixels per point)
CHAR_WIDTH, LINE_HEIGHT = 1.0, 2.3
#: neutral colour of opaque surfaces
SURFACE = "#d4d4d4"
#: lighting of coloured surfaces (more ambient light than VTK's default: the colours stay readable)
LIT = {"ambient": 0.3, "diffuse": 0.75, "specular": 0.05}


@dataclass(frozen=True)
class HeartView:
    """The rotation into the heart frame: ``x_view = rotation @ (x - centre)``."""

    rotation: np.ndarray
    """(3, 3) rows: the directions that become x, y, z of the picture"""
    centre: np.ndarray
    triad: tuple[str, str, str]
    """labels of the x, y, z arrows of the orientation triad"""
    anatomical: bool
    """True when the frame is the heart's own (False: the mesh's x, y, z)"""
    note: str = ""

    def points(self, pts: np.ndarray) -> np.ndarray:
        """Points (mm) in the picture frame."""
        return (np.asarray(pts, dtype=np.float64) - self.centre) @ self.rotation.T

    def vectors(self, v: np.ndarray) -> np.ndarray:
        """Directions in the picture frame."""
        return np.asarray(v, dtype=np.float64) @ self.rotation.T


def heart_view(mesh: Mesh) -> HeartView:
    """The picture frame of ``mesh`` (module docstring); a mirrored mesh stays mirrored (a proper rotation)."""
    from ..errors import OtrbmError
    from ..mesh.anatomy import anatomical_frame

    pts = mesh.points
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    try:
        frame = anatomical_frame(mesh)
        if frame.mirrored:
            frame = anatomical_frame(mesh, mirrored=True)
    except (OtrbmError, KeyError, ValueError, np.linalg.LinAlgError):
        return HeartView(np.eye(3), centre, ("x", "y", "z"), False, "the mesh's own axes (no anatomical tags)")
    ell, a = frame.long_axis, frame.anterior
    x = np.cross(a, ell)  # = s for a right-handed heart, -s (RV -> LV) for a mirrored one
    rot = np.stack([x, a, ell])
    centre = 0.5 * (pts @ rot.T).min(axis=0) + 0.5 * (pts @ rot.T).max(axis=0)
    centre = centre @ rot  # the centre of the heart's box in its own frame, back in mesh coordinates
    triad = ("LV" if frame.mirrored else "RV", "ANT", "BASE")
    note = "mirrored anatomy: the RV is on the right in the anterior view" if frame.mirrored else ""
    return HeartView(rot, centre, triad, True, note)


def plotter(window_size=(1600, 900), shape=(1, 1), **kwargs):
    """An off-screen pyvista plotter on a white background; end it with :func:`save` or :func:`close`.

    VTK's global warning display is off until then (it would print "bad X server connection" when
    headless); :func:`close` gives it back the setting it had.
    """
    import pyvista as pv
    from vtkmodules.vtkCommonCore import vtkObject

    shown = vtkObject.GetGlobalWarningDisplay()
    vtkObject.GlobalWarningDisplayOff()
    pv.OFF_SCREEN = True
    pl = pv.Plotter(off_screen=True, window_size=list(window_size), shape=shape, border=False, **kwargs)
    pl._otrbm_warning_display = shown
    pl.set_background("white")
    pl.ren_win.SetMultiSamples(0)  # MSAA costs seconds in software rendering; save() supersamples instead
    return pl


def close(pl) -> None:
    """Close a :func:`plotter` and give VTK's global warning display back the setting it had before it."""
    from vtkmodules.vtkCommonCore import vtkObject

    try:
        pl.close()
    finally:
        shown = getattr(pl, "_otrbm_warning_display", None)
        if shown is not None:
            vtkObject.SetGlobalWarningDisplay(shown)


def screenshot(pl) -> np.ndarray:
    """The plotter's picture (H, W, 3 or 4) as an array; the plotter is closed (:func:`close`)."""
    try:
        return np.asarray(pl.screenshot(return_img=True))
    finally:
        close(pl)


def save(pl, path, palette: bool = True) -> Path:
    """Write the plotter's picture to ``path`` (PNG, atomically; see :func:`save_image`) and close it."""
    return save_image(screenshot(pl), path, palette)


def save_image(img: np.ndarray, path, palette: bool = True) -> Path:
    """Write an (H, W, 3 or 4) image to ``path`` (PNG, atomically).

    ``palette``: store 256 colours with Floyd–Steinberg dithering (a third of the size of
    full colour and no visible banding on shaded surfaces).
    """
    from PIL import Image

    path = Path(path)
    im = Image.fromarray(np.ascontiguousarray(np.asarray(img)[..., :3], dtype=np.uint8))
    if palette:
        im = im.quantize(palette=im.quantize(colors=256, method=Image.Quantize.FASTOCTREE),
                         dither=Image.Dither.FLOYDSTEINBERG)
    with atomic_path(path, suffix=".png") as tmp:
        im.save(tmp, format="PNG", compress_level=6)
    return path


def figure_image(fig) -> np.ndarray:
    """The (H, W, 3) pixels of a matplotlib figure (drawn on an Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def poly(points: np.ndarray, triangles: np.ndarray):
    """A pyvista surface of ``triangles`` over ``points``."""
    import pyvista as pv

    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    return pv.PolyData(np.asarray(points, dtype=np.float64), np.column_stack([np.full(len(tri), 3), tri]).ravel())


def boundary_triangles(mesh: Mesh) -> np.ndarray:
    """(K, 3) the faces no two tetrahedra share (the closed wall surface), ordered with outward normals."""
    t = mesh.tets
    idx = ((0, 1, 2, 3), (0, 1, 3, 2), (0, 2, 3, 1), (1, 2, 3, 0))
    faces = np.concatenate([t[:, list(i[:3])] for i in idx])
    opposite = np.concatenate([t[:, i[3]] for i in idx])
    key = np.sort(faces, axis=1).astype(np.int64)
    n = int(mesh.n_points) + 1
    _, first, count = np.unique((key[:, 0] * n + key[:, 1]) * n + key[:, 2], return_index=True, return_counts=True)
    keep = first[count == 1]
    faces, opposite = faces[keep], opposite[keep]
    p = mesh.points
    n = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    inward = np.einsum("ij,ij->i", n, p[opposite] - p[faces[:, 0]]) > 0
    faces[inward] = faces[inward][:, [0, 2, 1]]
    return faces


def tag_nodes(mesh: Mesh, *tags: str) -> np.ndarray:
    """Nodes of the present ``tags`` (empty when none is)."""
    parts = [mesh.nodes(t) for t in tags if mesh.has_tag(t)]
    return np.unique(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)


def bar_plotter(n_panels: int, rows: int = 1, window_size=(1900, 900), bar_weight: float = 0.28):
    """A plotter with ``n_panels`` views in ``rows`` rows and a narrow column on the right for the colour bar
    (:func:`add_bar_panel`); select view ``i`` with ``pl.subplot(*divmod(i, cols))``. Returns ``(pl, cols)``."""
    cols = -(-n_panels // rows)
    groups = [(np.s_[:], cols)] if rows > 1 else None
    pl = plotter(window_size=window_size, shape=(rows, cols + 1), col_weights=[1] * cols + [bar_weight],
                 groups=groups)
    return pl, cols


def add_bar_panel(pl, cols: int, cmap, clim: tuple[float, float], step: float, title: str, fmt: str = "%.0f",
                  annotations: dict[float, str] | None = None) -> None:
    """The colour bar in the right-hand column of a :func:`bar_plotter`."""
    import pyvista as pv

    pl.subplot(0, cols)
    dummy = pv.PolyData(np.zeros((2, 3)))
    dummy["c"] = np.array(clim, dtype=np.float64)
    pl.add_mesh(dummy, scalars="c", cmap=cmap, clim=clim, opacity=0.0, show_scalar_bar=False,
                annotations=annotations)
    add_colorbar(pl, title, clim, step, fmt=fmt, vertical=True)


def set_camera(pl, view: str, pts: np.ndarray, margin: float = 1.06, top_px: float = 44.0) -> None:
    """Parallel camera along the named ``view`` (:data:`VIEWS`), fitted to ``pts`` (picture frame) in the
    current panel (its width / height taken from the panel's share of the window), leaving ``top_px`` pixels free
    at the top for the title."""
    d, up = (np.asarray(v, dtype=np.float64) for v in VIEWS[view])
    d /= np.linalg.norm(d)
    up = up - (up @ d) * d
    up /= np.linalg.norm(up)
    right = np.cross(-d, up)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    focus = 0.5 * (lo + hi)
    rel = pts - focus
    u, r = rel @ up, rel @ right
    focus = focus + 0.5 * (u.max() + u.min()) * up + 0.5 * (r.max() + r.min()) * right  # centred on screen
    half_h, half_w = 0.5 * float(np.ptp(u)), 0.5 * float(np.ptp(r))
    pw, ph = panel_pixels(pl)
    free = min(max(top_px / max(ph, 1.0), 0.0), 0.3)  # the share of the height kept for the title
    aspect = pw / max(ph * (1.0 - free), 1e-9)
    scale = margin * max(half_h, half_w / max(aspect, 1e-6)) / (1.0 - free)  # the heart fills the rest
    focus = focus + free * scale * up  # ... and sits below the title
    extent = float(np.linalg.norm(hi - lo))
    pl.camera_position = [tuple(focus + 2.0 * extent * d), tuple(focus), tuple(up)]
    pl.camera.parallel_projection = True
    pl.camera.parallel_scale = scale
    pl.camera.clipping_range = (0.1 * extent, 4.0 * extent)


def toward(view: str) -> np.ndarray:
    """Unit vector from the heart to the camera of ``view`` (picture frame)."""
    d = np.asarray(VIEWS[view][0], dtype=np.float64)
    return d / np.linalg.norm(d)


def add_triad(pl, hv: HeartView, size: float = 0.2) -> None:
    """The orientation triad of the heart frame in the lower-left corner of the current panel."""
    axes = pl.add_axes(xlabel=hv.triad[0], ylabel=hv.triad[1], zlabel=hv.triad[2], line_width=4, color="black",
                       viewport=(0.0, 0.0, size, size))
    for cap in (axes.GetXAxisCaptionActor2D(), axes.GetYAxisCaptionActor2D(), axes.GetZAxisCaptionActor2D()):
        cap.GetTextActor().SetTextScaleModeToNone()
        prop = cap.GetCaptionTextProperty()
        prop.SetFontSize(17)
        prop.ItalicOff()
        prop.BoldOn()
        prop.ShadowOff()
        prop.SetColor(0.1, 0.1, 0.1)


def panel_pixels(pl) -> tuple[float, float]:
    """Width and height (pixels) of the current panel."""
    x0, y0, x1, y1 = pl.renderer.GetViewport()
    width, height = pl.window_size
    return (x1 - x0) * width, (y1 - y0) * height


def fit_font(lines: list[str], width_px: float, size: int, smallest: int = 8) -> int:
    """The largest font size up to ``size`` at which the longest of ``lines`` fits ``width_px`` (measured off-screen:
    a character of pyvista's text is about as wide as the font size in pixels, a line about 1.9 sizes high)."""
    longest = max((len(t) for t in lines), default=1)
    return int(max(smallest, min(size, 0.96 * width_px / (CHAR_WIDTH * max(longest, 1)))))


def add_title(pl, text: str, size: int = 15, note: str = "") -> None:
    """A panel title in its upper-left corner and an optional smaller ``note`` under it (wrapped to the panel),
    both shrunk to fit the panel's width and kept inside its top edge."""
    import textwrap

    pw, ph = panel_pixels(pl)
    size = fit_font([text], pw, size)
    pl.add_text(text, position=(0.012, 1.0 - LINE_HEIGHT * size / ph), viewport=True, font_size=size,
                color="black")
    if note:
        small = max(8, int(0.75 * size))
        lines = textwrap.wrap(note, width=max(int(0.96 * pw / (CHAR_WIDTH * small)), 20))
        top = 1.0 - (LINE_HEIGHT * size + 0.2 * small) / ph
        pl.add_text("\n".join(lines), position=(0.012, top - LINE_HEIGHT * small * len(lines) / ph),
                    viewport=True, font_size=small, color="#333333")


def add_labels(pl, points: np.ndarray, texts: list[str], size: int = 20, dark: bool = True) -> None:
    """Text labels on boxes, always drawn on top."""
    if not len(texts):
        return
    pl.add_point_labels(np.asarray(points, dtype=np.float64).reshape(-1, 3), texts, font_size=size, bold=True,
                        text_color="white" if dark else "black", shape_color="#222222" if dark else "white",
                        shape_opacity=0.72, show_points=False, always_visible=True, margin=4)


def chamber_labels(mesh: Mesh, hv: HeartView) -> tuple[np.ndarray, list[str]]:
    """Anchors (picture frame) and texts of the LV, RV, LVOT and RVOT labels (those the tags allow).

    The ventricles are labelled in the body of their cavity, the outflow tracts just above their
    valve and pushed apart sideways (LVOT towards the LV, RVOT towards the RV), so that no view
    puts one on the other.
    """
    pts = hv.points(mesh.points)
    out, texts = [], []
    span = float(np.ptp(pts, axis=0).max()) if len(pts) else 1.0
    for text, tag in (("LV", "lv_endo"), ("RV", "rv_endo")):
        nodes = tag_nodes(mesh, tag)
        if len(nodes):
            p = pts[nodes]
            body = p[p[:, 2] < np.quantile(p[:, 2], 0.6)]  # below the valves: the body of the cavity
            out.append(body.mean(axis=0))
            texts.append(text)
    side = 1.0 if hv.triad[0] == "RV" else -1.0
    for text, tag, sign in (("LVOT", "av", -side), ("RVOT", "pv", side)):
        nodes = tag_nodes(mesh, tag)
        if len(nodes):
            out.append(pts[nodes].mean(axis=0) + np.array([0.06 * sign * span, 0.0, 0.05 * span]))
            texts.append(text)
    return np.asarray(out).reshape(-1, 3), texts


def nice_step(span: float, max_ticks: int = 8) -> float:
    """A round tick step (1, 2, 2.5, 5 × 10^k) giving at most ``max_ticks`` intervals over ``span``."""
    if not np.isfinite(span) or span <= 0:
        return 1.0
    raw = span / max(max_ticks, 1)
    k = 10.0 ** np.floor(np.log10(raw))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * k >= raw - 1e-12:
            return float(m * k)
    return float(10.0 * k)


def fitted_range(lo: float, hi: float, step: float | None = None, max_ticks: int = 8) -> tuple[float, float, float]:
    """``(lo', hi', step)``: the range widened to whole steps, so that every tick of the bar is a round number."""
    step = step or nice_step(hi - lo, max_ticks)
    a, b = np.floor(lo / step + 1e-9) * step, np.ceil(hi / step - 1e-9) * step
    if b <= a:
        b = a + step
    while (b - a) / step > max_ticks:
        step *= 2.0
        a, b = np.floor(lo / step + 1e-9) * step, np.ceil(hi / step - 1e-9) * step
    return float(a), float(b), float(step)


def add_colorbar(pl, title: str, clim: tuple[float, float], step: float, fmt: str = "%.0f",
                 vertical: bool = False) -> None:
    """A scalar bar for the last mesh drawn with ticks every ``step`` over ``clim`` (they land on round values)."""
    n = int(round((clim[1] - clim[0]) / step)) + 1
    kw = dict(vertical=True, position_x=0.2, position_y=0.15, width=0.6, height=0.7) if vertical else \
        dict(vertical=False, position_x=0.2, position_y=0.03, width=0.6, height=0.1)
    if vertical and " " in title and len(title) > 10:  # a narrow column: the title on two lines
        title = title.replace(" ", "\n", 1)
    pw, _ = panel_pixels(pl)
    width = pw if vertical else 0.6 * pw
    title_size = fit_font(title.split("\n"), width, 20)
    labels = [fmt % v for v in np.linspace(clim[0], clim[1], n)]
    label_size = fit_font(labels, 0.55 * width if vertical else width / max(n, 1), 18)
    bar = pl.add_scalar_bar(title=title, n_labels=n, fmt=fmt, color="black", title_font_size=title_size,
                            label_font_size=label_size, unconstrained_font_size=True, **kw)
    bar.GetTitleTextProperty().BoldOff()
    bar.GetLabelTextProperty().BoldOff()
    bar.SetBarRatio(0.25 if vertical else 0.35)


def helix_cmap():
    """A cyclic colour map for helix angles in [-90, 90]° (±90, longitudinal, meet in purple): LV epicardial
    angles (-60) blue, circumferential (0) gold, LV endocardial (+60) red; all dark enough to read on grey."""
    from matplotlib.colors import LinearSegmentedColormap

    anchors = ["#6a3d9a", "#1f5fbf", "#159e9e", "#d9a400", "#ef7a12", "#cc2222", "#6a3d9a"]
    return LinearSegmentedColormap.from_list("helix", anchors, N=256)


def spread(points: np.ndarray, spacing: float, seed: int = 0) -> np.ndarray:
    """Indices of ``points`` about ``spacing`` apart: one random point per occupied cube of that size."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    lo = points.min(axis=0)
    cell = np.floor((points - lo) / max(spacing, 1e-9)).astype(np.int64)
    order = np.random.default_rng(seed).permutation(len(points))
    _, first = np.unique(cell[order], axis=0, return_index=True)
    return np.sort(order[first])
