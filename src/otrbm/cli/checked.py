"""Checking a mesh while the method runs on it (``otrbm fibers``).

The element checks (:func:`~otrbm.mesh.checks.check_elements`: indices, coordinates, degenerate and inverted
tets) come first: no solve is safe without them. The rest (:func:`~otrbm.mesh.checks.check_rest`: nodes,
parts, faces, tags, plausibility) only read the mesh, and run on a second thread beside the method, most of
which (the transmural solve, the basis and the rules) runs on one thread. Their findings are printed and
their errors raised after the method and before anything is written: the result and the messages are those
of checking first. Where the method fails, a check's error is raised instead of the method's (a mesh in
two parts fails the solve; the check says why).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any


def checked_compute(reporter, mesh, required_tags, compute: Callable[[Any], Any]) -> tuple[Any, Any]:
    """``(mesh, compute(mesh))`` on the mesh as checked (inverted tets re-oriented); warnings through
    ``reporter.warn``; the first error of the checks raised as :meth:`CheckReport.raise_if_unusable` does."""
    from ..mesh.checks import check_elements, check_rest

    with reporter.step("checking the mesh"):
        mesh, report, volume = check_elements(mesh)
    if volume is None or not report.ok:
        _publish(reporter, report)
    with ThreadPoolExecutor(1, thread_name_prefix="otrbm-check") as pool:
        later = pool.submit(check_rest, mesh, required_tags, volume)
        try:
            result = compute(mesh)
        except Exception:
            report.issues += later.result().issues
            if not report.ok:
                _publish(reporter, report)
            raise
        report.issues += later.result().issues
    _publish(reporter, report)
    return mesh, result


def _publish(reporter, report) -> None:
    """Print the findings that are not errors, then raise the first error (if any)."""
    for issue in report.issues:
        if issue.severity != "error":
            reporter.warn(issue.message)
    report.raise_if_unusable()
