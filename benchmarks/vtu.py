"""Benchmark: ``.vtu`` encodings, written and read, on fibre files of real size.

Cases: the fibre output (``compute_fibers(...).to_mesh``) of the cached ``heart-80k`` (81 k nodes) and
``patient-1.0mm`` (248 k nodes) meshes of ``benchmarks/fibers.py`` (built there when missing). Per encoding
(``none``: base64 inline, uncompressed, encoded and decoded with numpy by :mod:`otrbm.io.vtu_binary`;
``zlib``; ``lz4``; and ``none (VTK)``: the same layout encoded by VTK's writer and read by VTK's reader,
which otrbm used before): ``encode_s`` (the file's bytes in memory), ``write_s`` (``write_mesh``: encode,
free-space check, temporary file, fsync, read-back of the header, rename), ``read_s`` (``read_mesh``),
``size_mb``. Medians of 5 calls, the encodings interleaved within each round (this machine's run-to-run noise
is ±10–30 %). Writes ``benchmarks/results/vtu.json`` and ``.md``.

    python benchmarks/vtu.py
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
ENCODINGS = ("none", "zlib", "lz4", "none (VTK)")
NOTE = ("seconds are medians of 5 (encodings interleaved per round): encode_s = the file's bytes in memory, "
        "write_s = write_mesh whole, read_s = read_mesh; 'none (VTK)' is the default layout encoded by VTK's writer "
        "and read by VTK's reader, its write_s being write_mesh's with VTK's encoding time in place of numpy's")


def run_case(case: str, repeats: int = 5) -> dict:
    import otrbm.io.vtk as vtk_io
    from fibers import mesh_for
    from otrbm.io import read_mesh, write_mesh
    from otrbm.io.vtk import encode_vtk
    from otrbm.mesh.interop import to_vtk
    from otrbm.rules import compute_fibers

    mesh = mesh_for(case)
    out = compute_fibers(mesh).to_mesh(mesh)
    grid = to_vtk(out)
    decoded = vtk_io.decoded_arrays
    runs = {e: {"encode_s": [], "write_s": [], "read_s": []} for e in ENCODINGS}
    sizes = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            for enc in ENCODINGS:
                vtk_path = enc == "none (VTK)"
                comp = "none" if vtk_path else enc
                path = Path(tmp) / f"{comp}.vtu"
                t = time.perf_counter()
                encode_vtk(grid, ".vtu", compression=comp, numpy=not vtk_path)
                runs[enc]["encode_s"].append(time.perf_counter() - t)
                t = time.perf_counter()
                write_mesh(out, path, compression=comp)
                runs[enc]["write_s"].append(time.perf_counter() - t)
                if vtk_path:  # VTK's writer's time in place of the numpy encoding
                    runs[enc]["write_s"][-1] += runs[enc]["encode_s"][-1] - runs["none"]["encode_s"][-1]
                vtk_io.decoded_arrays = (lambda p: None) if vtk_path else decoded  # None: VTK's reader
                try:
                    t = time.perf_counter()
                    read_mesh(path)
                    runs[enc]["read_s"].append(time.perf_counter() - t)
                finally:
                    vtk_io.decoded_arrays = decoded
                sizes[enc] = path.stat().st_size / 1e6
    return {"case": case, "nodes": out.n_points, "tets": out.n_tets, "point_arrays": len(out.point_data),
            "encodings": {e: {**{k: statistics.median(v) for k, v in r.items()}, "runs": r, "size_mb": sizes[e]}
                          for e, r in runs.items()}}


def markdown(report: dict) -> str:
    rows = ["# `.vtu` encodings (benchmarks/vtu.py)", "", f"{report['date']}; 2 cores; medians of 5, encodings "
            "interleaved. `none (VTK)`: the default layout encoded by VTK's writer and read by VTK's reader "
            "(otrbm before); its write time is `write_mesh`'s with VTK's encoding time in place of numpy's.", "",
            "| case | nodes | encoding | encode s | write s | read s | MB |",
            "| --- | --- | --- | --- | --- | --- | --- |"]
    for c in report["cases"]:
        for e, r in c["encodings"].items():
            rows.append(f"| {c['case']} | {c['nodes']} | {e} | {r['encode_s']:.2f} | {r['write_s']:.2f} | "
                        f"{r['read_s']:.2f} | {r['size_mb']:.1f} |")
    return "\n".join(rows) + "\n"


def main() -> None:
    cases = sys.argv[1].split(",") if len(sys.argv) > 1 else ["heart-80k", "patient-1.0mm"]
    report = {"benchmark": "vtu", "machine": platform.platform(), "date": datetime.now().isoformat(" ", "seconds"),
              "note": NOTE,
              "cases": [run_case(c) for c in cases]}
    results = HERE / "results"
    (results / "vtu.json").write_text(json.dumps(report, indent=2))
    (results / "vtu.md").write_text(markdown(report))
    print(markdown(report))


if __name__ == "__main__":
    main()
