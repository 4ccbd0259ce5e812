"""Reading observation files: json vs orjson, the per-view reader vs the vectorised one, same run.

A seeded synthetic set (``_common.synthetic_observations``: 640 views of a 13 × 12 board,
99 840 points, opencv5 camera, 0.3 px noise) is written with :func:`write_observations` (the
ordinary file, indent 2, 9.2 MB). Timed, each the minimum and the median over ``--repeats`` runs
after one warm-up, all in this one process:

* ``json.loads`` and ``orjson.loads`` of the file's text, with the cycle collector on (as a plain
  call runs) and paused (as :func:`sightline.io._jsonfile.load_json` now runs them);
* validation: ``Observations.from_dict`` (vectorised: one numpy pass over all views) against the
  per-view path it replaced (one ``View`` per view, each checking its own ids and pixels);
* the whole reader, :func:`read_observations` (the file's bytes + orjson + validation: it hands orjson
  the bytes, without decoding them to text first), against the old one (text, ``json.loads`` with
  the collector on + the per-view path).

Peak memory: the peak resident set size (``VmHWM``) of a fresh process that imports
everything and then reads the file once, old reader and new, with the process's size before the
read beside it (tracemalloc would count orjson's reserved but untouched parse buffer, ~8× the text).

Usage::

    python benchmarks/bench_files.py [--views 640] [--board 13x12] [--repeats 9] [--json out.json]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import sys
import tempfile
import subprocess
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from sightline.io._jsonfile import read_text  # noqa: E402
from sightline.io.observations_file import read_observations, write_observations  # noqa: E402
from sightline.observations import Observations, View, _whole_numbers  # noqa: E402
from sightline.targets import Checkerboard, target_from_dict  # noqa: E402


def old_from_dict(d) -> Observations:
    """The per-view validation path (what ``Observations.from_dict`` did before the vectorised one)."""
    views = [View(v["name"], _whole_numbers(v["ids"], f"view {v['name']!r} ids"), np.asarray(v["pixels"], float))
             for v in d["views"]]
    return Observations(target_from_dict(d["target"]), d["image_size"], tuple(views),
                        tuple((r["name"], r["reason"]) for r in d.get("rejected", [])))


def old_reader(path) -> Observations:
    """The old reader: text, ``json.loads`` with the cycle collector on, the per-view path."""
    return old_from_dict(json.loads(read_text(path, "observations file")))


def _bytes(path) -> bytes:
    with open(path, "rb") as f:
        return f.read()


def _paused(f):
    def g():
        gc.disable()
        try:
            return f()
        finally:
            gc.enable()
    return g


def _time(f, repeats):
    """(min wall, median wall, min CPU) s of ``repeats`` calls after a warm-up (CPU: this process, all threads)."""
    f()
    ts, cs = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        f()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    return min(ts), statistics.median(ts), min(cs)


def _peak(which, path):
    """(maxrss before, maxrss after) in bytes of a fresh process reading ``path`` once with the ``which`` reader."""
    # VmHWM (the peak resident size of this process's memory), not ru_maxrss, which Linux carries
    # over from the parent across fork and exec
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import bench_files as b; "
            "hwm = lambda: int([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]); "
            f"r0 = hwm(); ({'b.old_reader' if which == 'old' else 'b.read_observations'})(sys.argv[2]); "
            "print(r0, hwm())")
    out = subprocess.run([sys.executable, "-c", code, os.path.dirname(os.path.abspath(__file__)), path],
                         capture_output=True, text=True, check=True).stdout.split()
    return int(out[0]) * 1024, int(out[1]) * 1024


def run(views, board, repeats, seed=2024):
    import orjson
    from _common import synthetic_observations

    obs, *_ = synthetic_observations(seed, views, 0.3, target=Checkerboard(board[0], board[1], 20.0))
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "obs.json")
        write_observations(path, obs)
        size = os.path.getsize(path)
        text = read_text(path, "observations file")
        doc = orjson.loads(text)
        a, b = old_reader(path), read_observations(path)
        same = all(x.name == y.name and np.array_equal(x.ids, y.ids) and np.array_equal(x.pixels, y.pixels)
                   for x, y in zip(a.views, b.views)) and len(a.views) == len(b.views)
        cases = {
            "json.loads (collector on)": lambda: json.loads(text),
            "json.loads (collector paused)": _paused(lambda: json.loads(text)),
            "orjson.loads (collector on)": lambda: orjson.loads(text),
            "orjson.loads (collector paused)": _paused(lambda: orjson.loads(text)),
            "read bytes + orjson.loads (collector paused)": _paused(lambda: orjson.loads(_bytes(path))),
            "validation, per view (old)": lambda: old_from_dict(doc),
            "validation, vectorised (new)": lambda: Observations.from_dict(doc),
            "read_observations, old": lambda: old_reader(path),
            "read_observations, new": lambda: read_observations(path),
        }
        rows = {k: _time(f, repeats) for k, f in cases.items()}
        peaks = {"read_observations, old": _peak("old", path), "read_observations, new": _peak("new", path)}
    return {"points": int(sum(len(v) for v in obs.views)), "views": views, "bytes": size, "identical": same,
            "rows": rows, "peaks": peaks}


def table(res) -> str:
    r = res["rows"]
    out = ["| step | min s | median s | min CPU s | ratio to its peer (min) | peak RSS MB (before the read) |",
           "|---|---:|---:|---:|---:|---:|"]
    peers = {"json.loads (collector paused)": "json.loads (collector on)",
             "orjson.loads (collector on)": "json.loads (collector on)",
             "orjson.loads (collector paused)": "json.loads (collector on)",
             "read bytes + orjson.loads (collector paused)": "json.loads (collector on)",
             "validation, vectorised (new)": "validation, per view (old)",
             "read_observations, new": "read_observations, old"}
    for k, (mn, md, cpu) in r.items():
        ratio = f"{mn / r[peers[k]][0]:.2f}× {peers[k]}" if k in peers else ""
        peak = f"{res['peaks'][k][1] / 1e6:.0f} ({res['peaks'][k][0] / 1e6:.0f})" if k in res["peaks"] else ""
        out.append(f"| {k} | {mn:.4f} | {md:.4f} | {cpu:.4f} | {ratio} | {peak} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--views", type=int, default=640)
    ap.add_argument("--board", default="13x12", help="inner corners, e.g. 13x12 (156 a view) or 9x6")
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--json", metavar="OUT")
    a = ap.parse_args(argv)
    board = tuple(int(x) for x in a.board.lower().split("x"))
    import orjson
    from _common import machine

    info = machine()

    print(f"# observation-file benchmark: {a.views} views x {board[0] * board[1]} points, repeats {a.repeats}")
    print(f"# {info['cpu']}, nproc {info['nproc']}, python {info['python']}, numpy {info['numpy']}, "
          f"orjson {orjson.__version__}, load avg {os.getloadavg()[0]:.2f}")
    res = run(a.views, board, a.repeats)
    print(f"# {res['points']} points, file {res['bytes'] / 1e6:.1f} MB, old and new readers give identical "
          f"views: {res['identical']}")
    print()
    print(table(res))
    print(f"\nload avg after: {os.getloadavg()[0]:.2f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"benchmark": "files", "args": vars(a), "machine": info, **res}, f, indent=1, default=float)
    return res


if __name__ == "__main__":
    main()
