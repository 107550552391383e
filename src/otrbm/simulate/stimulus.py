"""Stimuli shared by the monodomain and the eikonal models.

A :class:`Stimulus` names *where* (one of: node indices, a point with a radius,
a mesh tag) and *when / how strong* (start ms, duration ms, amplitude 1/ms;
``None`` means "the default of the parameters"). :func:`resolve` turns it into
node indices on a mesh:

* ``nodes``: the given indices;
* ``point`` (mm) with ``radius`` (mm): every node within the radius, and at
  least the nearest node;
* ``tag``: ``mesh.nodes(tag)`` (faces and point sets).

The monodomain adds ``amplitude`` to du/dt on those nodes for
``start ≤ t < start + duration``; the eikonal sets their activation time to ``start``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..mesh.core import Mesh
from .params import EPParams


@dataclass(frozen=True)
class Stimulus:
    """Where and when to stimulate. Give exactly one of ``nodes``, ``point``, ``tag``."""

    nodes: Sequence[int] | np.ndarray | None = None
    point: Sequence[float] | np.ndarray | None = None
    tag: str | None = None
    radius: float | None = None
    """mm (point stimuli); default ``EPParams.stim_radius``"""
    start: float | None = None
    """ms; default ``EPParams.stim_start``"""
    duration: float | None = None
    """ms; default ``EPParams.stim_duration``"""
    amplitude: float | None = None
    """1/ms; default ``EPParams.stim_amplitude``"""

    def __post_init__(self) -> None:
        given = [k for k in ("nodes", "point", "tag") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ParameterError(
                f"a stimulus needs exactly one of nodes, point, tag (got {', '.join(given) or 'none'})"
            )
        for name in ("radius", "duration", "amplitude", "start"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v >= 0 and (name in ("radius", "start") or v > 0)):
                raise ParameterError(f"stimulus {name} = {v!r} is invalid. Fix: give a positive number")

    def describe(self) -> str:
        if self.tag is not None:
            return f"tag {self.tag!r}"
        if self.point is not None:
            p = ", ".join(f"{float(x):g}" for x in self.point)
            return f"point ({p})" + (f" r={self.radius:g} mm" if self.radius is not None else "")
        return f"{len(np.atleast_1d(self.nodes))} node(s)"


@dataclass(frozen=True)
class ResolvedStimulus:
    """A stimulus on a mesh: node indices and its timing in ms, amplitude 1/ms."""

    nodes: np.ndarray
    start: float
    duration: float
    amplitude: float
    label: str


def resolve(stimuli: Stimulus | Sequence[Stimulus], mesh: Mesh, p: EPParams) -> list[ResolvedStimulus]:
    """Node sets and timings of ``stimuli`` on ``mesh`` (defaults from ``p``)."""
    if isinstance(stimuli, Stimulus):
        stimuli = [stimuli]
    if not stimuli:
        raise ParameterError("no stimulus given. Fix: add a point (--stimulus x,y,z), a node or a tag")
    out = []
    for s in stimuli:
        if s.nodes is not None:
            nodes = np.unique(np.asarray(s.nodes, dtype=np.int64).reshape(-1))
            if len(nodes) == 0 or nodes.min() < 0 or nodes.max() >= mesh.n_points:
                raise ParameterError(
                    f"stimulus nodes must be indices in [0, {mesh.n_points}); got {len(nodes)} node(s)"
                    + (f" from {nodes.min()} to {nodes.max()}" if len(nodes) else "")
                )
        elif s.tag is not None:
            nodes = mesh.nodes(s.tag)
            if len(nodes) == 0:
                raise ParameterError(f"stimulus tag {s.tag!r} selects no node. Fix: use a non-empty tag")
        else:
            nodes = nodes_near(mesh.points, s.point, p.stim_radius if s.radius is None else s.radius)
        out.append(
            ResolvedStimulus(
                nodes=nodes,
                start=p.stim_start if s.start is None else float(s.start),
                duration=p.stim_duration if s.duration is None else float(s.duration),
                amplitude=p.stim_amplitude if s.amplitude is None else float(s.amplitude),
                label=s.describe(),
            )
        )
    return out


def nodes_near(points: np.ndarray, point, radius: float) -> np.ndarray:
    """Indices of the nodes within ``radius`` mm of ``point`` (at least the nearest one)."""
    x = np.asarray(point, dtype=np.float64).reshape(-1)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        raise ParameterError(f"a stimulus point needs three finite coordinates (mm), got {point!r}")
    d2 = np.einsum("ij,ij->i", points - x, points - x)
    nodes = np.flatnonzero(d2 <= radius * radius)
    if len(nodes) == 0:
        nodes = np.array([int(np.argmin(d2))])
    return nodes


def parse_point(text: str) -> Stimulus:
    """``"x,y,z"`` or ``"x,y,z:radius"`` (mm) → a point :class:`Stimulus`."""
    coords, _, radius = text.partition(":")
    try:
        xyz = [float(v) for v in coords.split(",")]
        r = float(radius) if radius else None
    except ValueError:
        raise ParameterError(f"stimulus {text!r} is not 'x,y,z' or 'x,y,z:radius' (numbers, mm)") from None
    if len(xyz) != 3:
        raise ParameterError(f"stimulus {text!r} needs three coordinates x,y,z (mm)")
    return Stimulus(point=xyz, radius=r)
