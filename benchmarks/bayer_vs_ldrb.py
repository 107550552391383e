"""Our BY-RBM against Finsberg's ``ldrb`` (legacy FEniCS) on the same mesh with the same angles.

``ldrb`` (PyPI, Finsberg; https://github.com/finsberg/ldrb) implements Bayer et al.
(2012) on FEniCS/dolfin. Where it can run (Debian ``python3-dolfin`` plus PyPI
``ldrb`` in a Python that sees dolfin) this script meshes the case once, runs
ldrb in that Python as a subprocess (this file in ``--worker`` mode: numpy,
dolfin and ldrb only) and :func:`otrbm.rules.compute_bayer_fibers` here, both with
Bayer's default angles (α_endo 40°, α_epi −50°, β_endo −65°, β_epi 25°) and base =
mitral + tricuspid valves; outflow-valve rims are zero-flux in both. Reports the
mean, median and 95th percentile of arccos|f_ours·f_ldrb| (all, LV, RV, by depth)
and both run times. Without dolfin/ldrb it prints why and exits 0 (skipped).

Differences by construction (not bugs): ldrb finds its own apex (the point
farthest from the base of a Poisson solve) where we use the ``lv_apex`` landmark;
ldrb projects gradients onto P1 (L² projection), we average the P1 gradients of
the tets at each node.

Setting up ldrb (Debian 12, as used here; ldrb needs numba < 0.58 and an h5py
built for numpy 1.x, imported before dolfin because of two HDF5 builds)::

    apt-get install -y python3-dolfin
    python3 -m venv --system-site-packages /tmp/ldrbenv
    /tmp/ldrbenv/bin/pip install --no-deps ldrb
    /tmp/ldrbenv/bin/pip install -c <(echo numpy==1.24.2) "numba<0.58" "scipy<1.12" "h5py<3.12"

    python benchmarks/bayer_vs_ldrb.py [--python /tmp/ldrbenv/bin/python] [--cases heart-2mm,patient-2.5mm]

Writes ``benchmarks/results/bayer_vs_ldrb.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
FIT = HERE.parents[1] / "shared" / "data" / "biv-me" / "fits" / "patient1_model_frame_000.txt"
CANDIDATES = ("/tmp/ldrbenv/bin/python", "/usr/bin/python3")
#: face tag numbers (otrbm canonical) -> ldrb marker groups
MARKERS = {"base": ("mv", "tv"), "lv": ("lv_endo",), "rv": ("rv_endo",), "epi": ("epi",), "outflow": ("av", "pv")}


# ----------------------------------------------------------------------------- worker (runs with dolfin)
def worker(inp: str, out: str) -> None:
    """Run ldrb on the mesh in ``inp`` (npz: points, tets, faces, face_marker, markers json, angles json)."""
    import importlib
    import logging

    importlib.import_module("h5py")  # before dolfin (a statement, so import sorting keeps it first): two HDF5 builds
    import dolfin as df
    import ldrb

    d = np.load(inp)
    pts, tets, faces, fmark = d["points"], d["tets"], d["faces"], d["face_marker"]
    markers = json.loads(str(d["markers"]))
    angles = json.loads(str(d["angles"]))
    t0 = time.perf_counter()
    mesh = df.Mesh()
    ed = df.MeshEditor()
    ed.open(mesh, "tetrahedron", 3, 3)
    ed.init_vertices(len(pts))
    ed.init_cells(len(tets))
    for i, p in enumerate(pts):
        ed.add_vertex(i, p)
    for i, c in enumerate(tets):
        ed.add_cell(i, c)
    ed.close()
    mesh.init(2, 0)
    fv = np.asarray(mesh.topology()(2, 0)(), dtype=np.int64).reshape(-1, 3)
    n = len(pts)
    key = lambda f: (np.sort(f, axis=1).astype(np.int64) @ np.array([n * n, n, 1], dtype=np.int64))  # noqa: E731
    order = np.argsort(key(fv))
    pos = np.searchsorted(key(fv)[order], key(faces))
    facet = order[pos]
    assert np.all(key(fv)[facet] == key(faces)), "boundary faces not found among dolfin facets"
    ffun = df.MeshFunction("size_t", mesh, 2, 0)
    arr = ffun.array()
    arr[facet] = fmark
    ffun.set_values(arr)
    t_setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    system = ldrb.dolfin_ldrb(mesh=mesh, fiber_space="CG_1", ffun=ffun, markers=markers, log_level=logging.WARNING,
                              **angles)
    t_run = time.perf_counter() - t0
    t0 = time.perf_counter()  # again, warm: numba's code compiled (or loaded from its cache), dolfin's forms built
    ldrb.dolfin_ldrb(mesh=mesh, fiber_space="CG_1", ffun=ffun, markers=markers, log_level=logging.WARNING, **angles)
    t_warm = time.perf_counter() - t0
    f = system.fiber.compute_vertex_values(mesh).reshape(3, -1).T
    s = system.sheet.compute_vertex_values(mesh).reshape(3, -1).T
    np.savez(out, fiber=f, sheet=s, t_setup=t_setup, t_run=t_run, t_warm=t_warm)


# ----------------------------------------------------------------------------- driver (runs with otrbm)
def find_python(explicit: str | None) -> tuple[str | None, str]:
    """A Python that imports dolfin and ldrb, or (None, why not)."""
    cands = [explicit] if explicit else [c for c in CANDIDATES if os.path.exists(c)]
    why = []
    for py in cands:
        try:
            r = subprocess.run([py, "-c", "import h5py, dolfin, ldrb; print(dolfin.__version__)"],
                               capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.TimeoutExpired) as exc:
            why.append(f"{py}: {exc}")
            continue
        if r.returncode == 0:
            return py, r.stdout.strip()
        why.append(f"{py}: {(r.stderr.strip().splitlines() or ['import failed'])[-1]}")
    return None, "; ".join(why) or "no candidate Python found"


def build(case: str):
    if case.startswith("patient-"):
        from otrbm.meshing.bivme import import_bivme

        return import_bivme(FIT, size=float(case.split("-")[1].rstrip("m")))
    if case.startswith("heart-"):
        from otrbm.meshing.heart import generate_heart

        return generate_heart(size=float(case.split("-")[1].rstrip("m")))
    raise SystemExit(f"unknown case {case}")


def run_case(case: str, python: str) -> dict:
    from otrbm.compare import angle_difference, summary_stats
    from otrbm.rules import BayerParams, compute_bayer_fibers

    mesh = build(case)
    params = BayerParams()
    angles = {"alpha_endo_lv": 40.0, "alpha_epi_lv": -50.0, "beta_endo_lv": -65.0, "beta_epi_lv": 25.0}
    marker_of = {}
    for i, (_group, tags) in enumerate(MARKERS.items()):
        for t in tags:
            marker_of[t] = 10 * (i + 1)
    name_of = {v: k for k, v in mesh.tags.items()}
    fmark = np.array([marker_of[name_of[int(t)]] for t in mesh.face_tags], dtype=np.int64)
    markers = {g: sorted({marker_of[t] for t in tags}) for g, tags in MARKERS.items()}
    tmp = Path(tempfile.mkdtemp(prefix="ldrb_"))
    try:
        np.savez(tmp / "in.npz", points=mesh.points, tets=mesh.tets, faces=mesh.faces, face_marker=fmark,
                 markers=json.dumps(markers), angles=json.dumps(angles))
        t0 = time.perf_counter()
        r = subprocess.run([python, __file__, "--worker", str(tmp / "in.npz"), str(tmp / "out.npz")],
                           capture_output=True, text=True, timeout=3600)
        t_wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise RuntimeError(f"ldrb worker failed:\n{r.stderr[-3000:]}")
        res = np.load(tmp / "out.npz")
        f_ldrb = res["fiber"]
        t_ldrb, t_ldrb_warm, t_ldrb_setup = float(res["t_run"]), float(res["t_warm"]), float(res["t_setup"])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    t0 = time.perf_counter()
    ours = compute_bayer_fibers(mesh, params)  # cold: the first call in this process (lazy imports included)
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    compute_bayer_fibers(mesh, params)
    t_ours_warm = time.perf_counter() - t0
    ang = angle_difference(ours.fiber, f_ldrb)
    lv, d = ours.ventricle == 0, ours.depth
    groups = {"all": np.ones(len(ang), bool), "LV": lv, "RV": ~lv, "endo (depth<0.2)": d < 0.2,
              "mid-wall": (d >= 0.2) & (d <= 0.8), "epi (depth>0.8)": d > 0.8,
              "RV endo": ~lv & (d < 0.2)}
    return {"case": case, "nodes": mesh.n_points, "tets": mesh.n_tets,
            "angle_deg": {k: summary_stats(ang, m) for k, m in groups.items()},
            "seconds": {"ours": t_ours, "ours_warm": t_ours_warm, "ldrb": t_ldrb, "ldrb_warm": t_ldrb_warm,
                        "ldrb_mesh_setup": t_ldrb_setup, "ldrb_subprocess_wall": t_wall},
            "speedup": {"cold": t_ldrb / t_ours, "warm": t_ldrb_warm / t_ours_warm},
            "angles": angles, "markers": {g: list(t) for g, t in MARKERS.items()}}


def markdown(doc: dict) -> str:
    lines = ["# BY-RBM: otrbm vs Finsberg's ldrb", "", f"dolfin {doc['dolfin']}, python {doc['python']}; "
             f"{doc.get('date', '')}, load average before {doc.get('load_average', '?')}", "",
             "Times of one BY-RBM on the same mesh and angles, each side in its own process: *cold* is the first "
             "call (otrbm: lazy imports, e.g. pyamg; ldrb: numba's compilation or its cache, dolfin's form "
             "compilation), *warm* a second call on the same mesh. Speed-up = ldrb s / otrbm s.", "",
             "| case | nodes | otrbm s cold / warm | ldrb s cold / warm | speed-up cold / warm (target ≥ 20) |",
             "| --- | ---: | ---: | ---: | ---: |"]
    for c in doc["cases"]:
        t = c["seconds"]
        lines.append(f"| {c['case']} | {c['nodes']} | {t['ours']:.2f} / {t['ours_warm']:.2f} | {t['ldrb']:.2f} / "
                     f"{t['ldrb_warm']:.2f} | {c['speedup']['cold']:.1f} / {c['speedup']['warm']:.1f} |")
    lines += ["", "Angle between the fibres, arccos|f_otrbm · f_ldrb| (degrees):", "",
              "| case | group | mean | median | p95 |", "| --- | --- | ---: | ---: | ---: |"]
    for c in doc["cases"]:
        for g, s in c["angle_deg"].items():
            lines.append(f"| {c['case']} | {g} | {s['mean']:.2f} | {s['median']:.2f} | {s['p95']:.2f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--worker":
        worker(sys.argv[2], sys.argv[3])
        return
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--python", help="Python with dolfin + ldrb (default: try /tmp/ldrbenv, /usr/bin/python3)")
    ap.add_argument("--cases", default="heart-2mm,heart-1mm,patient-2.5mm")
    args = ap.parse_args()
    python, version = find_python(args.python)
    if python is None:
        print(f"skipped: ldrb/dolfin not available ({version}). See the module docstring to set them up.")
        return
    doc = {"python": python, "dolfin": version, "date": time.strftime("%Y-%m-%d %H:%M"),
           "load_average": round(os.getloadavg()[0], 2), "cases": []}
    for case in args.cases.split(","):
        c = run_case(case, python)
        doc["cases"].append(c)
        a = c["angle_deg"]["all"]
        print(f"{case}: {c['nodes']} nodes, angle ours vs ldrb mean {a['mean']:.2f} p95 {a['p95']:.2f} deg; "
              f"otrbm {c['seconds']['ours']:.2f} / {c['seconds']['ours_warm']:.2f} s, "
              f"ldrb {c['seconds']['ldrb']:.2f} / {c['seconds']['ldrb_warm']:.2f} s (cold / warm)", flush=True)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "bayer_vs_ldrb.json").write_text(json.dumps(doc, indent=2))
    (RESULTS / "bayer_vs_ldrb.md").write_text(markdown(doc))
    print(markdown(doc))


if __name__ == "__main__":
    main()
