"""Thin walls kept closed on the way from a label image to a surface (:func:`otrbm.meshing.image.segment_surface`).

Marching cubes on every ``step``-th voxel steps over a wall thinner than its grid in places, and at one voxel the
smoothing takes a one-voxel wall below the level: holes through the wall, the blood pool open to the outside
(:mod:`otrbm.mesh.wall_holes`). :func:`thin_wall` selects the voxels such walls are made of, which
:func:`~otrbm.meshing.image_surface.iso_surface` then keeps inside; :func:`wall_gaps` the unlabelled voxels where a
blood pool touches the outside through a wall thinner than the voxels. docs/methods/images.md, step 4.
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage as ndi

from ..io.images import LabelImage
from .image_labels import VALVE_LABELS, VESSEL_BAND, ValvePlane


def thin_wall(masks: dict[str, np.ndarray], gaps: np.ndarray, step: int) -> np.ndarray | None:
    """The myocardium (and ``gaps``) within ⌈``step``/2⌉ voxels (chessboard) of both a blood pool and the outside
    (voxels of no label), not next to a vessel or atrium label: a wall between them about ``step`` voxels thick
    or thinner, which marching cubes on every ``step``-th voxel can step over (at one voxel: which the smoothing
    can take below the level). None without blood pools. See docs/methods/images.md, step 4."""
    blood = [masks[k] for k in ("lv_blood", "rv_blood") if k in masks]
    if not blood:
        return None
    wall = masks["myo"] | gaps
    outside = ~(np.logical_or.reduce(list(masks.values())) | gaps)
    reach = (step + 1) // 2
    thin = wall & _near(np.logical_or.reduce(blood), reach) & _near(outside, reach)
    vessels = [masks[vessel] for _, vessel in VALVE_LABELS.values() if vessel in masks]
    if vessels:  # the wall ends at its vessel or atrium: its rim is found there, from the labels (step 5)
        thin &= ~_near(np.logical_or.reduce(vessels), 1)
    return thin


def _near(mask: np.ndarray, reach: int) -> np.ndarray:
    """Voxels within ``reach`` voxels (chessboard) of ``mask``: its dilation by a (2·reach + 1)³ cube, as three
    one-dimensional maximum filters (the same as ``reach`` dilations by a 3³ cube; 2.5-3.7x faster on a 7 M-voxel
    box)."""
    return ndi.maximum_filter(mask, size=2 * reach + 1, mode="constant", cval=False)


def wall_gaps(img: LabelImage, masks: dict[str, np.ndarray], offset: np.ndarray, planes: dict[str, ValvePlane],
              notes: list[str]) -> np.ndarray:
    """Unlabelled voxels that touch a blood pool (6-neighbours) away from the valves: gaps in a wall thinner than
    the voxels, where the blood would reach the outside. They are kept inside the surface as myocardium (noted).
    Within ``VESSEL_BAND`` of a valve plane's orifice the pool may touch the outside (a vessel label narrower than
    its orifice): left open. None are found without blood pools."""
    blood = [masks[k] for k in ("lv_blood", "rv_blood") if k in masks]
    gaps = np.zeros_like(masks["myo"])
    if not blood:
        return gaps
    labelled = np.logical_or.reduce(list(masks.values()))
    idx = np.argwhere(ndi.binary_dilation(np.logical_or.reduce(blood)) & ~labelled)
    x = img.world(idx + offset)
    at_valve = np.zeros(len(idx), dtype=bool)
    for plane in planes.values():
        at_valve |= (np.abs(plane.distance(x)) <= VESSEL_BAND) & (plane.radial(x) <= plane.reach(img.spacing.min()))
    idx = idx[~at_valve]
    gaps[tuple(idx.T)] = True
    if len(idx):
        notes.append(f"{len(idx)} unlabelled voxels touching a blood pool away from the valves (gaps in a wall "
                     "thinner than the voxels) were taken as myocardium")
    return gaps
