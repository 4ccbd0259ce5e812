"""Shared test helpers: a seeded planar calibration scene (kept small on purpose), a cache for renders.

``planar_scene`` is a factory fixture: ``planar_scene(seed, n_views=15, noise=0.2)`` projects the
corners of a 9×6, 30 mm checkerboard through a known ``opencv5`` camera in random, well-spread poses
(the whole board inside the image) and returns a :class:`Scene`.

``render_cache`` (session) memoises the expensive rendered-and-detected data sets on disk, see
:class:`RenderCache`; ``procam_captures`` / ``procam_calibration`` (session) decode and calibrate the real
procam-graycode set once for the files that use it; ``rig_recalibrations`` (session) the point-sigma rig and its
Monte Carlo re-calibrations.

With pytest-xdist installed the tests run in parallel, a file (or a group of files sharing a session fixture)
per worker at a time, heaviest first (:func:`pytest_cmdline_main`, :func:`pytest_collection_modifyitems`).
"""

from __future__ import annotations

import hashlib
import inspect
import os
import pickle
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from sightline.geometry import matrix_from_rotvec
from sightline.models import CameraModel
from sightline.targets import Checkerboard

IMAGE_SIZE = (1280, 960)
TRUE_CAMERA = CameraModel.create("opencv5", IMAGE_SIZE, fx=900.0, fy=905.0, cx=645.0, cy=478.0,
                                 k1=-0.25, k2=0.08, p1=1.0e-3, p2=-5.0e-4, k3=-0.01)


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """With pytest-xdist installed (the ``test`` extra), run the test files in parallel.

    Unless ``-n``/``--dist`` are given: one worker per CPU (``-n auto``), the tests that share a fixture broader
    than a function on one worker (``--dist loadgroup``, groups and order from
    :func:`pytest_collection_modifyitems`, so such a fixture is computed once). ``-s`` (show what the tests print,
    as docs/ quotes measurements) and ``--pdb`` keep the run in this process, as does ``-n0``. Without
    pytest-xdist the tests run in this process as before.
    """
    if not config.pluginmanager.hasplugin("xdist") or hasattr(config, "workerinput"):
        return
    if config.option.numprocesses is not None or getattr(config.option, "tx", None):
        return                                     # the user chose
    if config.getoption("capture") == "no" or config.getoption("usepdb"):
        return
    config.option.numprocesses = "auto"
    if config.option.dist == "no":
        config.option.dist = "loadgroup"           # groups: pytest_collection_modifyitems
        config.option._sightline_dist = True
        config.option.loadscopereorder = False     # keep the longest-first order given there


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """Tell each xdist worker that :func:`pytest_cmdline_main` chose ``--dist loadgroup`` (workers parse the
    command line alone, so they would not know)."""
    if node.config.option.dist == "loadgroup" and getattr(node.config.option, "_sightline_dist", False):
        node.workerinput["sightline_loadgroup"] = True


#: Seconds the heaviest tests took (``pytest --durations=0``, the 2 workers on an idle 2-core machine, 2026-12-17),
#: setup of their module's shared fixtures included. Only the order in which the workers get the tests depends on it (longest first, so
#: that both end together); a test missing here counts as short.
HEAVY_TESTS_S = {
    "test_procam.py::test_simulated_unit_against_truth": 23,
    "test_calibration_acceptance.py::test_standard_deviations_are_honest": 11,
    "test_procam_scan.py::test_real_pose_scans_as_a_plane": 10,
    "test_fisheye_calibration.py::test_calibration_from_rendered_wide_images_recovers_truth[fisheye]": 8,
    "test_scheimpflug.py::test_stepwise_and_joint_calibration_rendered": 8,
    "test_real_consistency.py::test_both_are_mirror_rotation_and_start_point_invariant": 7,
    "test_hygiene_corpus.py::test_ci_corpus_is_clean": 6,
    "test_point_sigma_projector.py::test_calibrate_projector_writes_the_covariance_and_scan_uses_it": 6,
    "test_point_sigma_laser.py::test_laser_point_sigma_with_calibration_matches_recalibrations": 6,
    "test_fringe_realism.py::test_tiny_error_budget_experiment": 6,
    "test_crossval.py::test_wrong_model_is_found_over_seeds": 5,
    "test_fisheye_calibration.py::test_calibration_from_rendered_wide_images_recovers_truth[ds]": 5,
    "test_point_sigma_projector.py::test_projector_covariance_matches_recalibrations": 5,
    "test_fisheye_calibration.py::test_fisheye_beside_cv2_fisheye_calibrate[hard]": 5,
    "test_fisheye_calibration.py::test_fisheye_beside_cv2_fisheye_calibrate[benign]": 4,
    "test_procam.py::test_pose_without_board_is_skipped_and_named": 4,
    "test_detect_jobs.py::test_both_ends_share_the_images_and_match_serial": 4,
    "test_detect_finders.py::test_a_bigger_spec_than_the_board_is_rejected_not_invented": 4,
    "test_circlegrid.py::test_ids_and_centres_against_truth_beat_opencv[acircles:4x11:10:8]": 3,
    "test_batch.py::test_scan_several_capture_sets": 3,
    "test_lines.py::test_image_pipeline_recovers_rotation_and_f": 3,
    "test_fringe.py::test_cli_scan_refine_calibrate": 3,
    "test_batch.py::test_detect_and_calibrate_on_dask_equal_serial": 3,
    "test_hygiene.py::test_verbs_on_malformed_files_keep_the_contract[synth-cam.json]": 3,
    "test_point_sigma_calibration.py::test_point_sigma_with_calibration_matches_recalibrations": 2,
    "test_point_sigma_rig.py::test_cli_scan_of_a_rig_file_with_covariance": 2,
    "test_report_html.py::test_page_in_a_real_browser": 2,
    "test_vanishing.py::test_intrinsics_from_rendered_images[6]": 2,
    "test_detect_real_bias.py::test_real_left_images_default_fit_is_window_invariant_and_near_cornersubpix": 2,
    "test_charuco.py::test_occluded_views_give_right_ids_and_beat_cornersubpix": 2,
    "test_point_sigma_columns.py::test_column_sigma_matches_recalibrations": 2,
    "test_echigo.py::test_reproduction_echigo_beats_tsai": 2,
    "test_vanishing.py::test_intrinsics_from_rendered_images[5]": 2,
    "test_detect_jobs.py::test_a_one_thread_process_forks_its_workers_and_matches_serial": 2,
    "test_stage.py::test_both_centering_procedures_end_below_0p1_mm": 2,
    "test_cli.py::test_calibrate_images_report_and_exports": 2,
    "test_detect_jobs.py::test_a_dead_worker_leaves_its_images_to_this_process": 2,
    "test_batch.py::test_run_items_serial_and_on_a_two_worker_cluster": 2,
    "test_scheimpflug.py::test_cli_calibrate_and_rig": 2,
    "test_detect_real_bias.py::test_renderer_reproduces_the_real_effect_and_the_default_fit_is_window_invariant": 2,
    "test_report_html.py::test_cli_report_writes_index_html": 2,
}

#: Shared (broader than function scope) fixtures too cheap to keep their users on one worker.
_CHEAP_SHARED = {"render_cache"}


def _shared_fixtures(item) -> list:
    """The broader-than-function-scope fixtures of this test suite (tests/) that ``item`` uses, as identities."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return []
    here = str(Path(__file__).resolve().parent)
    out = []
    for name in info.names_closure:
        defs = info.name2fixturedefs.get(name) or ()
        if not defs or name in _CHEAP_SHARED:
            continue
        fd = defs[-1]
        code = getattr(getattr(fd, "func", None), "__code__", None)
        if fd.scope != "function" and code is not None and str(Path(code.co_filename).resolve()).startswith(here):
            out.append((fd.baseid, name))
    return out


def pytest_collection_modifyitems(config, items):
    """On the xdist workers of the default run (``--dist loadgroup``): one ``xdist_group`` per test file (a
    module's imports, fixtures and per-process caches such as ray tables are paid on one worker), joined with every
    file sharing a session fixture of this suite with it; a test of :data:`HEAVY_TESTS_S` that uses no shared
    fixture is a group of its own, so that it can run beside the rest of its file. The groups are sent longest
    first (their :data:`HEAVY_TESTS_S` seconds, other tests 0.05 s), so that the workers finish together. Serial
    runs (and other ``--dist`` modes) keep pytest's order."""
    if not getattr(config, "workerinput", {}).get("sightline_loadgroup"):
        return
    config.option.loadgroup = True                    # a worker parses the command line only: send the groups
    parent = list(range(len(items)))                  # union-find over the items, linked by shared fixtures

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    def seconds(item):
        return HEAVY_TESTS_S.get(item.nodeid.split("/", 1)[-1], 0.05)

    owner = {}
    for i, item in enumerate(items):
        keys = _shared_fixtures(item)
        if keys or item.nodeid.split("/", 1)[-1] not in HEAVY_TESTS_S:
            keys.append(("file", item.nodeid.split("::")[0]))
        for key in keys:
            j = owner.setdefault(key, i)
            parent[root(i)] = root(j)
    groups = {}
    for i in range(len(items)):
        groups.setdefault(root(i), []).append(i)
    cost = {}
    for r, members in groups.items():
        cost[r] = sum(seconds(items[i]) for i in members)
        name = f"g{groups[r][0]}-{items[members[0]].nodeid.split('::')[0].rsplit('/', 1)[-1]}"
        for i in members:
            items[i].add_marker(pytest.mark.xdist_group(name))
    order = sorted(groups, key=lambda r: (-cost[r], groups[r][0]))
    items[:] = [items[i] for r in order for i in groups[r]]


@dataclass
class Scene:
    camera: CameraModel
    target: Checkerboard
    rvecs: np.ndarray        #: (V, 3) R_cam_target
    tvecs: np.ndarray        #: (V, 3) t_cam_target
    points: np.ndarray       #: (N, 3) target points of every observation
    view_index: np.ndarray   #: (N,)
    pixels: np.ndarray       #: (N, 2) noisy observations
    exact: np.ndarray        #: (N, 2) noise-free projections


def random_board_poses(camera, target, n_views, rng, tilt=0.6, in_plane=0.4, distance=(420.0, 700.0),
                       parallel=False):
    """Poses that keep the whole board in the image; ``parallel``: no tilt (fronto-parallel views)."""
    pts = target.points()
    centre = pts.mean(0)
    w, h = camera.image_size
    rvecs, tvecs = [], []
    while len(rvecs) < n_views:
        if parallel:
            rv = np.array([0.0, 0.0, rng.uniform(-in_plane, in_plane)])
        else:
            rv = np.r_[rng.uniform(-tilt, tilt, 2), rng.uniform(-in_plane, in_plane)]
        d = rng.uniform(*distance)
        c_cam = np.array([rng.uniform(-0.2, 0.2) * d, rng.uniform(-0.15, 0.15) * d, d])
        t = c_cam - matrix_from_rotvec(rv) @ centre
        uv = camera.project(pts, rv, t)
        if np.all(np.isfinite(uv)) and np.all((uv > 5) & (uv < np.array([w, h]) - 6)):
            rvecs.append(rv)
            tvecs.append(t)
    return np.array(rvecs), np.array(tvecs)


def make_scene(seed, n_views=15, noise=0.2, camera=TRUE_CAMERA, target=None, parallel=False):
    rng = np.random.default_rng(seed)
    target = target or Checkerboard(9, 6, 30.0)
    rvecs, tvecs = random_board_poses(camera, target, n_views, rng, parallel=parallel)
    P = target.points()
    view_index = np.repeat(np.arange(n_views), len(P))
    points = np.tile(P, (n_views, 1))
    exact = camera.project(points, rvecs[view_index], tvecs[view_index])
    pixels = exact + noise * rng.standard_normal(exact.shape)
    return Scene(camera, target, rvecs, tvecs, points, view_index, pixels, exact)


@pytest.fixture
def planar_scene():
    return make_scene


class RenderCache:
    """Results of deterministic (seeded) render-and-detect functions, kept as pickles in a folder.

    An entry's key is the SHA-256 of its name, its keyword arguments, the source of the function that
    computes it, every file of the ``sightline`` package in use, and the versions of Python, numpy, scipy
    and OpenCV: any change to the code that renders or detects (or to the test's own function) computes it
    afresh, so a hit returns exactly what the function would return now. Only pure functions of their
    arguments belong here; what a test asserts on (calibrations, statistics) is computed from the result on
    every run.

    The folder is pytest's cache (``.pytest_cache/d/sightline-renders``, kept between runs) when the
    cache provider is on, otherwise a fresh temporary folder (nothing kept: ``-p no:cacheprovider`` or
    ``SIGHTLINE_TEST_CACHE=0`` measure a cold run).

    Parameters
    ----------
    root : Path
        The folder holding the entries.
    """

    def __init__(self, root: Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.hits: list[str] = []

    @staticmethod
    def code_digest() -> str:
        """SHA-256 over the ``sightline`` package's files and the numeric libraries' versions.

        Returns
        -------
        str
            Hex digest.
        """
        import cv2
        import scipy

        import sightline

        h = hashlib.sha256(repr((sys.version, np.__version__, scipy.__version__, cv2.__version__)).encode())
        pkg = Path(sightline.__file__).resolve().parent
        for f in sorted(pkg.rglob("*.py")):
            h.update(f.relative_to(pkg).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
        return h.hexdigest()

    def __call__(self, name: str, compute, **kwargs):
        """``compute(**kwargs)``, from the cache when an entry with the same key exists.

        Parameters
        ----------
        name : str
            Entry name (a file-name stem); older entries of the same name are replaced.
        compute : callable
            A deterministic function of ``kwargs`` whose result pickles.
        **kwargs
            Its arguments (their ``repr`` is part of the key).

        Returns
        -------
        object
            ``compute(**kwargs)``.
        """
        h = hashlib.sha256()
        for part in (name, repr(sorted(kwargs.items())), inspect.getsource(compute), _CODE_DIGEST()):
            h.update(part.encode() + b"\0")
        path = self.root / f"{name}-{h.hexdigest()[:20]}.pkl"
        if path.is_file():
            try:
                with open(path, "rb") as f:
                    value = pickle.load(f)
                self.hits.append(name)
                return value
            except Exception:                       # a truncated or foreign file: compute afresh
                pass
        value = compute(**kwargs)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
        for old in self.root.glob(f"{name}-*.pkl"):
            if old != path:
                old.unlink(missing_ok=True)
        return value


_DIGEST: list[str] = []


def _CODE_DIGEST() -> str:
    if not _DIGEST:
        _DIGEST.append(RenderCache.code_digest())
    return _DIGEST[0]


@pytest.fixture(scope="session")
def render_cache(request, tmp_path_factory):
    """The session's :class:`RenderCache` (on disk between runs when pytest's cache provider is on)."""
    cache = getattr(request.config, "cache", None)
    if cache is not None and os.environ.get("SIGHTLINE_TEST_CACHE", "1") != "0":
        return RenderCache(Path(cache.mkdir("sightline-renders")))
    return RenderCache(tmp_path_factory.mktemp("sightline-renders"))


PROCAM_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "procam-graycode"
PROCAM_PROJECTOR = (1024, 768)


@pytest.fixture(scope="session")
def procam_captures():
    """The real procam-graycode set's five captures decoded, ``[(name, GrayCodeMaps)]`` (test_procam.py and
    test_procam_scan.py share them; skipped where the data folder is absent)."""
    from sightline.detect.graycode import decode_capture

    if not PROCAM_DATA.exists():
        pytest.skip("procam-graycode data not present")
    return [(f"capture_{i}", decode_capture(PROCAM_DATA / f"capture_{i}", "opencv-graycode", PROCAM_PROJECTOR))
            for i in range(5)]


@pytest.fixture(scope="session")
def procam_calibration(procam_captures):
    """``(calibrate_procam(procam_captures, 9×7 × 75 mm board, 1024×768), warnings it gave)``."""
    from sightline.calibrate.procam import calibrate_procam

    warned = []
    res = calibrate_procam(procam_captures, Checkerboard(9, 7, 75.0), PROCAM_PROJECTOR, warn=warned.append)
    return res, warned


@pytest.fixture(scope="session")
def rig_recalibrations():
    """test_point_sigma_rig's two-camera rig (``rig_scene(n_cameras=2, n_views=5)``), its calibration with the
    joint covariance from seed 100 and its 40 re-calibrations with fresh noise (seeds 1000 + k, no covariance):
    ``(scene, first, [cameras of each re-calibration])``, for the Monte Carlo checks of test_point_sigma_rig.py and
    test_point_sigma_projector.py."""
    from test_point_sigma_rig import calibrate_once, rig_scene

    scene = rig_scene(n_cameras=2, n_views=5)
    first = calibrate_once(scene, np.random.default_rng(100))
    again = [list(calibrate_once(scene, np.random.default_rng(1000 + k), covariance=False).cameras)
             for k in range(40)]
    return scene, first, again
