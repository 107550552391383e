"""Picture of the 32 regions (AHA 17 LV segments + 15 RV segments): 3-D views and a labelled key.

Colours say where a segment is: the hue is its sector (LV: anterior red, anteroseptal
orange, inferoseptal gold, inferior green, inferolateral teal, anterolateral blue; RV:
anterior pink, lateral brown, inferior olive, septal cyan; RVOT purples), the shade its
level (basal dark, mid, apical light; the LV apex grey). Each visible segment carries its
number. Left: the heart from the front, from behind and in a long-axis cut (the front
half removed: the septal segments); right: the bull's-eye key of
:mod:`otrbm.compare.bullseye` in the same colours, with the segment names.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..compare.bullseye import LV_CELLS, RV_CELLS
from ..compare.regions import SEGMENTS
from ..mesh.core import Mesh
from . import scene

_LV_HUES = ("#d62728", "#ff7f0e", "#d4a106", "#2ca02c", "#17a3a3", "#1f5fbf")
_RV_HUES = ("#e377c2", "#8c564b", "#a6a61c", "#17becf")
_APICAL_LV = (0, 1, 3, 5)  # apical anterior, septal, inferior, lateral take these LV hues


def _shade(colour: str, level: int) -> np.ndarray:
    """``colour`` darker (level 0, basal), as it is (1, mid) or lighter (2, apical)."""
    from matplotlib.colors import to_rgb

    c = np.asarray(to_rgb(colour))
    return c * 0.72 if level == 0 else c if level == 1 else c + (1.0 - c) * 0.45


def segment_colours() -> dict[int, np.ndarray]:
    """Segment 1–32 -> RGB (module docstring)."""
    out: dict[int, np.ndarray] = {}
    for k in range(6):
        out[1 + k], out[7 + k] = _shade(_LV_HUES[k], 0), _shade(_LV_HUES[k], 1)
    for k, hue in enumerate(_APICAL_LV):
        out[13 + k] = _shade(_LV_HUES[hue], 2)
    out[17] = np.array([0.55, 0.55, 0.55])
    for level in range(3):
        for sector in range(4):
            out[18 + 4 * level + sector] = _shade(_RV_HUES[sector], level)
    for k, c in enumerate(("#c9b3e6", "#9467bd", "#5b2c91")):
        out[30 + k] = _shade(c, 1)
    return out


def _cell_segments(segment: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Per triangle: the segment of most of its nodes (the first node's when all differ)."""
    s = segment[tri]
    return np.where(s[:, 1] == s[:, 2], s[:, 1], s[:, 0])


def _anchors(pts: np.ndarray, normals: np.ndarray, nodes: np.ndarray, segment: np.ndarray, view: str,
             lift: float) -> tuple[np.ndarray, list[str]]:
    """Label anchors: per segment, the camera-facing node nearest the mean of its camera-facing nodes."""
    d = scene.toward(view)
    out, texts = [], []
    for s in range(1, 33):
        own = nodes[segment[nodes] == s]
        facing = own[normals[own] @ d > 0.35]
        if len(facing) < max(3, 0.08 * len(own)):
            continue
        p = pts[facing]
        k = int(np.argmin(np.linalg.norm(p - p.mean(axis=0), axis=1)))
        out.append(p[k] + lift * d)
        texts.append(str(s))
    return np.asarray(out).reshape(-1, 3), texts


def _render_views(mesh: Mesh, segment: np.ndarray, window_size: tuple[int, int]) -> np.ndarray:
    """The three 3-D views as one image (H, W, 3)."""
    import pyvista as pv

    from .render import _node_normals

    hv = scene.heart_view(mesh)
    pts = hv.points(mesh.points)
    tri = scene.boundary_triangles(mesh)
    normals = _node_normals(pts, tri)
    colours = segment_colours()
    lut = np.array([colours.get(s, np.array([0.8, 0.8, 0.8])) for s in range(33)])
    edge = float(np.median(mesh.edge_lengths()))
    surf = scene.poly(pts, tri)
    surf.cell_data["rgb"] = (255 * lut[np.clip(_cell_segments(segment, tri), 0, 32)]).astype(np.uint8)
    grid = pv.UnstructuredGrid({pv.CellType.TETRA: mesh.tets}, pts)
    grid.cell_data["rgb"] = (255 * lut[np.clip(_cell_segments(segment, mesh.tets[:, :3]), 0, 32)]).astype(np.uint8)
    half = grid.clip(normal=(0.0, 1.0, 0.0), origin=(0.0, 0.0, 0.0), invert=True).extract_surface(
        algorithm="dataset_surface")
    boundary = np.unique(tri)
    pl = scene.plotter(window_size=window_size, shape=(1, 3))
    for i, (view, cut) in enumerate((("anterior", False), ("posterior", False), ("anterior", True))):
        pl.subplot(0, i)
        pl.add_mesh(half if cut else surf, scalars="rgb", rgb=True, show_scalar_bar=False, **scene.LIT)
        if cut:  # the far walls' endocardium and the cut face (the septum), both seen from the front
            near = np.flatnonzero((pts[:, 1] <= 0.0) & (pts[:, 1] > -1.2 * edge))
            endo = scene.tag_nodes(mesh, "lv_endo", "rv_endo")
            nodes = np.union1d(endo[pts[endo, 1] < -0.5 * edge], near)
            n_cut = normals.copy()
            n_cut[near] = (0.0, 1.0, 0.0)
            anchors, texts = _anchors(pts, n_cut, nodes, segment, view, 0.8 * edge)
        else:
            anchors, texts = _anchors(pts, normals, boundary, segment, view, 0.8 * edge)
        if len(texts):
            pl.add_point_labels(anchors, texts, font_size=17, bold=True, text_color="black", shape_color="white",
                                shape_opacity=0.8, show_points=False, always_visible=cut, margin=2)
        title = {0: "anterior", 1: "posterior (inferior)", 2: "long-axis cut, front half removed"}[i]
        scene.add_title(pl, title)
        scene.add_triad(pl, hv)
        scene.set_camera(pl, view, pts, margin=1.04)
    return scene.screenshot(pl)[..., :3]


def _key(ax_lv, ax_rv, ax_ot) -> None:
    """The bull's-eye key in the segment colours, numbers on the cells."""
    from matplotlib.patches import Rectangle, Wedge

    colours = segment_colours()
    for ax, cells in ((ax_lv, LV_CELLS), (ax_rv, RV_CELLS)):
        for s, (r0, r1, a0, a1) in cells.items():
            ax.add_patch(Wedge((0, 0), r1, a0, a1, width=r1 - r0, facecolor=colours[s], edgecolor="white", lw=1.2))
            rm, am = 0.5 * (r0 + r1), np.deg2rad(0.5 * (a0 + a1))
            x, y = (0.0, 0.0) if r0 == 0 and a1 - a0 >= 360 else (rm * np.cos(am), rm * np.sin(am))
            ink = "black" if colours[s] @ np.array([0.299, 0.587, 0.114]) > 0.5 else "white"
            ax.text(x, y, str(s), ha="center", va="center", fontsize=8, color=ink, fontweight="bold")
        ax.set_xlim(-1.08, 1.08)
        ax.set_ylim(-1.08, 1.08)
        ax.set_aspect("equal")
        ax.axis("off")
    for i, s in enumerate((30, 31, 32)):
        ax_ot.add_patch(Rectangle((0, i), 1, 1, facecolor=colours[s], edgecolor="white", lw=1.2))
        ink = "black" if colours[s] @ np.array([0.299, 0.587, 0.114]) > 0.5 else "white"
        ax_ot.text(0.5, i + 0.5, str(s), ha="center", va="center", fontsize=8, color=ink, fontweight="bold")
    ax_ot.set_xlim(0, 1)
    ax_ot.set_ylim(0, 3)
    ax_ot.axis("off")
    ax_lv.set_title("LV, from the apex\n(anterior up, septum left)", fontsize=9)
    ax_rv.set_title("RV, from the apex\n(anterior up, septal right)", fontsize=9)
    ax_ot.set_title("RVOT", fontsize=9)


def render_regions(mesh: Mesh, segment: np.ndarray, path: str | Path, title: str = "regions: AHA 17 + RV 15",
                   window_size: tuple[int, int] = (2100, 860)) -> Path:
    """Draw the ``segment`` (N,) map 1–32 of :func:`otrbm.compare.assign_regions` (module docstring); PNG at
    ``path``, written atomically."""
    from matplotlib.figure import Figure

    seg = np.asarray(segment).reshape(-1).astype(np.int64)
    img = _render_views(mesh, seg, window_size)
    h, w = img.shape[:2]
    key_w, head, dpi = 760, 40, 100
    fig = Figure(figsize=(key_w / dpi, h / dpi), dpi=dpi, facecolor="white")

    def box(x, y, bw, bh):  # pixels from the top-left corner of the key -> figure fractions
        return (x / key_w, 1.0 - (y + bh) / h, bw / key_w, bh / h)

    _key(fig.add_axes(box(10, head + 30, 330, 330)), fig.add_axes(box(360, head + 30, 330, 330)),
         fig.add_axes(box(700, head + 60, 50, 120)))
    names = [f"{s:>2}  {name}" for s, (name, _) in SEGMENTS.items()]
    for j, block in enumerate((names[:17], names[17:])):
        fig.text((20 + 330 * j) / key_w, 1.0 - (head + 410) / h, "\n".join(block), va="top", ha="left",
                 fontsize=9, family="monospace")
    fig.text(10 / key_w, 1.0 - 10 / h, title, fontsize=13, va="top", ha="left")
    key = scene.figure_image(fig)
    out = np.full((max(h, key.shape[0]), w + key.shape[1], 3), 255, dtype=np.uint8)
    out[:h, :w] = img
    out[:key.shape[0], w:] = key
    return scene.save_image(out, path)
