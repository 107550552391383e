"""Benchmark: label images -> labelled meshes (``otrbm.meshing.image.segment_to_mesh``), verified on images made here.

Each source heart (the built-in heart at 2 mm; the biv-me patient frames imported at 2 mm) is
voxelised (``otrbm.meshing.image_phantom.voxelise``: myocardium, blood pools, vessel stubs) at
0.5, 0.8 and 1.2 mm on a rotated (20°, -15°, 30°) and sheared (0.1) grid, meshed back at
1.5 mm and compared with the source: myocardial volume error, tag agreement (nearest source face),
valve-centre error (mm and voxels), and whether the OT-RBM runs with finite fibres. Then the
timing case: a 256³ image of the built-in heart to a ~80 k-node mesh (wall and CPU seconds; the
machine's load average is recorded because the two cores are shared). Each case runs in its own
process. Writes ``benchmarks/results/images.json`` and ``images.md``.

    python benchmarks/images.py
    python benchmarks/images.py --spacings 1.2 --no-bivme --no-timing
    python benchmarks/images.py --cases builtin:0.5 patient1_model_frame_000.txt:1.2
    python benchmarks/images.py --rerun-failed
    python benchmarks/images.py --myo-only --no-timing

``--myo-only``: the same images with the myocardium as one label and nothing else (no blood pools, no
vessels), so that the surface is labelled by ray casting (``otrbm.meshing.labelling``); a case the
labeller refuses is reported with its error. Writes ``images-myo.json`` and ``images-myo.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "biv-me"
FRAMES = ("patient1_model_frame_000.txt", "patient1_model_frame_010.txt")
ANGLES, SHEAR, SIZE = (20.0, -15.0, 30.0), 0.1, 1.5


CACHE = Path(tempfile.gettempdir()) / "otrbm-benchmark-images"


def source_heart(name: str):
    """The source heart at 2 mm (cached as .vtu between the case processes: meshing it is not what is timed)."""
    from otrbm.io import read_mesh, write_mesh

    path = CACHE / f"{Path(name).stem}.vtu"
    if path.is_file():
        return read_mesh(path)
    if name == "builtin":
        from otrbm.meshing.heart import generate_heart

        heart = generate_heart(size=2.0)
    else:
        from otrbm.meshing.bivme import import_bivme

        heart = import_bivme(DATA / "fits" / name, model_dir=DATA / "model", size=2.0)
    CACHE.mkdir(exist_ok=True)
    write_mesh(heart, path)
    return heart


def run_case(heart: str, spacing: float, myo_only: bool = False) -> dict:
    import numpy as np

    import otrbm
    from otrbm.mesh.wall_holes import genus
    from otrbm.meshing.image import segment_to_mesh
    from otrbm.meshing.image_phantom import recovery, tilted_affine, voxelise

    src = source_heart(heart)
    affine = tilted_affine(spacing, ANGLES, SHEAR)
    img = voxelise(src, affine, split_myo=False, labels={"myo": 1}) if myo_only else voxelise(src, affine)
    w, c = time.perf_counter(), time.process_time()
    mesh, info = segment_to_mesh(img, labels="myo=1" if myo_only else None, size=SIZE, return_info=True)
    wall, cpu = time.perf_counter() - w, time.process_time() - c
    rec = recovery(src, mesh)
    try:
        res = otrbm.fibers(mesh)
        ot = bool(np.isfinite(res.fiber).all() and np.isfinite(res.sheet).all())
        ot_error = ""
    except Exception as exc:  # reported, not hidden
        ot, ot_error = False, f"{type(exc).__name__}: {exc}"
    return {
        "heart": heart, "spacing_mm": spacing, "shape": list(img.shape), "size_mm": SIZE,
        "nodes": mesh.n_points, "tets": mesh.n_tets, "surface_triangles": info.surface_triangles,
        "labelling": info.labelling, "notes": info.notes,
        "volume_error_pct": 100 * rec.volume_error, "tag_agreement_pct": 100 * rec.tag_agreement,
        "tag_agreement_area_pct": 100 * rec.area_agreement,
        "valve_error_mm": rec.valve_error, "valve_error_voxels": {k: v / spacing for k, v in rec.valve_error.items()},
        "genus": rec.genus, "source_genus": genus(src.faces), "wall_holes": rec.wall_holes,
        "otrbm_ok": ot, "otrbm_error": ot_error, "seconds_wall": wall, "seconds_cpu": cpu, "steps_s": info.seconds,
        "load_average_1min": os.getloadavg()[0],
    }


def run_timing(size: float) -> dict:
    import numpy as np

    from otrbm.meshing.image import segment_to_mesh
    from otrbm.meshing.image_phantom import recovery, tilted_affine, voxelise

    src = source_heart("builtin")
    spacing = (float(np.ptp(src.points, axis=0).max()) + 16.0) / 256
    img = voxelise(src, tilted_affine(spacing, ANGLES, SHEAR), shape=(256, 256, 256))
    load = os.getloadavg()[0]
    w, c = time.perf_counter(), time.process_time()
    mesh, info = segment_to_mesh(img, size=size, return_info=True)
    wall, cpu = time.perf_counter() - w, time.process_time() - c
    rec = recovery(src, mesh)
    return {"case": "timing", "shape": list(img.shape), "spacing_mm": spacing, "size_mm": size,
            "nodes": mesh.n_points, "tets": mesh.n_tets, "surface_triangles": info.surface_triangles,
            "seconds_wall": wall, "seconds_cpu": cpu, "steps_s": info.seconds,
            "volume_error_pct": 100 * rec.volume_error, "tag_agreement_pct": 100 * rec.tag_agreement,
            "load_average_1min_before": load, "load_average_1min_after": os.getloadavg()[0]}


def _child(argv: list[str]) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", *argv], capture_output=True, text=True)
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "failed", "args": argv}
    return json.loads(out.stdout.strip().splitlines()[-1])


def markdown(result: dict) -> str:
    title = "# Label images -> labelled meshes" + (" (myocardium label only: ray casting)"
                                                    if result.get("myo_only") else "")
    lines = [title, "",
             f"Machine: {result['machine']}. Target size {SIZE} mm; grids rotated {ANGLES}° and sheared {SHEAR}. "
             f"Cases: {result.get('selection', 'all hearts × all spacings')}. gmsh time budget per run "
             f"(`OTRBM_GMSH_SECONDS`, s): {result.get('gmsh_budget_s') or 'the default (600 + 1 ms per tet)'}.", "",
             "| heart | spacing mm | nodes | volume error % | tag agreement % (area) | valve-centre error mm "
             "(mv, av, tv, pv) | max voxels | genus (source) | holes through the wall | OT-RBM | wall s | CPU s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in result["cases"]:
        if "error" in c:
            lines.append(f"| {' '.join(c['args'])} | failed: {c['error']} |||||||||||")
            continue
        ve = c["valve_error_mm"]
        lines.append(f"| {c['heart']} | {c['spacing_mm']} | {c['nodes']} | {c['volume_error_pct']:+.2f} | "
                     f"{c['tag_agreement_pct']:.1f} ({c['tag_agreement_area_pct']:.1f}) | "
                     f"{ve['mv']:.2f}, {ve['av']:.2f}, {ve['tv']:.2f}, {ve['pv']:.2f} | "
                     f"{max(c['valve_error_voxels'].values()):.2f} | "
                     f"{c.get('genus', '-')} ({c.get('source_genus', '-')}) | "
                     f"{c.get('wall_holes', '-')} | {'ok' if c['otrbm_ok'] else 'FAILED'} | "
                     f"{c['seconds_wall']:.1f} | {c['seconds_cpu']:.1f} |")
    retried = [c for c in result["cases"] if "error" not in c and any("retried" in n for n in c["notes"])]
    if retried:
        lines += ["", "Retried meshing (notes):", ""]
        lines += [f"* {c['heart']} at {c['spacing_mm']} mm: " + "; ".join(n for n in c["notes"] if "retried" in n)
                  for c in retried]
    if result.get("myo_only"):
        lines += ["", "Labelling and notes per case:", ""]
        lines += [f"* {c['heart']} at {c['spacing_mm']} mm: {c['labelling']}; "
                  + "; ".join(n for n in c["notes"] if "hole" in n or "ray casting" in n)
                  for c in result["cases"] if "error" not in c]
    t = result.get("timing")
    if t and "error" not in t:
        steps = ", ".join(f"{k} {v:.1f} s" for k, v in t["steps_s"].items())
        lines += ["", f"Timing: a {'×'.join(map(str, t['shape']))} label image ({t['spacing_mm']:.3f} mm voxels) to "
                  f"{t['nodes']} nodes / {t['tets']} tets at size {t['size_mm']} mm: {t['seconds_wall']:.1f} s wall, "
                  f"{t['seconds_cpu']:.1f} s CPU (steps: {steps}); load average "
                  f"{t['load_average_1min_before']:.1f} → {t['load_average_1min_after']:.1f} "
                  "on 2 cores (other jobs were running: wall time is inflated by the sharing, CPU time is not)."]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacings", type=float, nargs="+", default=[0.5, 0.8, 1.2])
    ap.add_argument("--no-bivme", action="store_true")
    ap.add_argument("--no-timing", action="store_true")
    ap.add_argument("--cases", nargs="+", metavar="HEART:SPACING",
                    help="run only these cases (HEART: builtin or a biv-me fit file name), e.g. builtin:0.5 "
                    "patient1_model_frame_000.txt:1.2; default: every heart at every --spacings")
    ap.add_argument("--timing-size", type=float, default=0.95)
    ap.add_argument("--rerun-failed", action="store_true",
                    help="rerun the failed cases of the existing results/images.json and rewrite the results")
    ap.add_argument("--myo-only", action="store_true",
                    help="images with a single myocardium label (the ray-casting fallback); images-myo.*")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args()
    stem = "images-myo" if args.myo_only else "images"
    if args.rerun_failed:
        result = json.loads((RESULTS / f"{stem}.json").read_text())
        result["cases"] = [_child(c["args"]) if "error" in c else c for c in result["cases"]]
        if "error" in result.get("timing", {}):
            result["timing"] = _child(result["timing"]["args"])
        (RESULTS / f"{stem}.json").write_text(json.dumps(result, indent=2) + "\n")
        (RESULTS / f"{stem}.md").write_text(markdown(result))
        print(markdown(result))
        return
    if args.child:
        kind, *rest = args.child
        res = run_timing(float(rest[0])) if kind == "timing" else run_case(kind, float(rest[0]), "myo" in rest[1:])
        res["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(json.dumps(res))
        return
    import gmsh

    hearts = ["builtin"] + ([] if args.no_bivme or not (DATA / "model").is_dir() else list(FRAMES))
    result = {"benchmark": "label image -> labelled mesh",
              "machine": f"{platform.platform()}, python {platform.python_version()}, gmsh {gmsh.__version__}, "
              f"{os.cpu_count()} cores", "cases": [], "myo_only": args.myo_only,
              "gmsh_budget_s": os.environ.get("OTRBM_GMSH_SECONDS")}
    cases = [tuple(c.rsplit(":", 1)) for c in args.cases] if args.cases else \
        [(heart, str(sp)) for heart in hearts for sp in args.spacings]
    result["selection"] = "all hearts × all spacings" if not args.cases else "reduced: " + ", ".join(args.cases)
    for heart, sp in cases:
        case = _child([heart, sp] + (["myo"] if args.myo_only else []))
        print(json.dumps(case), flush=True)
        result["cases"].append(case)
    if not args.no_timing:
        result["timing"] = _child(["timing", str(args.timing_size)])
        print(json.dumps(result["timing"]), flush=True)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{stem}.json").write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / f"{stem}.md").write_text(markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
