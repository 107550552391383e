"""Angles between fibre fields and their regional statistics.

Fibres are axes, not arrows: the angle between two at a node is
``arccos |f_A · f_B|`` in degrees, in [0°, 90°] (method notes §5). Regional
statistics are the mean and the standard deviation (population, ``ddof = 0``) of
that angle over the nodes of each region, optionally weighted by nodal volume
(each node's share of its tetrahedra, a quarter of each) so that a non-uniform
mesh does not over-count its fine parts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import OtrbmError


@dataclass(frozen=True)
class RegionStats:
    """Statistics of the angle difference (degrees) over one region."""

    n: int
    mean: float
    sd: float
    median: float
    p95: float

    def as_dict(self) -> dict:
        return {"n": self.n, "mean": self.mean, "sd": self.sd, "median": self.median, "p95": self.p95}


def angle_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-row angle (degrees, [0, 90]) between two (N, 3) fields of axes: arccos |a·b|.

    Rows are normalised first; computed as atan2(|a×b|, |a·b|), the same angle as
    :func:`otrbm.rules.rotation.axis_angle_deg` without arccos's loss of precision
    near 0°. Raises :class:`OtrbmError` on shape mismatch or a
    zero/non-finite row (an undefined direction has no angle).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise OtrbmError(
            f"fibre fields must both be (N, 3) with the same N; got {a.shape} and {b.shape}. "
            "Fix: compare fields on the same mesh, or interpolate one onto the other"
        )
    for name, v in (("first", a), ("second", b)):
        norm = np.linalg.norm(v, axis=1)
        bad = ~np.isfinite(norm) | (norm == 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise OtrbmError(
                f"the {name} fibre field has {int(bad.sum())} zero or non-finite vectors (e.g. node {i}). "
                "Fix: repair the field (every node needs a direction) or mask those nodes"
            )
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    # atan2(|a×b|, |a·b|) = arccos|a·b|, but accurate near 0° too
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.abs(np.einsum("ij,ij->i", a, b))))


def nodal_volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Lumped nodal volume (mm³): a quarter of every tetrahedron a node belongs to."""
    p0 = points[tets[:, 0]]
    vol = np.abs(np.einsum("ij,ij->i", points[tets[:, 1]] - p0,
                           np.cross(points[tets[:, 2]] - p0, points[tets[:, 3]] - p0))) / 6.0
    return np.bincount(tets.reshape(-1), weights=np.repeat(vol / 4.0, 4), minlength=len(points))


def regional_stats(values: np.ndarray, segment: np.ndarray, weights: np.ndarray | None = None,
                   valid: np.ndarray | None = None, segments: list[int] | tuple[int, ...] = tuple(range(1, 33))
                   ) -> dict[int, RegionStats | None]:
    """Mean, SD (ddof 0), median and 95th percentile of ``values`` per segment.

    ``weights`` (N,) weight the mean and SD (not the median/percentile, which are
    of the nodes); ``valid`` (N,) bool excludes nodes (and NaN values are always
    excluded). A segment without a valid node maps to ``None``.
    """
    v = np.asarray(values, dtype=np.float64)
    seg = np.asarray(segment).astype(np.int64)
    ok = np.isfinite(v) if valid is None else (np.asarray(valid, dtype=bool) & np.isfinite(v))
    w = np.ones_like(v) if weights is None else np.asarray(weights, dtype=np.float64)
    size = max(int(seg.max(initial=0)), max(segments, default=0)) + 1
    sw = np.bincount(seg[ok], weights=w[ok], minlength=size)
    swx = np.bincount(seg[ok], weights=(w * v)[ok], minlength=size)
    count = np.bincount(seg[ok], minlength=size)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = swx / sw
        dev = np.where(ok, v - mean[seg], 0.0)
        var = np.bincount(seg[ok], weights=(w * dev * dev)[ok], minlength=size) / sw
    # medians / percentiles: sort once by (segment, value)
    order = np.lexsort((v[ok], seg[ok]))
    sv, ss = v[ok][order], seg[ok][order]
    starts = np.searchsorted(ss, np.arange(size))
    out: dict[int, RegionStats | None] = {}
    for s in segments:
        c = int(count[s])
        if c == 0 or sw[s] <= 0:
            out[s] = None
            continue
        chunk = sv[starts[s]:starts[s] + c]
        out[s] = RegionStats(n=c, mean=float(mean[s]), sd=float(np.sqrt(max(var[s], 0.0))),
                             median=float(np.median(chunk)), p95=float(np.percentile(chunk, 95)))
    return out


def summary_stats(values: np.ndarray, valid: np.ndarray | None = None) -> dict[str, float]:
    """Mean, SD, median, 95th percentile and max of the finite (and ``valid``) values."""
    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(v) if valid is None else (np.asarray(valid, dtype=bool) & np.isfinite(v))
    v = v[ok]
    if len(v) == 0:
        return {"n": 0}
    return {"n": int(len(v)), "mean": float(v.mean()), "sd": float(v.std()), "median": float(np.median(v)),
            "p95": float(np.percentile(v, 95)), "max": float(v.max())}
