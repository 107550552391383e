"""Bull's-eye plots of regional values: the LV's 17 AHA segments and an RV panel (matplotlib, Agg).

LV panel (Cerqueira et al. 2002 layout, seen from the apex): apex cap (17) in the
centre, then the apical (13–16), mid (7–12) and basal (1–6) rings; segment 1
(anterior) at the top, the septum (2, 3, 8, 9, 14) on the left.

RV panel (the scheme of :mod:`otrbm.compare.regions`), drawn to the left of the
LV as seen from the apex: rings apical (inner) → basal (outer); sectors anterior
(top), lateral (left, the free wall's acute margin), inferior (bottom), septal
(right, facing the LV); the three RVOT parts as a column above it (proximal at the
bottom, subpulmonary at the top). Each cell shows its segment number and value.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from ..io.atomic import atomic_path

#: LV: segment -> (inner radius, outer radius, start angle, end angle) in the plot (degrees, CCW from +x)
_R = (0.0, 0.25, 0.5, 0.75, 1.0)


def _lv_cells() -> dict[int, tuple[float, float, float, float]]:
    cells = {17: (0.0, _R[1], 0.0, 360.0)}
    for k in range(6):
        cells[1 + k] = (_R[3], _R[4], 60.0 + 60.0 * k, 120.0 + 60.0 * k)
        cells[7 + k] = (_R[2], _R[3], 60.0 + 60.0 * k, 120.0 + 60.0 * k)
    for k in range(4):
        cells[13 + k] = (_R[1], _R[2], 45.0 + 90.0 * k, 135.0 + 90.0 * k)
    return cells


def _rv_cells() -> dict[int, tuple[float, float, float, float]]:
    # sectors anterior (top), lateral (left), inferior (bottom), septal (right)
    starts = {0: 45.0, 1: 135.0, 2: 225.0, 3: -45.0}
    rings = {0: (2 / 3, 1.0), 1: (1 / 3, 2 / 3), 2: (0.0, 1 / 3)}  # basal outer … apical inner
    cells = {}
    for level, (r0, r1) in rings.items():
        for sector, a0 in starts.items():
            cells[18 + 4 * level + sector] = (r0, r1, a0, a0 + 90.0)
    return cells


LV_CELLS = _lv_cells()
RV_CELLS = _rv_cells()


def plot_bullseye(values: Mapping[int, float | None], path: str | os.PathLike, title: str = "",
                  label: str = "mean angle difference (°)", vmin: float = 0.0, vmax: float = 90.0,
                  cmap: str = "viridis") -> None:
    """Write a PNG with the LV bull's-eye and the RV panel coloured by ``values[segment]``.

    ``values`` maps segment numbers 1–32 to a number or ``None`` (drawn grey, "–").
    The file is written atomically.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle, Wedge

    norm = Normalize(vmin=vmin, vmax=vmax)
    cm = plt.get_cmap(cmap)
    fig = plt.figure(figsize=(11, 5.6), dpi=110)
    ax_rv = fig.add_axes((0.02, 0.06, 0.36, 0.72))
    ax_ot = fig.add_axes((0.30, 0.74, 0.10, 0.17))
    ax_lv = fig.add_axes((0.42, 0.06, 0.44, 0.88))
    cax = fig.add_axes((0.89, 0.15, 0.02, 0.7))

    def colour(s: int):
        v = values.get(s)
        return (0.8, 0.8, 0.8, 1.0) if v is None or not np.isfinite(v) else cm(norm(v))

    def text(s: int) -> str:
        v = values.get(s)
        return f"{s}\n–" if v is None or not np.isfinite(v) else f"{s}\n{v:.1f}"

    def ink(s: int) -> str:
        v = values.get(s)
        if v is None or not np.isfinite(v):
            return "black"
        r, g, b, _ = cm(norm(v))
        return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"

    for ax, cells in ((ax_lv, LV_CELLS), (ax_rv, RV_CELLS)):
        for s, (r0, r1, a0, a1) in cells.items():
            ax.add_patch(Wedge((0, 0), r1, a0, a1, width=r1 - r0, facecolor=colour(s), edgecolor="white", lw=1.5))
            if r0 == 0 and a1 - a0 >= 360:
                x, y = 0.0, 0.0
            else:
                rm, am = 0.5 * (r0 + r1), np.deg2rad(0.5 * (a0 + a1))
                x, y = rm * np.cos(am), rm * np.sin(am)
            ax.text(x, y, text(s), ha="center", va="center", fontsize=8, color=ink(s))
        ax.set_xlim(-1.08, 1.08)
        ax.set_ylim(-1.08, 1.08)
        ax.set_aspect("equal")
        ax.axis("off")
    ax_lv.set_title("LV (AHA 17, seen from the apex)", fontsize=10)
    ax_lv.text(-1.06, 0, "septum", rotation=90, ha="center", va="center", fontsize=8)
    ax_lv.text(0, 1.05, "anterior", ha="center", va="bottom", fontsize=8)
    ax_lv.text(0, -1.05, "inferior", ha="center", va="top", fontsize=8)
    ax_rv.set_title("RV (12 + RVOT 3)", fontsize=10)
    ax_rv.text(0, -1.08, "RV: basal (outer) → apical (inner)", ha="center", va="top", fontsize=8)
    ax_rv.text(1.06, 0, "septal", rotation=90, ha="center", va="center", fontsize=8)
    ax_rv.text(-1.06, 0, "lateral", rotation=90, ha="center", va="center", fontsize=8)
    for i, s in enumerate((30, 31, 32)):
        ax_ot.add_patch(Rectangle((0, i), 1, 1, facecolor=colour(s), edgecolor="white", lw=1.5))
        ax_ot.text(0.5, i + 0.5, text(s).replace("\n", ": "), ha="center", va="center", fontsize=8, color=ink(s))
    ax_ot.set_xlim(0, 1)
    ax_ot.set_ylim(0, 3)
    ax_ot.axis("off")
    ax_ot.set_title("RVOT (top: subpulmonary)", fontsize=8)
    fig.colorbar(ScalarMappable(norm=norm, cmap=cm), cax=cax, label=label)
    if title:
        fig.text(0.01, 0.99, title, fontsize=11, ha="left", va="top")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
