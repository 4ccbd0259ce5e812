"""The HTML calibration report (sightline.report.html), checked in a real headless browser.

The browser is Debian's ``chromium`` (``.ci/run`` installs it and sets ``SIGHTLINE_REQUIRE_BROWSER=1``,
which turns a missing browser into a failure). Without one, and without the variable, the browser
test is skipped with the reason. The page is loaded in an iframe of a small harness page (file
access allowed between local files), whose script counts the images that loaded and reads the
verdict; the harness's DOM is dumped after load, and the browser's log on stderr is searched for
console messages and uncaught errors of the report. A broken page (a script error, a missing
image) is run through the same harness to show that it would be caught.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from sightline.calibrate import calibrate_camera
from sightline.calibrate.crossval import cross_validate
from sightline.models import CameraModel
from sightline.report.html import report_html, write_html_report
from sightline.synth import random_views, synthetic_observations
from sightline.targets import Checkerboard

CAM = CameraModel.create("opencv5", (640, 480), fx=520.0, fy=522.0, cx=322.5, cy=236.0, k1=-0.28, k2=0.09,
                         p1=0.0012, p2=-0.0008, k3=0.0)
TARGET = Checkerboard(9, 6, 30.0)

HARNESS = """<!DOCTYPE html><html><body><pre id="out">pending</pre>
<iframe id="f" src="PAGE" width="1400" height="900"></iframe>
<script>
document.getElementById('f').addEventListener('load', function () {
  var d = this.contentDocument;
  var imgs = Array.prototype.slice.call(d.images);
  var v = d.querySelector('.verdict');
  var r = {images: imgs.length,
           loaded: imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length,
           verdict: v ? v.textContent : null,
           first_heading: d.querySelector('h1') ? d.querySelector('h1').textContent : null};
  document.getElementById('out').textContent = 'RESULT ' + JSON.stringify(r);
});
</script></body></html>
"""


def _browser():
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _load(browser, folder, page):
    """(result dict from the harness, the report's console/error lines) for folder/page."""
    harness = folder / f"harness_{page}"
    harness.write_text(HARNESS.replace("PAGE", page))
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--allow-file-access-from-files",
           "--enable-logging=stderr", "--v=0", "--virtual-time-budget=15000", f"--user-data-dir={folder / '.chrome'}",
           "--dump-dom", harness.as_uri()]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    m = re.search(r"RESULT (\{.*?\})\s*<", p.stdout)
    assert m, f"the harness did not report (rc {p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}"
    lines = [ln for ln in p.stderr.splitlines()
             if ("CONSOLE" in ln or "Uncaught" in ln or "Failed to load" in ln) and page in ln]
    return json.loads(m.group(1)), lines


@pytest.fixture(scope="module")
def calibrated():
    obs, _ = synthetic_observations(CAM, TARGET, random_views(CAM, TARGET, 12, 2), noise=0.2, seed=3)
    cal = calibrate_camera(obs, "opencv5", fix=("k3",))
    return cal, cross_validate(obs, "opencv5", fix=("k3",), full=cal)


def test_page_content(calibrated):
    cal, cv = calibrated
    page = report_html(cal, cv)
    assert page.index("Verdict") < page.index("parameter")          # the verdict comes first
    assert f">{cv.verdict}<" in page and cv.verdict == "consistent"
    assert page.count("data:image/png;base64,") == 7
    assert "src=\"http" not in page and "<script" not in page      # self-contained, no script
    for n in ("fx", "k1", "p2"):
        assert f"<td>{n}</td>" in page
    assert "Rejected images" in page



def test_page_says_whether_the_corners_are_point_symmetric(calibrated):
    cal, cv = calibrated
    base = {"corners": 200, "views": ["a", "b", "c", "d", "e"], "sem_px": [0.003, 0.003]}
    asym = report_html(cal, cv, junctions=base | {"middle_minus_arms_px": [-0.02, 0.18], "size_px": 0.18,
                                                  "asymmetric": True})
    head = asym[:asym.index("parameter")]                               # in the verdict section
    assert 'class="warning">warning: the board\'s corners are not point-symmetric' in head and "0.18 px" in head
    sym = report_html(cal, cv, junctions=base | {"middle_minus_arms_px": [0.0, 0.001], "size_px": 0.001,
                                                 "asymmetric": False})
    assert "corners are point-symmetric in these images" in sym and "not point-symmetric" not in sym
    unmeasured = base | {"middle_minus_arms_px": None, "size_px": None, "corners": 0, "asymmetric": False}
    assert "point-symmetric" not in report_html(cal, cv, junctions=unmeasured)
    assert "point-symmetric" not in report_html(cal, cv)

def test_page_in_a_real_browser(tmp_path, calibrated):
    browser = _browser()
    if browser is None:
        if os.environ.get("SIGHTLINE_REQUIRE_BROWSER"):
            pytest.fail("SIGHTLINE_REQUIRE_BROWSER is set but no chromium is installed")
        pytest.skip("no chromium / chrome on PATH (install Debian's chromium to run the browser test)")
    cal, cv = calibrated
    write_html_report(tmp_path, cal, cv)
    res, console = _load(browser, tmp_path, "index.html")
    assert res["images"] == 7 and res["loaded"] == 7, res
    assert res["verdict"] == "consistent" and res["first_heading"].startswith("Verdict"), res
    assert console == [], console
    # the harness sees a broken page: a script error and an image that does not load
    (tmp_path / "bad.html").write_text('<html><body><h1>Verdict: <span class="verdict">x</span></h1>'
                                       '<img src="missing.png"><script>undefined_function();</script></body></html>')
    res, console = _load(browser, tmp_path, "bad.html")
    assert res["images"] == 1 and res["loaded"] == 0
    assert any("undefined_function" in ln for ln in console), console


def test_cli_report_writes_index_html(tmp_path, capsys):
    from sightline.cli import main
    from sightline.io import write_observations

    obs, _ = synthetic_observations(CAM, TARGET, random_views(CAM, TARGET, 10, 4), noise=0.2, seed=5)
    p = write_observations(tmp_path / "obs.json", obs) or tmp_path / "obs.json"
    rep = tmp_path / "rep"
    assert main(["calibrate", str(p), "--fix", "k3", "-o", str(tmp_path / "c.json"), "--report", str(rep),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert str(rep / "index.html") in d["report"] and "cross_validation" not in d
    page = (rep / "index.html").read_text()
    assert "Verdict: <span" in page and page.count("data:image/png;base64,") == 7
    assert np.all([(rep / n).exists() for n in ("residual_scatter.png", "per_view_rms.png", "residual_vectors.png")])
