"""Benchmark: electrophysiology on the built-in biventricle at 0.95 mm (81 k nodes, the paper's size).

Mesh ``generate_heart(size=0.95)`` with OT-RBM fibres (``compute_fibers``), generated
once in its own process and cached in ``benchmarks/.cache``. Conductivities are
calibrated for 0.6 m/s along the fibres at h = 1 mm (``calibrate_conductivity``)
and the eikonal speeds to the monodomain's CVs at that h (``calibrate_eikonal``);
both calibrations are timed separately. Then, each in its own process so that its
peak memory (max RSS) is its own:

* ``monodomain``: 150 ms of simulated activity from a point stimulus at the LV
  apex (Mitchell–Schaeffer, dt = 0.02 ms, scheme 'auto'); the time includes
  assembly, the stability estimate and the time loop; with the default engine (the compiled
  passes of ``otrbm.simulate.monodomain_kernel`` where numba is installed), then the same run with
  ``engine="numpy"`` (``monodomain-numpy``): ``monodomain_numba_vs_numpy`` gives the ratio of their
  time loops and whether the activation maps are identical (they must be, to the last bit);
* ``eikonal``: solves from the same stimulus with both engines in one process (so that they
  see the same machine load): the compiled ordered method (``engine="numba"``; its first call,
  which imports numba and compiles the kernel or loads it from numba's cache, is reported apart
  as ``jit_s``) and the numpy FIM (the reference), each the median of ``--repeat`` solves, with
  the largest and mean difference of their activation maps. ``total_s`` is the set-up plus one
  solve of the default engine (numba where it is installed).

``--eikonal-mesh FILE`` adds the eikonal case on a mesh file (e.g. the OTVA study's biv-me meshes
in ``benchmarks/.cache/otva/``) with OT-RBM fibres (``otrbm.fibers``) and the same speeds.

Targets on the 2-core development machine (issue 15, at ~80 k nodes): monodomain 150 ms ≤ 8 s (``target_s``;
assembly, stability estimate and time loop), one numba eikonal solve ≤ 0.5 s (``numba_solve_target_s``),
set-up plus one solve ≤ 0.5 s (``total_target_s``: the issue read strictly) and ≤ 2 s (the eikonal's
``target_s``, the earlier target). Writes
``benchmarks/results/ep.json`` (printed) and ``ep.md`` (a table of the cases against their targets;
``--markdown-only`` rewrites it from the JSON already there).

    python benchmarks/ep.py
    python benchmarks/ep.py --size 1.5 --t-end 50     # a quicker look
    python benchmarks/ep.py --eikonal-mesh benchmarks/.cache/otva/template-1.5-g3.vtu
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
CACHE = Path(__file__).resolve().parent / ".cache"


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def mesh_file(size: float) -> Path:
    """Cached heart mesh + fibres at ``size`` mm (generated in the calling process)."""
    path = CACHE / f"ep_heart_{size:g}.npz"
    if not path.exists():
        from otrbm.meshing.heart import generate_heart
        from otrbm.rules.ot_rbm import compute_fibers

        CACHE.mkdir(exist_ok=True)
        t0 = time.perf_counter()
        mesh = generate_heart(size=size)
        t1 = time.perf_counter()
        fib = compute_fibers(mesh)
        t2 = time.perf_counter()
        np.savez(path, points=mesh.points, tets=mesh.tets, fiber=fib.fiber, lv_apex=mesh.nodes("lv_apex"),
                 seconds=np.array([t1 - t0, t2 - t1]))
    return path


def _load(size: float):
    from otrbm.mesh.core import Mesh

    d = np.load(mesh_file(size))
    return Mesh(d["points"], d["tets"]), d["fiber"], d["points"][d["lv_apex"][0]]


def _load_file(path: str):
    """A mesh file with OT-RBM fibres per tet, and its LV apex (its first node where it has no such tag)."""
    import otrbm

    mesh = otrbm.read_mesh(path)
    fiber = otrbm.fibers(mesh).cell_fibers(mesh.tets)[0]
    apex = mesh.nodes("lv_apex", missing_ok=True)
    return mesh, fiber, mesh.points[apex[0] if len(apex) else 0]


def _median_solves(model, stim, engine: str, repeat: int):
    """(last result, wall seconds of each of ``repeat`` solves)."""
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = model.solve(stim, engine=engine)
        runs.append(time.perf_counter() - t0)
    return res, runs


def eikonal_engines(mesh, fiber, p, stim, repeat: int) -> dict:
    """Set-up, then both engines on the same model (see the module docstring)."""
    from otrbm.simulate import Eikonal
    from otrbm.simulate.eikonal import numba_available

    t0 = time.perf_counter()
    model = Eikonal(mesh, fiber, p)
    setup = time.perf_counter() - t0
    out = {"setup_s": setup, "default_engine": model.engine, "engines": {}}
    results = {}
    for engine in (["numba"] if numba_available() else []) + ["numpy"]:
        t0 = time.perf_counter()
        first = model.solve(stim, engine=engine)
        first_s = time.perf_counter() - t0
        res, runs = _median_solves(model, stim, engine, repeat)
        info = res.info
        entry = {"solve_s": float(np.median(runs)), "solve_runs_s": runs, "first_call_s": first_s,
                 "local_updates": info["local_updates"]}
        if engine == "numba":
            entry.update(jit_s=first.info["seconds"]["jit"], pops=info["pops"], requeued=info["requeued"])
        else:
            entry.update(sweeps=info["sweeps"], band_ms=info["band_ms"])
        out["engines"][engine] = entry
        results[engine] = res
    if len(results) == 2:
        d = np.abs(results["numba"].activation - results["numpy"].activation)[results["numpy"].activated]
        out["numba_vs_numpy"] = {"max_abs_dT_ms": float(d.max()), "mean_abs_dT_ms": float(d.mean()),
                                 "same_activated": bool(np.array_equal(results["numba"].activated,
                                                                       results["numpy"].activated)),
                                 "speedup": out["engines"]["numpy"]["solve_s"] / out["engines"]["numba"]["solve_s"]}
        out["numba_solve_target_s"] = 0.5
        out["numba_meets_solve_target"] = out["engines"]["numba"]["solve_s"] <= 0.5
    out["total_s"] = setup + out["engines"][model.engine]["solve_s"]
    out["total_target_s"] = 0.5  # issue 15 read strictly: set-up and one solve
    out["meets_total_target"] = out["total_s"] <= 0.5
    return out, results[model.engine]


def run_case(case: str, size: float, params: dict, repeat: int = 3, path: str | None = None) -> dict:
    from otrbm.simulate import EPParams, Monodomain, Stimulus

    mesh, fiber, apex = _load(size) if path is None else _load_file(path)
    rss_mesh = _rss_mb()
    p = EPParams(**params)
    stim = Stimulus(point=apex, radius=2.0)
    out = {"case": case, "nodes": mesh.n_points, "tets": mesh.n_tets, **({"mesh": path} if path else {})}
    t0 = time.perf_counter()
    if case.startswith("monodomain"):
        model = Monodomain(mesh, fiber, p, engine="numpy" if case == "monodomain-numpy" else "auto")
        res = model.run(stim)
        np.save(CACHE / f"{case}-activation.npy", res.activation)
        out.update(total_s=time.perf_counter() - t0, simulated_ms=res.info["t_end_ms"], steps=res.info["steps"],
                   engine=res.info["engine"],
                   dt_ms=p.dt, scheme=res.info["scheme"], substeps=res.info["substeps"],
                   dt_limit_ms=res.info["dt_limit_ms"], seconds=res.info["seconds"],
                   ms_per_step=1e3 * res.info["seconds"]["time_loop"] / res.info["steps"])
    else:
        eik, res = eikonal_engines(mesh, fiber, p, stim, repeat)
        out.update(eik)
    act = res.activation[res.activated]
    out.update(activated=int(res.activated.sum()), unactivated=res.n_unactivated,
               activation_ms=[float(act.min()), float(act.max()), float(act.mean())],
               peak_rss_mb=_rss_mb(), rss_after_loading_mesh_mb=rss_mesh)
    return out


def _subprocess(args: list[str]) -> dict:
    proc = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True)
    if proc.returncode != 0:
        return {"error": proc.stderr[-3000:]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def calibrate(size: float, t_end: float) -> dict:
    from otrbm.simulate import EPParams, calibrate_conductivity, calibrate_eikonal

    t0 = time.perf_counter()
    cal = calibrate_conductivity(size, 0.6, EPParams(dt=0.02))
    t1 = time.perf_counter()
    p = cal.params(EPParams(dt=0.02, t_end=t_end))
    ecal = calibrate_eikonal(size, p)
    t2 = time.perf_counter()
    p = ecal.params(p)
    return {
        "params": {"D_l": p.D_l, "D_t": p.D_t, "v_l": p.v_l, "v_t": p.v_t, "dt": p.dt, "t_end": p.t_end},
        "conductivity_calibration": {"seconds": t1 - t0, "runs": cal.runs, "cv_l": cal.cv_l, "cv_t": cal.cv_t,
                                     "ratio": cal.ratio},
        "eikonal_calibration": {"seconds": t2 - t1, "plane_cv": [ecal.plane_cv_l, ecal.plane_cv_t],
                                "wall_cv": list(ecal.wall_cv), "rotation_deg": ecal.rotation},
    }


def markdown(report: dict) -> str:
    """``ep.md``: the cases of ``report`` (``ep.json``) against their targets, and where the time goes."""
    lines = ["# Electrophysiology speed (benchmarks/ep.py)", "",
             f"{report['date']}; {report['machine']['cpu_count']} cores; {report['problem']}.", "",
             "| case | nodes | engine | total s | target s | met | set-up s | run s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in report["cases"]:
        if "error" in c:
            lines.append(f"| {c['case']} | failed: {(c['error'].strip().splitlines() or ['no message'])[-1]} |||||||")
            continue
        if c["case"].startswith("monodomain"):
            sec = c["seconds"]
            setup = sec["assembly"] + sec["stability"] + sec["solver_setup"]
            lines.append(f"| {c['case']} ({c['simulated_ms']:g} ms, {c['steps']} steps, {c['ms_per_step']:.2f} ms/step)"
                         f" | {c['nodes']} | {c['engine']} | {c['total_s']:.2f} | {c['target_s']:g} | "
                         f"{'yes' if c['meets_target'] else 'no'} | {setup:.2f} | {sec['time_loop']:.2f} |")
        else:
            eng = c["engines"][c["default_engine"]]
            name = c["case"] + (f" ({Path(c['mesh']).name})" if "mesh" in c else "")
            lines.append(f"| {name}: set-up + one solve | {c['nodes']} | {c['default_engine']} | {c['total_s']:.3f} | "
                         f"{c['total_target_s']:g} | {'yes' if c['meets_total_target'] else 'no'} | "
                         f"{c['setup_s']:.3f} | {eng['solve_s']:.3f} |")
    lines += ["", "Set-up: the monodomain's assembly + stability estimate + kernel load (numba's import and cached "
              "kernels: `solver_setup`), the eikonal model's construction. Run: the monodomain's time loop, one "
              "eikonal solve (median; numba's first call, with its import and compile or cache load, is apart). The "
              "targets are the default engine's (issue 15); the numpy engine is the fallback without numba."]
    cmp = report.get("monodomain_numba_vs_numpy") or {}
    if cmp:
        lines += ["", f"Monodomain engines: time loop {cmp['time_loop_speedup']:.2f}x faster with "
                  f"{cmp['engines'][0]} than {cmp['engines'][1]}; activation maps identical to the bit: "
                  f"{'yes' if cmp['identical_activation'] else 'no'}."]
    for c in report["cases"]:
        nv = c.get("numba_vs_numpy")
        if nv:
            lines += ["", f"Eikonal engines ({c['nodes']} nodes): numba {c['engines']['numba']['solve_s']:.3f} s, "
                      f"numpy {c['engines']['numpy']['solve_s']:.3f} s ({nv['speedup']:.1f}x); activation within "
                      f"{nv['max_abs_dT_ms']:.1e} ms (largest), the same nodes activated: "
                      f"{'yes' if nv['same_activated'] else 'no'}."]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=float, default=0.95, help="heart mesh size in mm (default 0.95: 81 k nodes)")
    ap.add_argument("--t-end", type=float, default=150.0, help="simulated time of the monodomain, ms")
    ap.add_argument("--repeat", type=int, default=3, help="eikonal solves per engine, the median is reported")
    ap.add_argument("--eikonal-mesh", action="append", default=[], metavar="FILE",
                    help="also time the eikonal on this mesh file (repeatable)")
    ap.add_argument("--markdown-only", action="store_true",
                    help="write ep.md from the ep.json already in benchmarks/results (no run)")
    ap.add_argument("--case", nargs=4, metavar=("CASE", "SIZE", "PARAMS", "PATH"), help=argparse.SUPPRESS)
    ap.add_argument("--prepare", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.markdown_only:
        (RESULTS / "ep.md").write_text(markdown(json.loads((RESULTS / "ep.json").read_text())))
        return
    if args.case:
        path = args.case[3] or None
        print(json.dumps(run_case(args.case[0], float(args.case[1]), json.loads(args.case[2]), args.repeat, path)))
        return
    if args.prepare is not None:
        from otrbm.simulate import EPParams  # noqa: F401  (import check)

        mesh_file(args.prepare)
        print(json.dumps(calibrate(args.prepare, args.t_end)))
        return
    t0 = time.perf_counter()
    prep = _subprocess(["--prepare", str(args.size), "--t-end", str(args.t_end)])
    if "error" in prep:
        raise SystemExit(prep["error"])
    mesh_seconds = np.load(mesh_file(args.size))["seconds"].tolist()
    cases = []
    runs = [("monodomain", ""), ("monodomain-numpy", ""), ("eikonal", "")]
    runs += [("eikonal", str(Path(f).resolve())) for f in args.eikonal_mesh]
    for case, path in runs:
        res = _subprocess(["--repeat", str(args.repeat), "--case", case, str(args.size), json.dumps(prep["params"]),
                           path])
        res.setdefault("case", case)
        print(json.dumps(res), file=sys.stderr)
        cases.append(res)
    targets = {"monodomain": 8.0, "monodomain-numpy": 8.0, "eikonal": 2.0}  # issue 15 (the numpy path: fallback)
    for c in cases:
        if "total_s" in c:
            c["target_s"] = targets[c["case"]]
            c["meets_target"] = c["total_s"] <= targets[c["case"]]
    loops = {c["case"]: c for c in cases if c["case"].startswith("monodomain") and "seconds" in c}
    compare = {}
    if len(loops) == 2:
        a, b = (np.load(CACHE / f"{k}-activation.npy") for k in ("monodomain", "monodomain-numpy"))
        compare = {"engines": [loops["monodomain"]["engine"], loops["monodomain-numpy"]["engine"]],
                   "time_loop_speedup": loops["monodomain-numpy"]["seconds"]["time_loop"]
                   / loops["monodomain"]["seconds"]["time_loop"],
                   "identical_activation": bool(np.array_equal(a, b))}
    report = {
        "benchmark": "ep",
        "problem": f"built-in heart generate_heart(size={args.size:g}) with OT-RBM fibres; point stimulus r = 2 mm "
                   f"at the LV apex; monodomain Mitchell-Schaeffer for {args.t_end:g} ms; eikonal solves with both "
                   f"engines (numba, numpy FIM), median of {args.repeat}",
        "mesh_and_fibres_s": {"generate_heart": mesh_seconds[0], "compute_fibers": mesh_seconds[1]},
        **prep,
        "machine": {"python": platform.python_version(), "cpu_count": os.cpu_count(), "platform": platform.platform()},
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "wall_s": time.perf_counter() - t0,
        "cases": cases,
        "monodomain_numba_vs_numpy": compare,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "ep.json").write_text(json.dumps(report, indent=2))
    (RESULTS / "ep.md").write_text(markdown(report))
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
