"""Start-up: whole-process time of ``sightline --help`` / ``--version`` and what heavy imports cost.

Each figure is the median of ``--runs`` fresh interpreters (default 5), run round-robin so that the
load of a shared machine falls on every row alike. ``python -c pass`` is the floor every process
pays. With ``--before COMMIT`` the same two commands are timed on that commit's ``src/`` (exported
with ``git archive`` to a temporary folder) in the same rounds. Import costs are measured in a
fresh process each: ``time.perf_counter()`` around the one import, numpy already loaded where the
row says so (``scipy.*`` rows need it anyway). No timed unit tests: this is a script.

    python benchmarks/bench_startup.py
    python benchmarks/bench_startup.py --before 4077699 --runs 7
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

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


def _run(argv: list[str], src: Path) -> float:
    env = dict(os.environ, PYTHONPATH=str(src))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *argv], env=env, capture_output=True, check=True)
    return time.perf_counter() - t0


def _import_cost(setup: str, stmt: str, src: Path) -> float:
    code = f"{setup}\nimport time\nt0 = time.perf_counter()\n{stmt}\nprint(time.perf_counter() - t0)"
    env = dict(os.environ, PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    return float(out.strip().splitlines()[-1])


def _heavy(src: Path, flag: str) -> str:
    code = (f"import sys\nfrom sightline.cli import main\nmain([{flag!r}])\n"
            "print(','.join(m for m in ('numpy', 'scipy', 'cv2', 'matplotlib') if m in sys.modules) or '-')")
    env = dict(os.environ, PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    return out.strip().splitlines()[-1]


def main() -> None:
    runs = int(sys.argv[sys.argv.index("--runs") + 1]) if "--runs" in sys.argv else 5
    trees = {"this tree": ROOT / "src"}
    if "--before" in sys.argv:
        commit = sys.argv[sys.argv.index("--before") + 1]
        trees[f"before ({commit})"] = _export(commit)
    rows = {("python -c pass", "-"): (["-c", "pass"], ROOT / "src")}
    for label, src in trees.items():
        for flag in ("--help", "--version"):
            rows[(f"sightline {flag}", label)] = (["-m", "sightline.cli", flag], src)
    times: dict = {k: [] for k in rows}
    for _ in range(runs):                                    # round-robin: the machine's load hits every row
        for k, (argv, src) in rows.items():
            times[k].append(_run(argv, src))
    print(f"whole process, median of {runs} (min-max), s; load average {os.getloadavg()[0]:.2f}")
    print(f"{'command':<22} {'tree':<20} {'median':>8} {'range':>15}  heavy modules loaded")
    for (cmd, label), xs in times.items():
        heavy = _heavy(rows[(cmd, label)][1], cmd.split()[-1]) if cmd.startswith("sightline") else ""
        print(f"{cmd:<22} {label:<20} {statistics.median(xs):8.3f} {min(xs):7.3f}-{max(xs):.3f}  {heavy}")
    print(f"\nimport cost in a fresh process, median of {runs}, s")
    for label, setup, stmt in IMPORTS:
        xs = [_import_cost(setup, stmt, ROOT / "src") for _ in range(runs)]
        print(f"{label:<50} {statistics.median(xs):8.3f}")


if __name__ == "__main__":
    main()
