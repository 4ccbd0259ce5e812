"""Benchmark: decode + triangulate a four-camera 1 MP fringe scan (Gray + 4-step, both directions), one core.

Run with one BLAS/OpenMP thread::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 python benchmarks/bench_fringe.py

Set-up: :func:`sightline.synth.fringe.demo_unit` with four 1024 × 1024 opencv5 cameras and a
1280 × 800 projector, a step block (16 × 16 × 5 mm) on a plane, noise 1 grey level, blur 0.8 px,
uint8 images; 4 steps + 8 / 7 Gray frames in x / y (no white/black/gamma frames: 23 frames per
camera). Rendering is not timed. Timed, best of 3: decoding of all cameras, correspondences (related
pixel regions), triangulation. The per-model ray tables (built once per rig, with their bilinear
coefficient tables) are timed separately. Peak memory: ``tracemalloc`` peak of numpy allocations over
one decode + triangulate pass.

``--before COMMIT`` also times that commit's ``detect/fringe.py`` and ``measure/triangulate.py``
(loaded from git into a temporary directory) on the same renders, the two alternating round by
round, so both columns see the same machine load::

    python benchmarks/bench_fringe.py --before 8a37615
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from sightline.detect.fringe import PatternSet, decode  # noqa: E402
from sightline.measure.triangulate import _TABLES, RayTable, correspondences, triangulate  # noqa: E402
from sightline.synth import fringe as sf  # noqa: E402


def _load_commit(commit):
    """``(fringe, triangulate)`` modules of ``commit``, imported from files written by ``git show``."""
    root = Path(__file__).resolve().parents[1]
    tmp = Path(tempfile.mkdtemp(prefix="bench_fringe_"))
    mods = []
    for name, rel in (("before_fringe", "src/sightline/detect/fringe.py"),
                      ("before_triangulate", "src/sightline/measure/triangulate.py")):
        f = tmp / f"{name}.py"
        f.write_text(subprocess.run(["git", "-C", str(root), "show", f"{commit}:{rel}"], check=True,
                                    capture_output=True, text=True).stdout)
        spec = importlib.util.spec_from_file_location(name, f)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        mods.append(mod)
    return mods


def main():
    before = None
    if "--before" in sys.argv:
        before = _load_commit(sys.argv[sys.argv.index("--before") + 1])
    unit = sf.demo_unit((1024, 1024), (1280, 800))
    ps = PatternSet(1280, 800, 4, 16.0, gamma_levels=0)
    frames = [n for n in ps.frame_names if n.startswith(("phase_", "gray_"))]
    t0 = time.perf_counter()
    r = sf.render_fringe(unit, sf.step_scene(5.0), ps, frames=frames, noise=1.0, blur=0.8, seed=0)
    t_render = time.perf_counter() - t0
    t0 = time.perf_counter()
    for c in unit.cameras:
        _TABLES[hash(c.model)] = RayTable(c.model)
        _TABLES[hash(c.model)].bilinear
    t_table = time.perf_counter() - t0
    if before is not None:
        for c in unit.cameras:
            before[1].ray_table(c.model)

    def run(dtype=np.float64, mods=None):
        dec, corr_fn, tri = (decode, correspondences, triangulate) if mods is None else \
            (mods[0].decode, mods[1].correspondences, mods[1].triangulate)
        t = [time.perf_counter()]
        decs = [dec(img, ps) for img in r.images]
        t.append(time.perf_counter())
        corr = corr_fn(decs, (ps.width, ps.height))
        t.append(time.perf_counter())
        cloud = tri(corr, unit.cameras, dtype=dtype)
        t.append(time.perf_counter())
        return np.diff(t), cloud, decs, corr

    best = best_b = None
    for _ in range(3):
        if before is not None:
            dt_b, cloud_b, decs_b, _ = run(mods=before)
            best_b = dt_b if best_b is None else np.minimum(best_b, dt_b)
        dt, cloud, decs, corr = run()
        best = dt if best is None else np.minimum(best, dt)
    best32 = None
    for _ in range(3):
        dt32, cloud32, _, _ = run(np.float32)
        best32 = dt32 if best32 is None else np.minimum(best32, dt32)
    dev = np.linalg.norm(cloud32.points - cloud.points, axis=1) * 1000 if len(cloud32) == len(cloud) else None
    exact_err = max(t.max_error_px for t in _TABLES.values())
    tracemalloc.start()
    run()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    input_mb = sum(a.nbytes for img in r.images for a in img.values()) / 2**20
    rows = [("cameras × pixels", f"4 × {1024 * 1024:,}"), ("frames per camera", str(len(frames))),
            ("input images (MiB)", f"{input_mb:.0f}"),
            ("decode, 4 cameras (s)", f"{best[0]:.3f}"), ("correspondences (s)", f"{best[1]:.3f}"),
            ("triangulation (s)", f"{best[2]:.3f}"), ("decode + triangulate total (s)", f"{best.sum():.3f}"),
            ("target (s)", "≤ 1.0"),
            ("triangulation, float32 arithmetic (s)", f"{best32[2]:.3f}"),
            ("float32 − float64 points: median / p99 / max (µm)",
             "n/a" if dev is None else f"{np.median(dev):.3f} / {np.percentile(dev, 99):.3f} / {dev.max():.3f}"),
            ("ray tables, once per rig (s)", f"{t_table:.3f}"),
            ("ray table vs exact unproject, max (px)", f"{exact_err:.1e}"),
            ("rendering, not timed (s)", f"{t_render:.1f}"), ("points", f"{len(cloud):,}"),
            ("valid pixels", f"{sum(int(d.mask.sum()) for d in decs):,}"),
            ("mean residual (µm)", f"{1000 * cloud.mean_residual:.3f}"),
            ("peak memory, tracemalloc (MiB)", f"{peak / 2**20:.0f}")]
    if before is not None:
        # the before code's float64 triangulation of *these* correspondences is the reference
        ref = before[1].triangulate(corr, unit.cameras)
        dref = np.linalg.norm(ref.points - cloud.points, axis=1) * 1000 if len(ref) == len(cloud) else None
        rows += [("before: decode / correspondences / triangulation (s)",
                  f"{best_b[0]:.3f} / {best_b[1]:.3f} / {best_b[2]:.3f}"),
                 ("before: decode + triangulate total (s)", f"{best_b.sum():.3f}"),
                 ("before: points, mean residual (µm)", f"{len(cloud_b):,}, {1000 * cloud_b.mean_residual:.3f}"),
                 ("points vs before's float64 on the same correspondences, max (µm)",
                  "n/a" if dref is None else f"{dref.max():.4f}"),
                 ("decoded u, v vs before, max (px)",
                  f"{max(float(np.nanmax(np.abs(a.u - b.u))) for a, b in zip(decs, decs_b)):.1e}, "
                  f"{max(float(np.nanmax(np.abs(a.v - b.v))) for a, b in zip(decs, decs_b)):.1e}"),
                 ("masks identical to before", str(all(np.array_equal(a.mask, b.mask) for a, b in zip(decs, decs_b))))]
    w = max(len(a) for a, _ in rows)
    print("| quantity | value |\n|---|---|")
    for a, b in rows:
        print(f"| {a:<{w}} | {b} |")


if __name__ == "__main__":
    main()
