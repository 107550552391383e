"""Mesh validation with actionable messages.

:func:`check_mesh` runs every check and returns a :class:`CheckReport`; the
mesh it returns has inverted tetrahedra re-oriented (the one problem that is
safe to fix automatically; the report says so). :func:`validate` raises
:class:`~otrbm.errors.MeshError` (or :class:`~otrbm.errors.LabelError`) on the
first unusable problem. :func:`clean_mesh` removes unreferenced nodes and merges
duplicate nodes for users who want them fixed.

Each message names the problem, the count, an example location and the fix.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import LabelError, MeshError, fmt_mm
from . import plausibility
from .core import Mesh
from .topology import TET_EDGES, TetFaces, tet_components
from .wall_holes import wall_hole_finding

#: tets whose normalised volume 6√2·V / l_rms³ (1 for a regular tet) is below this are degenerate
DEGENERATE_QUALITY = 1e-6


@dataclass(frozen=True)
class CheckIssue:
    """One finding: ``severity`` is ``"error"`` (unusable), ``"fixed"`` or ``"warning"``."""

    code: str
    severity: str
    count: int
    message: str


@dataclass
class CheckReport:
    """All findings of :func:`check_mesh`."""

    issues: list[CheckIssue] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when no finding is an error."""
        return not self.errors

    @property
    def errors(self) -> list[CheckIssue]:
        return [i for i in self.issues if i.severity == "error"]

    def add(self, code: str, severity: str, count: int, message: str) -> None:
        self.issues.append(CheckIssue(code, severity, int(count), message))

    def raise_if_unusable(self) -> None:
        """Raise the first error as an exception (LabelError for tags, MeshError otherwise)."""
        for issue in self.errors:
            cls = LabelError if issue.code in ("missing_tag", "surface_sense") else MeshError
            raise cls(issue.message)

    def __str__(self) -> str:
        if not self.issues:
            return "ok: no problems found"
        return "\n".join(f"{i.severity}: {i.message}" for i in self.issues)


_CHUNK = 16_384  # tets per chunk: the temporaries stay in cache (volumes + qualities 1.1–1.7 s -> 0.6 s at 384 k tets)


def tet_measures(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed volumes det[x1-x0, x2-x0, x3-x0]/6 (mm³) and qualities (:func:`tet_quality`) per tet, in one pass."""
    m = len(tets)
    vol, q = np.empty(m), np.empty(m)
    for s in range(0, m, _CHUNK):
        t = tets[s : s + _CHUNK]
        x0, x1, x2, x3 = (points[t[:, k]] for k in range(4))
        a, b, c = x1 - x0, x2 - x0, x3 - x0
        v = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
        l2 = sum(np.einsum("ij,ij->i", e, e) for e in (a, b, c, x2 - x1, x3 - x1, x3 - x2)) / len(TET_EDGES)
        with np.errstate(invalid="ignore", divide="ignore"):
            q[s : s + _CHUNK] = np.nan_to_num(6 * np.sqrt(2) * np.abs(v) / l2**1.5, nan=0.0)
        vol[s : s + _CHUNK] = v
    return vol, q


def tet_quality(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Normalised volume 6√2·|V| / l_rms³ per tet: 1 for a regular tet, 0 for a flat one."""
    return tet_measures(points, tets)[1]


def check_mesh(mesh: Mesh, required_tags: tuple[str, ...] | list[str] = (),
               fix_orientation: bool = True) -> tuple[Mesh, CheckReport]:
    """Run all checks. Returns ``(mesh, report)``; ``mesh`` has inverted tets fixed when allowed.

    The same as :func:`check_elements` followed (where the elements are readable) by :func:`check_rest`."""
    mesh, rep, volume = check_elements(mesh, fix_orientation)
    if volume is not None:
        rep.issues += check_rest(mesh, required_tags, volume).issues
    return mesh, rep


def check_elements(mesh: Mesh, fix_orientation: bool = True) -> tuple[Mesh, CheckReport, float | None]:
    """The checks a solve cannot do without: indices in range, finite coordinates, degenerate and inverted
    tets. Returns ``(mesh, report, myocardial volume in mm³)``, the volume ``None`` where the mesh cannot be
    read further (then the report has the error)."""
    rep = CheckReport()
    if not _check_readable(mesh, rep):
        return mesh, rep, None
    mesh, volume = _check_tets(mesh, rep, fix_orientation)
    return mesh, rep, volume


def check_rest(mesh: Mesh, required_tags: tuple[str, ...] | list[str], volume: float) -> CheckReport:
    """The checks after :func:`check_elements` (on the mesh it returns, with its ``volume``): unreferenced and
    duplicate nodes, disconnected parts, boundary faces, required tags, plausibility (orientation of the
    surfaces, scale, mirror image, holes through the wall). They read the mesh only: a caller may run them
    beside a solve (``otrbm fibers`` does) and report them before writing."""
    rep = CheckReport()
    _check_nodes(mesh, rep)
    _check_components(mesh, rep)
    owner = _check_faces(mesh, rep, required_tags)
    _check_tags(mesh, rep, required_tags)
    _check_plausibility(mesh, rep, owner, volume)
    return rep


def _check_readable(mesh: Mesh, rep: CheckReport) -> bool:
    """Tets present, indices in range, coordinates finite; False (after reporting) when the rest cannot run."""
    p, t = mesh.points, mesh.tets
    n = mesh.n_points

    if mesh.n_tets == 0:
        rep.add("no_tets", "error", 0, "the mesh has no tetrahedra. Fix: give a volume (tetrahedral) mesh, "
                "or tetrahedralise a closed surface first (otrbm import-bivme / otrbm label)")
        return False

    bad_idx = (t < 0) | (t >= n)
    if bad_idx.any():
        k = int(np.flatnonzero(bad_idx.any(axis=1))[0])
        rep.add("bad_index", "error", int(bad_idx.any(axis=1).sum()),
                f"{int(bad_idx.any(axis=1).sum())} tetrahedra reference nodes outside 0..{n - 1}; "
                f"e.g. tet {k} = {t[k].tolist()}. Fix: the connectivity does not match the points; re-export the mesh")
        return False
    if len(mesh.faces) and ((mesh.faces < 0) | (mesh.faces >= n)).any():
        rep.add("bad_face_index", "error", 1, f"boundary faces reference nodes outside 0..{n - 1}. "
                "Fix: re-export the surface with the volume mesh's node numbering")
        return False

    finite = np.isfinite(p).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        rep.add("nan_coordinates", "error", int((~finite).sum()),
                f"{int((~finite).sum())} nodes have NaN or infinite coordinates; e.g. node {k} = {p[k].tolist()}. "
                "Fix: repair or regenerate the mesh; coordinates must be finite numbers in mm")
        return False
    return True


def _check_tets(mesh: Mesh, rep: CheckReport, fix_orientation: bool) -> tuple[Mesh, float]:
    """Degenerate and inverted tets; returns the mesh with inverted tets re-oriented when ``fix_orientation``
    and the myocardial volume (mm³)."""
    p, t = mesh.points, mesh.tets
    vol, q = tet_measures(p, t)
    repeated = np.zeros(len(t), dtype=bool)  # a node given twice (zero volume, whatever the coordinates)
    for i, j in TET_EDGES:
        repeated |= t[:, i] == t[:, j]
    degenerate = (q < DEGENERATE_QUALITY) | repeated
    if degenerate.any():
        k = int(np.flatnonzero(degenerate)[0])
        rep.add("degenerate", "error", int(degenerate.sum()),
                f"{int(degenerate.sum())} tetrahedra are degenerate (zero or near-zero volume, "
                f"quality < {DEGENERATE_QUALITY:g}); e.g. tet {k} at {fmt_mm(p[t[k]].mean(axis=0), 4)}. "
                "Fix: remesh or optimise the mesh (e.g. gmsh -optimize_netgen), or remove slivers")
    inverted = (vol < 0) & ~degenerate
    if inverted.any():
        k = int(np.flatnonzero(inverted)[0])
        if fix_orientation:
            mesh = mesh.copy()
            tt = mesh.tets
            tt[inverted, 2], tt[inverted, 3] = tt[inverted, 3], tt[inverted, 2].copy()
            rep.add("inverted", "fixed", int(inverted.sum()),
                    f"{int(inverted.sum())} inverted tetrahedra (negative volume) were re-oriented by swapping "
                    f"two nodes; e.g. tet {k} at {fmt_mm(p[t[k]].mean(axis=0), 4)}")
        else:
            rep.add("inverted", "error", int(inverted.sum()),
                    f"{int(inverted.sum())} tetrahedra are inverted (negative volume); e.g. tet {k}. "
                    "Fix: run `otrbm check --fix` to re-orient them")
    return mesh, float(np.abs(vol).sum())


def _check_nodes(mesh: Mesh, rep: CheckReport) -> None:
    """Nodes that belong to no tet, and nodes duplicating another's coordinates."""
    p, t = mesh.points, mesh.tets
    n = mesh.n_points
    used = np.zeros(n, dtype=bool)
    used[t.reshape(-1)] = True
    if not used.all():
        k = int(np.flatnonzero(~used)[0])
        rep.add("unreferenced", "error", int((~used).sum()),
                f"{int((~used).sum())} nodes belong to no tetrahedron; e.g. node {k} at {fmt_mm(p[k], 4)}. "
                "Fix: remove them with `otrbm check MESH --fix -o clean.vtu`")

    dup_groups = _duplicate_groups(p)
    if len(dup_groups):
        a, b = dup_groups[0]
        rep.add("duplicate_nodes", "error", len(dup_groups),
                f"{len(dup_groups)} nodes duplicate another node's coordinates; e.g. nodes {a} and {b} at "
                f"{fmt_mm(p[a], 4)}. The mesh is not conforming there. Fix: merge them with "
                "`otrbm check MESH --fix -o clean.vtu`")


def _check_components(mesh: Mesh, rep: CheckReport) -> None:
    """The tets form one connected piece."""
    p, t = mesh.points, mesh.tets
    n = mesh.n_points
    ncomp, labels = tet_components(t, n)
    if ncomp > 1:
        sizes = np.bincount(labels)
        small = int(np.argmin(sizes))
        k = int(np.flatnonzero(labels == small)[0])
        rep.add("components", "error", ncomp,
                f"the mesh has {ncomp} disconnected parts (tets per part: {sorted(sizes.tolist(), reverse=True)[:6]}); "
                f"e.g. the smallest part is at {fmt_mm(p[t[k]].mean(axis=0), 4)}. Fix: keep only the myocardium "
                "(remove loose pieces), or join the ventricles so they share the septum")


def _check_faces(mesh: Mesh, rep: CheckReport, required_tags: tuple[str, ...] | list[str]) -> np.ndarray:
    """Tagged faces are faces of tets; boundary faces without a tag; no tagged faces at all.

    Returns the tet of each tagged face (−1: none), for the plausibility checks.
    """
    p, t = mesh.points, mesh.tets
    n = mesh.n_points
    owner = np.zeros(0, dtype=np.int64)
    if mesh.n_faces:
        index = TetFaces(t, n)  # one sort of the tet faces for the tagged and the boundary faces
        owner = index.find(mesh.faces)
        orphan = owner < 0
        if orphan.any():
            k = int(np.flatnonzero(orphan)[0])
            rep.add("orphan_faces", "error", int(orphan.sum()),
                    f"{int(orphan.sum())} boundary faces are not a face of any tetrahedron; e.g. face {k} "
                    f"{mesh.faces[k].tolist()} at {fmt_mm(p[mesh.faces[k]].mean(axis=0), 4)}. Fix: the surface labels "
                    "come from another mesh; re-export them with the volume mesh, or read the surface with "
                    "--surface so it is matched by position")
        untagged = index.untagged(mesh.faces)
        if untagged:
            rep.add("untagged_faces", "warning", untagged,
                    f"{untagged} of {len(index.boundary_keys)} boundary faces carry no tag (they get zero-flux "
                    "conditions)")
    elif required_tags:
        rep.add("no_faces", "error", 0, "the mesh has no tagged boundary faces. Fix: label it (`otrbm label`) "
                "or read its surface tags (--labels / --surface)")
    return owner


def _check_tags(mesh: Mesh, rep: CheckReport, required_tags: tuple[str, ...] | list[str]) -> None:
    """Every required tag is present and not empty (the message of :meth:`Mesh.require`)."""
    try:
        mesh.require(*required_tags)
    except LabelError as exc:
        rep.add("missing_tag", "error", sum(not mesh.has_tag(n) for n in required_tags), str(exc))


def _check_plausibility(mesh: Mesh, rep: CheckReport, owner: np.ndarray, volume: float) -> None:
    """Surfaces facing the wrong way, an implausible size for mm, a mirror image (:mod:`.plausibility`), holes
    through the wall (:mod:`.wall_holes`)."""
    findings = [plausibility.scale_finding(mesh, volume), plausibility.handedness_finding(mesh),
                wall_hole_finding(mesh)]
    if len(owner):
        findings += plausibility.surface_sense(mesh, owner)
    for finding in filter(None, findings):
        rep.add(*finding)


def validate(mesh: Mesh, required_tags: tuple[str, ...] | list[str] = ()) -> Mesh:
    """Check ``mesh``; raise on any error; return it with inverted tets re-oriented."""
    mesh, rep = check_mesh(mesh, required_tags)
    rep.raise_if_unusable()
    return mesh


def _duplicate_groups(points: np.ndarray, rel_tol: float = 1e-9) -> np.ndarray:
    """Pairs (first, duplicate) of nodes with coordinates equal within ``rel_tol`` × bbox diagonal."""
    diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) or 1.0
    q = np.round((points - points.min(axis=0)) / (rel_tol * diag)).astype(np.int64)
    order = np.lexsort(q.T[::-1])  # stable: equal rows keep ascending node order (0.44 -> 0.26 s at 81 k nodes)
    qs = q[order]
    same = np.flatnonzero((qs[1:] == qs[:-1]).all(axis=1)) + 1  # sorted positions equal to their predecessor
    if len(same) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    start = np.ones(len(q), dtype=bool)
    start[same] = False
    first = order[np.flatnonzero(start)][np.cumsum(start)[same] - 1]  # the group's lowest node
    dup = order[same]
    by_node = np.argsort(dup)
    return np.stack([first[by_node], dup[by_node]], axis=1)


def clean_mesh(mesh: Mesh) -> tuple[Mesh, dict[str, int]]:
    """Merge duplicate nodes, drop unreferenced ones and re-orient inverted tets.

    Point data of merged nodes is taken from the first of each group. Returns
    ``(mesh, counts)`` with the number of nodes merged and removed.
    """
    m = mesh.copy()
    pairs = _duplicate_groups(m.points)
    rep = np.arange(m.n_points)
    rep[pairs[:, 1]] = pairs[:, 0] if len(pairs) else rep[pairs[:, 1]]
    m.tets = rep[m.tets]
    m.faces = rep[m.faces]
    m.point_sets = {k: np.unique(rep[v]) for k, v in m.point_sets.items()}
    used = np.zeros(m.n_points, dtype=bool)
    used[m.tets.reshape(-1)] = True
    used[m.faces.reshape(-1)] = True
    for v in m.point_sets.values():
        used[v] = True
    new_index = np.cumsum(used) - 1
    removed = int((~used).sum())
    m.points = m.points[used]
    m.tets = new_index[m.tets]
    m.faces = new_index[m.faces]
    m.point_sets = {k: new_index[v] for k, v in m.point_sets.items()}
    m.point_data = {k: v[used] for k, v in m.point_data.items()}
    m, _ = check_mesh(m)
    return m, {"merged": len(pairs), "removed": removed - len(pairs)}
