"""Start-up: whole-process time of ``sightline --help`` / ``--version`` and what heavy imports cost.

Also two light verbs as whole processes, ``detect`` (two rendered 640×480 chessboard views) and
``export --format opencv-yaml``, whose work is small beside what they import.

Each figure is the median of ``--runs`` fresh interpreters (default 5), run round-robin so that the
load of a shared machine falls on every row alike; ``python -c pass`` is the floor every process
pays. Beside the wall time each row gives the process's CPU time (user + system, from
``getrusage``), which the load of a shared machine disturbs far less. With ``--before COMMIT``
the same commands also run on that commit's ``src/`` (exported with ``git archive`` to a
temporary folder) in the same rounds. Import costs: wall and CPU time around one import in a
fresh process, numpy already loaded where the row says so. No timed unit tests: this is a script.

Peak memory: each whole-process row is run once more, untimed, under ``/usr/bin/time -f %M``
(``_peak.child_peak_mb``: the child's own peak resident size; ``ru_maxrss`` of a child of this
process would carry this process's peak); each import row gives the fresh process's ``VmHWM``
after the import (median of the runs).

    python benchmarks/bench_startup.py
    python benchmarks/bench_startup.py --before 4077699 --runs 7
"""

from __future__ import annotations

import os
import resource
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _peak import child_peak_mb  # noqa: E402 (benchmarks/_peak.py, beside this script)

ROOT = Path(__file__).resolve().parents[1]

IMPORTS = [
    ("numpy", "", "import numpy"),
    ("scipy.spatial.transform.Rotation (numpy loaded)", "import numpy", "from scipy.spatial.transform import Rotation"),
    ("scipy.optimize (numpy loaded)", "import numpy", "import scipy.optimize"),
    ("scipy.optimize after Rotation", "import numpy; from scipy.spatial.transform import Rotation",
     "import scipy.optimize"),
    ("scipy.sparse (numpy loaded)", "import numpy", "import scipy.sparse"),
    ("cv2 (numpy loaded)", "import numpy", "import cv2"),
    ("click", "", "import click"),
    ("sightline.cli", "", "import sightline.cli"),
    ("sightline.geometry (numpy loaded)", "import numpy", "import sightline.geometry"),
    ("sightline.calibrate (numpy loaded)", "import numpy", "import sightline.calibrate"),
]


def _export(commit: str) -> Path:
    """``src/`` of a commit in a temporary folder (nothing else of the checkout is touched)."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "src"], capture_output=True, check=True).stdout
    dest = Path(tempfile.mkdtemp(prefix=f"sightline-{commit}-"))
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(dest, filter="data")
    return dest / "src"


def _run(argv: list[str], src: Path) -> tuple[float, float]:
    """(wall, CPU = user + system) seconds of one process."""
    env = dict(os.environ, PYTHONPATH=str(src))
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *argv], env=env, capture_output=True, check=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def _import_cost(setup: str, stmt: str, src: Path) -> tuple[float, float, float]:
    """(wall, CPU) seconds of one import statement in a fresh process, after ``setup``, and the
    process's peak resident size (MB, ``VmHWM``) after it (read after the timing)."""
    code = (f"{setup}\nimport time\nt0, c0 = time.perf_counter(), time.process_time()\n{stmt}\n"
            "w, c = time.perf_counter() - t0, time.process_time() - c0\n"
            "hwm = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM'))\n"
            "print(w, c, hwm * 1024 / 1e6)")
    env = dict(os.environ, PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    wall, cpu, peak = out.strip().splitlines()[-1].split()
    return float(wall), float(cpu), float(peak)


def _heavy(src: Path, argv: list[str]) -> str:
    code = (f"import sys\nfrom sightline.cli import main\nmain({argv!r})\n"
            "print(','.join(m for m in ('numpy', 'scipy', 'cv2', 'matplotlib') if m in sys.modules) or '-')")
    env = dict(os.environ, PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    return out.strip().splitlines()[-1]


def main() -> None:
    temps: list[Path] = []
    try:
        _main(temps)
    finally:
        for t in temps:
            shutil.rmtree(t, ignore_errors=True)


def _main(temps: list[Path]) -> None:
    runs = int(sys.argv[sys.argv.index("--runs") + 1]) if "--runs" in sys.argv else 5
    trees = {"this tree": ROOT / "src"}
    if "--before" in sys.argv:
        commit = sys.argv[sys.argv.index("--before") + 1]
        trees[f"before ({commit})"] = _export(commit)
        temps.append(trees[f"before ({commit})"].parent)
    work = Path(tempfile.mkdtemp(prefix="sightline-startup-"))
    temps.append(work)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    cli = [sys.executable, "-m", "sightline.cli"]
    subprocess.run(cli + ["synth", "checkerboard", "--out", str(work / "img"), "--views", "2", "--supersample", "1"],
                   env=env, capture_output=True, check=True)
    sys.path.insert(0, str(ROOT / "src"))
    from sightline.io import write_camera                    # the truth camera: a file to export
    from sightline.synth import default_camera

    write_camera(work / "cam.json", default_camera())
    verbs = {"--help": ["--help"], "--version": ["--version"],
             "detect": ["detect", str(work / "img" / "view_000.png"), str(work / "img" / "view_001.png"),
                        "--target", "checkerboard:9x6:30", "-o", str(work / "obs.json")],
             "export": ["export", str(work / "cam.json"), "--format", "opencv-yaml", "-o", str(work / "cam.yaml")]}
    rows = {("python -c pass", "-"): (["-c", "pass"], ROOT / "src")}
    for label, src in trees.items():
        for name, argv in verbs.items():
            rows[(f"sightline {name}", label)] = (["-m", "sightline.cli", *argv], src)
    times: dict = {k: [] for k in rows}
    for _ in range(runs):                                    # round-robin: the machine's load hits every row
        for k, (argv, src) in rows.items():
            times[k].append(_run(argv, src))
    print(f"whole process, median of {runs} (min-max), s; load average {os.getloadavg()[0]:.2f}")
    print(f"{'command':<22} {'tree':<20} {'wall':>7} {'range':>13} {'CPU':>7} {'range':>13} {'peak MB':>8}"
          "  heavy modules loaded")
    for (cmd, label), xs in times.items():
        argv, src = rows[(cmd, label)]
        heavy = _heavy(src, argv[2:]) if cmd.startswith("sightline") else ""
        peak = child_peak_mb([sys.executable, *argv], env=dict(os.environ, PYTHONPATH=str(src)))
        w, c = [x[0] for x in xs], [x[1] for x in xs]
        print(f"{cmd:<22} {label:<20} {statistics.median(w):7.3f} {min(w):6.3f}-{max(w):.3f} "
              f"{statistics.median(c):7.3f} {min(c):6.3f}-{max(c):.3f} "
              f"{'-' if peak is None else f'{peak:.1f}':>8}  {heavy}")
    print(f"\nimport cost in a fresh process, median of {runs}, s; peak: the process's VmHWM after the import, MB")
    print(f"{'import':<50} {'wall':>7} {'CPU':>7} {'peak MB':>8}")
    for label, setup, stmt in IMPORTS:
        xs = [_import_cost(setup, stmt, ROOT / "src") for _ in range(runs)]
        print(f"{label:<50} {statistics.median(x[0] for x in xs):7.3f} {statistics.median(x[1] for x in xs):7.3f} "
              f"{statistics.median(x[2] for x in xs):8.1f}")


if __name__ == "__main__":
    main()
