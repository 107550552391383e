"""Benchmark: pace mapping on the biv-me hearts — localise hidden sites of origin from their 12-lead ECG.

Hearts: the biv-me template and the two frames of patient 1, imported at 2.0 mm (uniform; cached in
``benchmarks/.cache/otva`` by ``benchmarks/otva.py``'s importer). Per heart:

* candidates: :func:`otrbm.study.pacemap_sites.candidate_sites` (200, RVOT + LVOT);
* libraries: the eikonal + template-AP ECG of every candidate with OT-RBM fibres and with ST-RBM
  fibres (:func:`otrbm.study.pacemap_library.build_library`, Dask, cached in
  ``benchmarks/.cache/pacemap``);
* hidden "patients": seeded random endocardial nodes of the candidate regions, half RVOT, half
  LVOT (``--patients``); each one's ECG from the eikonal (OT-RBM fibres) and, for the first
  ``--mono-patients`` of them (half RVOT, half LVOT), from the **monodomain** (Mitchell–Schaeffer,
  OT-RBM fibres, run until every node has activated + 30 ms); on Dask, cached;
* matching (:func:`otrbm.study.pacemap.match_ecg`) of every patient against both libraries, with
  0, 5 and 10 % white noise (σ per lead = level × its largest excursion), both scores.

Reports the localisation error (best site → true site, mm: median, p90), the RVOT/LVOT accuracy,
the grid floor (true site → nearest candidate), per heart and pooled; and timings: one candidate
ECG on an ~90 k-node heart (template at 1.5 mm, graded) and a 200-site library there.
Writes ``benchmarks/results/pacemap.json`` and ``.md``. Nothing is tuned per heart.

    python benchmarks/pacemap.py [--patients 20] [--mono-patients 20] [--workers 2] [--skip-timing]

The full protocol of issue 14 is ``--patients 20 --mono-patients 20`` (three hearts; about 40 min on
2 cores, most of it the 60 monodomain patients); the committed result is that run, and ``config`` in
the JSON states the configuration any run used.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CACHE = HERE / ".cache" / "pacemap"
RESULTS = HERE / "results"
HEARTS = ("template", "patient-f000", "patient-f010")
NOISE = (0.0, 0.05, 0.10)
SCORES = ("combined", "corr")
LIBRARIES = ("otrbm", "streeter")
TEMPERATURES = (0.005, 0.01, 0.02, 0.05)


def bivme_heart(name: str, size: float, min_across: float) -> Path:
    sys.path.insert(0, str(HERE))
    from otva import heart

    return heart(name, size, min_across)


# ----------------------------------------------------------------------------- patients (Dask tasks)
def patient_key(heart_id: str, fibre_id: str, node: int, point, model: str, params) -> str:
    from otrbm.study.runner import _version

    text = json.dumps({"heart": heart_id, "fibres": fibre_id, "node": int(node), "point": np.round(point, 6).tolist(),
                       "model": model, "params": params.to_dict(), "version": _version()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def patient_task(heart, batch: list, model: str, params, folder: str) -> list[dict]:
    """ECGs of hidden sites ``(key, node, point)``: monodomain or eikonal; each persisted as ``<key>.csv``."""
    from otrbm.simulate import Eikonal, Monodomain, Stimulus
    from otrbm.simulate.ecg import eikonal_ecg, monodomain_ecg

    t0 = time.perf_counter()
    sim = (Monodomain(heart.mesh, heart.fibers, params, per_tet=True) if model == "monodomain"
           else Eikonal(heart.mesh, heart.fibers, params, per_tet=True))
    setup = time.perf_counter() - t0
    out = []
    for key, node, point in batch:
        path = Path(folder) / f"{key}.csv"
        t1 = time.perf_counter()
        stim = Stimulus(point=np.asarray(point))
        if model == "monodomain":
            ecg, act = monodomain_ecg(sim, stim, heart.lead_field, every=1.0)
        else:
            act = sim.solve(stim)
            ecg = eikonal_ecg(heart.lead_field, act, heart.template, dt=1.0)
        ecg.to_csv(path)
        out.append({"key": key, "node": int(node), "model": model, "seconds": time.perf_counter() - t1,
                    "setup_s": setup, "samples": len(ecg.time), "activated": float(act.activated.mean())})
    return out


def hidden_sites(grid, n: int, seed: int) -> list[tuple[str, int]]:
    """``n`` random endocardial nodes of the candidate regions, alternately RVOT and LVOT (seeded): any prefix
    of the list is half RVOT, half LVOT."""
    rng = np.random.default_rng(seed)
    picks = {}
    for c, k in (("RVOT", n - n // 2), ("LVOT", n // 2)):
        nodes = grid.region_nodes[c]
        picks[c] = [int(v) for v in rng.choice(nodes, size=min(k, len(nodes)), replace=False)]
    out = []
    for i in range(max(len(v) for v in picks.values())):
        out += [(c, picks[c][i]) for c in ("RVOT", "LVOT") if i < len(picks[c])]
    return out


def patients(client, mesh, tet_f, sites, model: str, params, settings) -> dict[int, Path]:
    """node → CSV of each hidden site's ECG (run on Dask what the cache lacks)."""
    from otrbm.simulate.leads import standard_electrodes
    from otrbm.study.pacemap_library import array_digest, heart_task

    folder = CACHE / "patients"
    folder.mkdir(parents=True, exist_ok=True)
    hid, fid = array_digest(mesh.points, mesh.tets), array_digest(tet_f)
    rows = [(patient_key(hid, fid, v, mesh.points[v], model, params), v, mesh.points[v].tolist()) for _, v in sites]
    todo = [r for r in rows if not (folder / f"{r[0]}.csv").is_file()]
    if todo:
        electrodes = standard_electrodes(mesh, settings.torso)
        mesh_f, fib_f = client.scatter([mesh, tet_f])
        heart = client.submit(heart_task, mesh_f, fib_f, settings, electrodes, pure=False)
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        size = max(1, math.ceil(len(todo) / n_workers)) if model == "monodomain" else 12
        futs = [client.submit(patient_task, heart, todo[i : i + size], model, params, str(folder), pure=False)
                for i in range(0, len(todo), size)]
        for f in futs:
            for rec in f.result():
                print(f"    {model} patient node {rec['node']}: {rec['seconds']:.1f} s", flush=True)
    return {v: folder / f"{k}.csv" for k, v, _ in rows}


# ----------------------------------------------------------------------------- one heart
def prepare(name: str, path: Path, n_sites: int) -> dict:
    from otrbm.io import read_mesh
    from otrbm.rules import fibers_from_fields, solve_ot_fields
    from otrbm.study.configs import compute_config, parse_config
    from otrbm.study.pacemap_sites import candidate_sites

    t0 = time.perf_counter()
    mesh = read_mesh(path)
    fields = solve_ot_fields(mesh)
    ot = fibers_from_fields(fields, fields.params)
    st = compute_config(mesh, parse_config("streeter"))
    fib = {"otrbm": ot.cell_fibers(mesh.tets)[0], "streeter": st.cell_fibers(mesh.tets)[0]}
    grid = candidate_sites(mesh, fields, n=n_sites)
    print(f"  {name}: {mesh.n_points} nodes, {len(grid)} candidates (spacing {grid.spacing_mm:.1f} mm), "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    return {"mesh": mesh, "fibres": fib, "grid": grid, "seconds": time.perf_counter() - t0}


def evaluate(lib, target, truth: np.ndarray, chamber: str, noise: float, seed: int, score: str) -> dict:
    from otrbm.study.pacemap import MatchSettings, add_noise, match_ecg

    t0 = time.perf_counter()
    pm = match_ecg(lib, add_noise(target, noise, seed) if noise else target, MatchSettings(score=score))
    g = lib.grid
    ok = lib.ok
    temps = {}
    for T in TEMPERATURES:  # the chamber mass the true chamber would get at other temperatures
        p = np.where(ok, np.exp((pm.score - pm.score[ok].max()) / T), 0.0)
        temps[str(T)] = float(p[g.chamber == chamber].sum() / p.sum())
    return {"error_mm": float(np.linalg.norm(g.points[pm.best] - truth)), "chamber": chamber,
            "p_true_chamber_by_T": temps, "top_error_mm": float(np.linalg.norm(g.points[pm.ranking[0]] - truth)),
            "predicted": pm.chamber, "p_true_chamber": pm.chamber_probability[chamber],
            "score": float(pm.score[pm.best]),
            "corr": float(pm.corr[pm.best]), "floor_mm": float(np.min(np.linalg.norm(g.points - truth, axis=1))),
            "match_s": time.perf_counter() - t0}


def out_load() -> list[float]:
    return [round(x, 1) for x in os.getloadavg()]


def fresh_build(name: str, method: str, n_sites: int, info: dict, load: list[float]) -> dict | None:
    """The wall time of this library's last build from an empty cache (``CACHE/library_builds.json``): recorded
    now when nothing was reused, else the one recorded by the run that built it (None if unknown)."""
    path = CACHE / "library_builds.json"
    builds = json.loads(path.read_text()) if path.is_file() else {}
    key = f"{name}/{method}/{n_sites}"
    if info["reused"] == 0 and info["failed"] == 0:
        builds[key] = {"wall_s": info["wall_s"], "date": time.strftime("%Y-%m-%d %H:%M:%S"), "load": load,
                       "ran": info["ran"]}
        path.write_text(json.dumps(builds, indent=1) + "\n")
    return builds.get(key)


def run_heart(client, name: str, n_patients: int, n_mono: int, n_sites: int) -> dict:  # long: the per-heart protocol
    from otrbm.simulate import EPParams
    from otrbm.simulate.leads import ECG
    from otrbm.study.pacemap_library import LibrarySettings, build_library

    h = prepare(name, bivme_heart(name, 2.0, 0.0), n_sites)
    mesh, grid = h["mesh"], h["grid"]
    settings = LibrarySettings()
    sites = hidden_sites(grid, n_patients, seed=HEARTS.index(name) + 1)
    libs, lib_info = {}, {}
    for method in LIBRARIES:
        t0 = time.perf_counter()
        libs[method] = build_library(mesh, h["fibres"][method], grid, CACHE / "library", settings, per_tet=True,
                                     client=client)
        lib = libs[method]
        recs = [r for r in lib.records if "seconds_eikonal" in r]
        lib_info[method] = {"wall_s": time.perf_counter() - t0, "ran": lib.ran, "reused": lib.reused,
                            "failed": lib.failed, "heart_task": lib.info,
                            "eikonal_s_median": float(np.median([r["seconds_eikonal"] for r in recs])),
                            "ecg_s_median": float(np.median([r["seconds_ecg"] for r in recs])),
                            "per_candidate_s_median": float(np.median([r["seconds_eikonal"] + r["seconds_ecg"]
                                                                       + r["seconds_setup"] for r in recs])),
                            "per_candidate_cpu_s_median": float(np.median([r["cpu_seconds"] for r in recs
                                                                           if "cpu_seconds" in r] or [math.nan]))}
        lib_info[method]["fresh_build"] = fresh_build(name, method, len(grid), lib_info[method], out_load())
        print(f"  {name} {method} library: {lib.ran} run, {lib.reused} reused, {lib.failed} failed, "
              f"{lib_info[method]['wall_s']:.0f} s", flush=True)
    mono = EPParams(t_margin=30.0)
    mono_sites = sites[:n_mono]
    targets = {"monodomain": patients(client, mesh, h["fibres"]["otrbm"], mono_sites, "monodomain", mono, settings),
               "eikonal": patients(client, mesh, h["fibres"]["otrbm"], sites, "eikonal", EPParams(), settings)}
    if name == HEARTS[0]:
        example(mesh, libs["otrbm"], targets["monodomain"], sites)
    rows = []
    for model, files in targets.items():
        for i, (chamber, node) in enumerate(mono_sites if model == "monodomain" else sites):
            target = ECG.from_csv(files[node])
            for method in LIBRARIES:
                for noise in NOISE:
                    for score in SCORES:
                        r = evaluate(libs[method], target, mesh.points[node], chamber, noise, 1000 + i, score)
                        rows.append({"heart": name, "patient": model, "library": method, "noise": noise,
                                     "score_kind": score, "node": node, **r})
    return {"nodes": mesh.n_points, "tets": mesh.n_tets, "candidates": len(grid), "spacing_mm": grid.spacing_mm,
            "grid_info": grid.info, "prepare_s": h["seconds"], "libraries": lib_info, "rows": rows,
            "hidden": [{"chamber": c, "node": v, "monodomain": i < n_mono} for i, (c, v) in enumerate(sites)]}


def example(mesh, lib, files: dict, sites: list) -> None:
    """``results/pacemap.png``: the map of the first LVOT monodomain patient (OT-RBM library, no noise)."""
    from otrbm.simulate.leads import ECG
    from otrbm.study.pacemap import match_ecg
    from otrbm.study.pacemap_output import render_map

    node = next(v for c, v in sites if c == "LVOT")
    pm = match_ecg(lib, ECG.from_csv(files[node]))
    RESULTS.mkdir(exist_ok=True)
    render_map(mesh, pm, RESULTS / "pacemap.png", truth=mesh.points[node], title="monodomain patient, eikonal library")


# ----------------------------------------------------------------------------- timing on an ~90 k-node heart
def timing(client, n_sites: int, library: bool = True) -> dict:
    from otrbm.io import read_mesh
    from otrbm.rules import fibers_from_fields, solve_ot_fields
    from otrbm.simulate import Eikonal, EPParams, Stimulus
    from otrbm.simulate.ecg import eikonal_ecg
    from otrbm.simulate.leads import standard_electrodes
    from otrbm.study.pacemap_library import LibrarySettings, build_library, heart_task
    from otrbm.study.pacemap_sites import candidate_sites

    path = bivme_heart("template", 1.5, 3.0)
    mesh = read_mesh(path)
    fields = solve_ot_fields(mesh)
    tet_f = fibers_from_fields(fields, fields.params).cell_fibers(mesh.tets)[0]
    grid = candidate_sites(mesh, fields, n=n_sites)
    s = LibrarySettings()
    heart = heart_task(mesh, tet_f, s, standard_electrodes(mesh, s.torso))
    t0 = time.perf_counter()
    model = Eikonal(mesh, tet_f, EPParams(), per_tet=True)
    setup = time.perf_counter() - t0
    model.solve(Stimulus(point=grid.points[0]))  # loads the compiled kernel (numba engine): not counted
    one = []
    for k in np.linspace(0, len(grid) - 1, 6).astype(int):
        t1, c1 = time.perf_counter(), time.process_time()
        act = model.solve(Stimulus(point=grid.points[k]))
        t2, c2 = time.perf_counter(), time.process_time()
        eikonal_ecg(heart.lead_field, act, heart.template, dt=s.dt)
        one.append({"eikonal_s": t2 - t1, "ecg_s": time.perf_counter() - t2, "cpu_s": time.process_time() - c1,
                    "eikonal_cpu_s": c2 - c1, "engine": act.info.get("engine", "?")})
    per = [o["eikonal_s"] + o["ecg_s"] for o in one]
    out = {"heart": path.name, "nodes": mesh.n_points, "tets": mesh.n_tets, "setup_s": setup,
           "lead_field": heart.seconds, "one_candidate": one, "one_candidate_median_s": float(np.median(per)),
           "one_candidate_cpu_median_s": float(np.median([o["cpu_s"] for o in one])),
           "load_during": [round(x, 1) for x in os.getloadavg()],
           "target_one_s": 1.0, "meets_one": bool(np.median(per) <= 1.0),
           "workers": len(client.scheduler_info()["workers"])}
    if library:  # a fresh library of n_sites candidates on this heart, on the cluster
        with tempfile.TemporaryDirectory(dir=CACHE) as tmp:
            t3 = time.perf_counter()
            lib = build_library(mesh, tet_f, grid, tmp, s, per_tet=True, client=client)
            wall = time.perf_counter() - t3
        out.update({"library_heart": path.name, "library_nodes": mesh.n_points, "library_sites": len(grid),
                    "library_wall_s": wall, "library_failed": lib.failed})
    return out


# ----------------------------------------------------------------------------- tables
def _stats(rows: list[dict]) -> dict:
    e = np.array([r["error_mm"] for r in rows])
    ok = np.array([r["chamber"] == r["predicted"] for r in rows])
    floor = np.array([r["floor_mm"] for r in rows])
    return {"n": len(rows), "median_mm": float(np.median(e)), "p90_mm": float(np.percentile(e, 90)),
            "mean_mm": float(e.mean()), "accuracy": float(ok.mean()), "floor_median_mm": float(np.median(floor)),
            "rvot_accuracy": float(np.mean([o for o, r in zip(ok, rows) if r["chamber"] == "RVOT"] or [math.nan])),
            "lvot_accuracy": float(np.mean([o for o, r in zip(ok, rows) if r["chamber"] == "LVOT"] or [math.nan])),
            "mean_p_true_chamber": float(np.mean([r["p_true_chamber"] for r in rows])),
            "mean_p_true_chamber_by_T": {T: float(np.mean([r["p_true_chamber_by_T"][T] for r in rows]))
                                         for T in rows[0]["p_true_chamber_by_T"]},
            "top_median_mm": float(np.median([r["top_error_mm"] for r in rows])),
            "median_best_score": float(np.median([r["score"] for r in rows]))}


def tables(rows: list[dict]) -> list[dict]:
    out = []
    keys = sorted({(r["patient"], r["library"], r["score_kind"], r["noise"]) for r in rows},
                  key=lambda k: (k[0] != "monodomain", LIBRARIES.index(k[1]), SCORES.index(k[2]), k[3]))
    for key in keys:
        sel = [r for r in rows if (r["patient"], r["library"], r["score_kind"], r["noise"]) == key]
        hearts = {h: _stats([r for r in sel if r["heart"] == h]) for h in dict.fromkeys(r["heart"] for r in sel)}
        out.append({"patient": key[0], "library": key[1], "score": key[2], "noise": key[3], "pooled": _stats(sel),
                    "hearts": hearts})
    return out


def markdown(out: dict) -> str:  # long: the report layout
    lines = ["# Pace mapping on the biv-me hearts (benchmarks/pacemap.py)", "",
             f"Protocol: **{out['config']['protocol']}**. Command: `{out['command']}`.", "",
             f"Machine: {out['machine']}; {out['date']}; load average at start/end {out['load_start']} / "
             f"{out['load_end']} (2 shared cores: timings are of a loaded machine). Total wall {out['wall_s']:.0f} s.",
             "", f"Hearts at 2.0 mm (uniform), {out['config']['candidates']} candidates each (RVOT + LVOT endocardium, "
             "farthest-point sampling); "
             f"{out['patients_per_heart']} hidden sites per heart (half RVOT, half LVOT, seeded), of which "
             f"{out['config']['monodomain_patients_per_heart']} also with a monodomain ECG. Library: eikonal "
             "(cv 0.6 m/s, conductivity ratio 2.5) + template AP, lead field with the calibrated conductivities. "
             "Patients: Mitchell–Schaeffer monodomain with OT-RBM fibres (the issue's patient) and the eikonal with "
             "OT-RBM fibres (the library's own model: isolates fibre mismatch and noise from model error). Error = "
             "distance from the best site to the true site; floor = distance from the true site to the nearest "
             "candidate (the best a grid can do). Noise σ per lead = level × the lead's largest excursion.", "",
             "| heart | nodes | candidates (RVOT/LVOT) | spacing mm | library s (OT / ST) | per candidate s (wall / "
             "CPU) |", "| --- | --- | --- | --- | --- | --- |"]
    for name, h in out["hearts"].items():
        c = h["grid_info"]["candidates"]
        li = h["libraries"]
        walls = " / ".join(f"{li[m]['wall_s']:.0f} ({li[m]['ran']} run" + (
            f"; {li[m]['fresh_build']['wall_s']:.0f} when built, {li[m]['fresh_build']['date']})"
            if li[m]["reused"] and li[m].get("fresh_build") else ")") for m in LIBRARIES)
        lines.append(f"| {name} | {h['nodes']} | {h['candidates']} ({c['RVOT']}/{c['LVOT']}) | {h['spacing_mm']:.1f} | "
                     f"{walls} | "
                     f"{li['otrbm']['per_candidate_s_median']:.2f} / {li['otrbm']['per_candidate_cpu_s_median']:.2f} |")
    lines += ["", "## Localisation (pooled over the hearts)", "",
              "| patient | library | score | noise | n | median mm | p90 mm | floor mm | chamber acc. | RVOT | LVOT | "
              "mean P(true chamber) |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for t in out["tables"]:
        p = t["pooled"]
        lines.append(f"| {t['patient']} | {t['library']} | {t['score']} | {100 * t['noise']:.0f} % | {p['n']} | "
                     f"{p['median_mm']:.1f} | {p['p90_mm']:.1f} | {p['floor_median_mm']:.1f} | "
                     f"{100 * p['accuracy']:.0f} % | {100 * p['rvot_accuracy']:.0f} % | "
                     f"{100 * p['lvot_accuracy']:.0f} % | {p['mean_p_true_chamber']:.2f} |")
    lines += ["", "## Softmax temperature: mean probability of the true chamber", "",
              "| patient | library | score | noise | " + " | ".join(f"T = {T}" for T in TEMPERATURES) + " |",
              "| --- | --- | --- | --- | " + " | ".join("---" for _ in TEMPERATURES) + " |"]
    for t in out["tables"]:
        if t["noise"] in (0.0, 0.10):
            by = t["pooled"]["mean_p_true_chamber_by_T"]
            lines.append(f"| {t['patient']} | {t['library']} | {t['score']} | {100 * t['noise']:.0f} % | "
                         + " | ".join(f"{by[str(T)]:.2f}" for T in TEMPERATURES) + " |")
    lines += ["", "## Per heart (monodomain patient, combined score)", "",
              "| library | noise | heart | median mm | p90 mm | chamber acc. |",
              "| --- | --- | --- | --- | --- | --- |"]
    for t in out["tables"]:
        if t["patient"] == "monodomain" and t["score"] == "combined":
            for name, p in t["hearts"].items():
                lines.append(f"| {t['library']} | {100 * t['noise']:.0f} % | {name} | {p['median_mm']:.1f} | "
                             f"{p['p90_mm']:.1f} | {100 * p['accuracy']:.0f} % |")
    tg = out.get("targets", {})
    lines += ["", "## Targets", ""]
    for k, v in tg.items():
        lines.append(f"* {k}: {v}")
    tm = out.get("timing")
    if tm:
        lines += ["", f"Timing heart: {tm['heart']} ({tm['nodes']} nodes, {tm['tets']} tets); eikonal set-up "
                  f"{tm['setup_s']:.1f} s, lead field {tm['lead_field']['lead_field']:.1f} s; one candidate (eikonal "
                  f"+ ECG, median of {len(tm['one_candidate'])}) {tm['one_candidate_median_s']:.2f} s wall, "
                  f"{tm['one_candidate_cpu_median_s']:.2f} s CPU (load {tm['load_during']}); "
                  + (f"{tm['library_sites']}-site library {tm['library_wall_s']:.0f} s on {tm['workers']} Dask "
                     "workers." if "library_wall_s" in tm else "no library built on it (--no-timing-library).")]
    return "\n".join(lines) + "\n"


def _targets(out: dict) -> dict:
    tg = {}
    for patient in ("monodomain", "eikonal"):
        base = next((t["pooled"] for t in out["tables"] if (t["patient"], t["library"], t["score"], t["noise"]) ==
                     (patient, "otrbm", "combined", 0.0)), None)
        if base is None:
            continue
        few = f" (n = {base['n']}: too few to judge the target)" if base["n"] < 20 else f" (n = {base['n']})"
        tg[f"median error ≤ 5 mm ({patient} patient, OT-RBM library, no noise)"] = (
            f"{base['median_mm']:.1f} mm, p90 {base['p90_mm']:.1f} mm, grid floor {base['floor_median_mm']:.1f} mm"
            f"{few} — {'met' if base['median_mm'] <= 5 else 'NOT met'}")
        tg[f"≥ 95 % correct chamber ({patient} patient, same)"] = (
            f"{100 * base['accuracy']:.0f} %{few} — {'met' if base['accuracy'] >= 0.95 else 'NOT met'}")
    tm = out.get("timing")
    if tm:
        tg["one candidate ECG ≤ 1 s on an ~80 k-node heart"] = (
            f"{tm['one_candidate_median_s']:.2f} s wall at load {tm['load_during'][0]:g} on 2 cores "
            f"({tm['one_candidate_cpu_median_s']:.2f} s CPU) on {tm['nodes']} nodes — "
            f"{'met' if tm['meets_one'] else 'NOT met'} (wall); "
            f"{'met' if tm['one_candidate_cpu_median_s'] <= 1 else 'NOT met'} (CPU)")
    lib = library_timing(out)
    if lib:
        tg[f"{lib['sites']}-site library ≤ 5 min"] = (
            f"{lib['wall_s']:.0f} s on {lib['nodes']} nodes ({lib['where']}, {lib['workers']} Dask workers, a "
            f"fresh cache) — {'met' if lib['wall_s'] <= 300 and lib['sites'] >= 200 else 'NOT met'}")
    return tg


def library_timing(out: dict) -> dict | None:
    """The library wall time reported against the 5-minute target: the timing heart's own library when it was
    built, else the first heart's OT-RBM library when it was simulated in full in this run (no reuse)."""
    tm = out.get("timing") or {}
    workers = out["config"]["workers"]
    if "library_wall_s" in tm:
        return {"wall_s": tm["library_wall_s"], "nodes": tm["library_nodes"], "sites": tm["library_sites"],
                "where": tm["library_heart"], "workers": workers}
    for name, h in out["hearts"].items():
        fresh = h["libraries"]["otrbm"].get("fresh_build")
        if fresh:
            when = "this run" if h["libraries"]["otrbm"]["reused"] == 0 else f"built by the run of {fresh['date']}"
            return {"wall_s": fresh["wall_s"], "nodes": h["nodes"], "sites": h["candidates"],
                    "where": f"{name}, OT-RBM library, {when}, load {fresh['load'][0]:g}", "workers": workers}
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--patients", type=int, default=20, help="hidden sites per heart (half RVOT, half LVOT)")
    ap.add_argument("--mono-patients", type=int, default=None, help="of those, how many get a monodomain ECG "
                    "(default all; half RVOT, half LVOT)")
    ap.add_argument("--sites", type=int, default=200, help="candidates per heart")
    ap.add_argument("--hearts", default=",".join(HEARTS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-timing", action="store_true")
    ap.add_argument("--from-json", action="store_true", help="only rewrite the markdown (and targets) from "
                    "results/pacemap.json; simulate nothing")
    ap.add_argument("--no-timing-library", action="store_true", help="time one candidate on the large heart, but "
                    "build no library there (the library time is then the first heart's)")
    args = ap.parse_args()
    if args.from_json:
        out = json.loads((RESULTS / "pacemap.json").read_text())
        out["targets"] = _targets(out)
        (RESULTS / "pacemap.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
        (RESULTS / "pacemap.md").write_text(markdown(out))
        return
    from otrbm.study.runner import dask_client

    t0 = time.perf_counter()
    CACHE.mkdir(parents=True, exist_ok=True)
    out = {"benchmark": "pacemap", "date": time.strftime("%Y-%m-%d %H:%M:%S"),
           "machine": f"{platform.python_version()}, {os.cpu_count()} cores, {platform.platform()}",
           "load_start": [round(x, 1) for x in os.getloadavg()], "patients_per_heart": args.patients, "hearts": {}}
    n_mono = args.patients if args.mono_patients is None else min(args.mono_patients, args.patients)
    full = args.patients >= 20 and n_mono >= 20 and args.sites >= 200 and len(args.hearts.split(",")) == len(HEARTS)
    out["config"] = {"hearts": args.hearts.split(","), "candidates": args.sites, "patients_per_heart": args.patients,
                     "monodomain_patients_per_heart": n_mono, "workers": args.workers, "timing": not args.skip_timing,
                     "protocol": "full (issue 14)" if full else
                     "REDUCED: fewer monodomain patients per heart than the issue's 20 (they do not fit in ~10 min "
                     "on the shared 2-core machine); eikonal patients for all hidden sites"}
    client, cluster = dask_client(None, args.workers, 2 * args.workers)
    try:
        for name in args.hearts.split(","):
            out["hearts"][name] = run_heart(client, name, args.patients, n_mono, args.sites)
        if not args.skip_timing:
            out["timing"] = timing(client, args.sites, library=not args.no_timing_library)
    finally:
        client.close()
        cluster.close()
    rows = [r for h in out["hearts"].values() for r in h["rows"]]
    out["command"] = "python benchmarks/pacemap.py " + " ".join(sys.argv[1:])
    out["tables"] = tables(rows)
    out["targets"] = _targets(out)
    out["wall_s"] = time.perf_counter() - t0
    out["load_end"] = [round(x, 1) for x in os.getloadavg()]
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "pacemap.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    (RESULTS / "pacemap.md").write_text(markdown(out))
    print(markdown(out))


if __name__ == "__main__":
    main()
