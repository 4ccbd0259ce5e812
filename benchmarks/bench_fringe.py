"""Benchmark: decode + triangulate a four-camera 1 MP fringe scan (Gray + 4-step, both directions), one core.

Run with one BLAS/OpenMP thread::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 python benchmarks/bench_fringe.py

Set-up: :func:`sightline.synth.fringe.demo_unit` with four 1024 × 1024 opencv5 cameras and a
1280 × 800 projector, a step block (16 × 16 × 5 mm) on a plane, noise 1 grey level, blur 0.8 px,
uint8 images; 4 steps + 8 / 7 Gray frames in x / y (no white/black/gamma frames: 23 frames per
camera). Rendering is not timed. Timed, best of the rounds: decoding of all cameras, correspondences (related
pixel regions), triangulation. The per-model ray tables (built once per rig, with their bilinear
coefficient tables) are timed separately. Peak memory: ``tracemalloc`` peak of numpy allocations over
one decode + triangulate pass, and the process's peak resident size (``VmHWM``) over that pass (reset
before it: images, tables and the interpreter included) and over the whole run (rendering included).

Each stage is timed twice: wall clock (``perf_counter``) and the process's CPU time (``process_time``,
which a busy shared machine inflates far less than the wall clock: it leaves out the time the
process waits for a core); both are best of the rounds, and the load average is printed at the start
and the end. ``--rounds N`` sets the number of rounds (default 5).

``--before COMMIT`` also times that commit's decoding, correspondences and triangulation on the same
renders, the two alternating round by round, so both columns see the same machine load. The
commit's whole ``src/sightline`` is written by ``git archive`` into a temporary directory and
imported under the package name ``before_sightline``; cameras are handed to it as its own
``PosedCamera`` objects, or for code before that type as the ``(model, rvec, tvec)`` tuples it read::

    python benchmarks/bench_fringe.py --before 8a37615 --rounds 9
"""

from __future__ import annotations

import importlib
import os
import re
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _peak import peak_rss_mb, reset_peak  # noqa: E402 (benchmarks/_peak.py, beside this script)
from sightline.detect.fringe import PatternSet, decode  # noqa: E402
from sightline.measure.correspondences import correspondences  # noqa: E402
from sightline.measure.triangulate import triangulate  # noqa: E402
from sightline.models.raytable import _TABLES, RayTable, clear_grids  # noqa: E402
from sightline.synth import fringe as sf  # noqa: E402


def _load_commit(commit):
    """``(fringe, triangulate)`` modules of ``commit``'s package, imported as ``before_sightline``."""
    root = Path(__file__).resolve().parents[1]
    tmp = Path(tempfile.mkdtemp(prefix="bench_fringe_"))
    tar = subprocess.run(["git", "-C", str(root), "archive", commit, "src/sightline"], check=True,
                         capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=tar, check=True)
    pkg = tmp / "before_sightline"
    (tmp / "src" / "sightline").rename(pkg)
    for f in pkg.rglob("*.py"):
        text = f.read_text(encoding="utf-8")
        text = re.sub(r"\bsightline\.", "before_sightline.", text)
        text = re.sub(r"^(\s*)import sightline\b", r"\1import before_sightline", text, flags=re.M)
        text = re.sub(r"\bfrom sightline import\b", "from before_sightline import", text)
        f.write_text(text, encoding="utf-8")
    sys.path.insert(0, str(tmp))
    return [importlib.import_module("before_sightline.detect.fringe"),
            importlib.import_module("before_sightline.measure.triangulate")]


def _trim():
    """Hand the allocator's free pages back (glibc ``malloc_trim``), so the peak RSS rows start from what is held."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _as_tuples(cameras):
    """The cameras as the ``before_sightline`` package takes them: its own ``PosedCamera`` objects where it has
    that type, else ``(model, rvec, tvec)`` per camera (what triangulation code before ``PosedCamera`` read)."""
    models = importlib.import_module("before_sightline.models")
    if hasattr(models, "PosedCamera"):
        geometry = importlib.import_module("before_sightline.geometry")
        return [models.PosedCamera(models.CameraModel.from_dict(c.model.to_dict()),
                                   geometry.Pose.from_vector(c.cam_from_world.vector), c.name) for c in cameras]
    return [(c.model, c.cam_from_world.rvec, c.cam_from_world.t) for c in cameras]


#: timed rounds (the best of them is reported; the shared machine's load moves single rounds by ±30 %)
ROUNDS = 5


def main():
    before = None
    load0 = os.getloadavg()
    rounds = int(sys.argv[sys.argv.index("--rounds") + 1]) if "--rounds" in sys.argv else ROUNDS
    if "--before" in sys.argv:
        before = _load_commit(sys.argv[sys.argv.index("--before") + 1])
    unit = sf.demo_unit((1024, 1024), (1280, 800))
    ps = PatternSet(1280, 800, 4, 16.0, gamma_levels=0)
    frames = [n for n in ps.frame_names if n.startswith(("phase_", "gray_"))]
    t0 = time.perf_counter()
    r = sf.render_fringe(unit, sf.step_scene(5.0), ps, frames=frames, noise=1.0, blur=0.8, seed=0)
    t_render = time.perf_counter() - t0
    r.truth.clear()                     # the frames alone are the input: the renders' truth and rays are dropped
    clear_grids()
    _trim()
    t0 = time.perf_counter()
    for c in unit.cameras:
        _TABLES[hash(c.model)] = RayTable(c.model)
        _TABLES[hash(c.model)].bilinear
    t_table = time.perf_counter() - t0
    cams_before = _as_tuples(unit.cameras) if before is not None else None
    if before is not None:
        for c in cams_before:
            before[1].ray_table(c.model if hasattr(c, "model") else c[0])

    def run(mods=None):
        dec, corr_fn, tri, cams = (decode, correspondences, triangulate, unit.cameras) if mods is None else \
            (mods[0].decode, mods[1].correspondences, mods[1].triangulate, cams_before)
        t = [(time.perf_counter(), time.process_time())]
        decs = [dec(img, ps) for img in r.images]
        t.append((time.perf_counter(), time.process_time()))
        corr = corr_fn(decs, (ps.width, ps.height))
        t.append((time.perf_counter(), time.process_time()))
        cloud = tri(corr, cams)
        t.append((time.perf_counter(), time.process_time()))
        return np.diff(np.array(t), axis=0).T, cloud, decs, corr      # (wall, cpu) × 3 stages

    best = best_b = None
    tot = [[], []]                                   # whole passes (wall, cpu) of now and before, per round
    tot_b = [[], []]
    for _ in range(rounds):
        if before is not None:
            dt_b, cloud_b, decs_b, _ = run(mods=before)
            best_b = dt_b if best_b is None else np.minimum(best_b, dt_b)
            tot_b[0].append(dt_b[0].sum())
            tot_b[1].append(dt_b[1].sum())
        dt, cloud, decs, corr = run()
        best = dt if best is None else np.minimum(best, dt)
        tot[0].append(dt[0].sum())
        tot[1].append(dt[1].sum())
    load1 = os.getloadavg()
    exact_err = max(t.max_error_px for t in _TABLES.values())
    run_peak = peak_rss_mb()
    _trim()                             # from what is held, not from the pages earlier rounds left to the allocator
    reset_peak()
    run()
    pass_rss = peak_rss_mb()
    tracemalloc.start()
    run()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    input_mb = sum(a.nbytes for img in r.images for a in img.values()) / 2**20
    rows = [("cameras × pixels", f"4 × {1024 * 1024:,}"), ("frames per camera", str(len(frames))),
            ("input images (MiB)", f"{input_mb:.0f}"),
            ("rounds (best of), load average at start / end", f"{rounds}, {load0[0]:.1f} / {load1[0]:.1f}"),
            ("decode, 4 cameras (s)", f"{best[0, 0]:.3f}"), ("correspondences (s)", f"{best[0, 1]:.3f}"),
            ("triangulation (s)", f"{best[0, 2]:.3f}"), ("decode + triangulate total (s)", f"{best[0].sum():.3f}"),
            ("fastest whole pass, wall (s)", f"{min(tot[0]):.3f}"),
            ("CPU time: decode / correspondences / triangulation (s)",
             f"{best[1, 0]:.3f} / {best[1, 1]:.3f} / {best[1, 2]:.3f}"),
            ("CPU time: total (s); fastest whole pass (s)", f"{best[1].sum():.3f}; {min(tot[1]):.3f}"),
            ("target (s)", "≤ 0.5"),
            ("ray tables, once per rig (s)", f"{t_table:.3f}"),
            ("ray table vs exact unproject, max (px)", f"{exact_err:.1e}"),
            ("rendering, not timed (s)", f"{t_render:.1f}"), ("points", f"{len(cloud):,}"),
            ("valid pixels", f"{sum(int(d.mask.sum()) for d in decs):,}"),
            ("mean residual (µm)", f"{1000 * cloud.mean_residual:.3f}"),
            ("peak memory, tracemalloc (MiB)", f"{peak / 2**20:.0f}"),
            ("peak RSS over one pass, frames + tables + last round held (MB)", f"{pass_rss:.0f}"),
            ("peak RSS of the run, rendering included (MB)", f"{max(run_peak, pass_rss):.0f}")]
    if before is not None:
        # the before code's float64 triangulation of *these* correspondences is the reference
        ref = before[1].triangulate(corr, cams_before)
        dref = np.linalg.norm(ref.points - cloud.points, axis=1) * 1000 if len(ref) == len(cloud) else None
        rows += [("before: decode / correspondences / triangulation (s)",
                  f"{best_b[0, 0]:.3f} / {best_b[0, 1]:.3f} / {best_b[0, 2]:.3f}"),
                 ("before: decode + triangulate total (s)", f"{best_b[0].sum():.3f}"),
                 ("before: fastest whole pass, wall (s)", f"{min(tot_b[0]):.3f}"),
                 ("before: CPU time: decode / correspondences / triangulation (s)",
                  f"{best_b[1, 0]:.3f} / {best_b[1, 1]:.3f} / {best_b[1, 2]:.3f}"),
                 ("before: CPU time: total (s); fastest whole pass (s)",
                  f"{best_b[1].sum():.3f}; {min(tot_b[1]):.3f}"),
                 ("now / before, median of the rounds' whole passes: wall; CPU",
                  f"{np.median(tot[0]) / np.median(tot_b[0]):.3f}; {np.median(tot[1]) / np.median(tot_b[1]):.3f}"),
                 ("before: points, mean residual (µm)", f"{len(cloud_b):,}, {1000 * cloud_b.mean_residual:.3f}"),
                 ("points vs before's float64 on the same correspondences, max (µm)",
                  "n/a" if dref is None else f"{dref.max():.4f}"),
                 ("decoded u, v vs before, max (px)",
                  f"{max(float(np.nanmax(np.abs(a.u - b.u))) for a, b in zip(decs, decs_b)):.1e}, "
                  f"{max(float(np.nanmax(np.abs(a.v - b.v))) for a, b in zip(decs, decs_b)):.1e}"),
                 ("masks identical to before", str(all(np.array_equal(a.mask, b.mask) for a, b in zip(decs, decs_b)))),
                 ("clouds identical to before's, end to end (points, residuals, distances, ray counts, proj)",
                  str(all(np.array_equal(getattr(cloud, f), getattr(cloud_b, f), equal_nan=True)
                          for f in ("points", "residual", "distances", "n_cameras", "proj"))))]
    w = max(len(a) for a, _ in rows)
    print("| quantity | value |\n|---|---|")
    for a, b in rows:
        print(f"| {a:<{w}} | {b} |")


if __name__ == "__main__":
    main()
