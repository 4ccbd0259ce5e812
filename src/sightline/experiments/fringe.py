"""Paper 003 §4–7 on the simulated four-camera Scheimpflug unit: measurement residual before/after the
extrinsic optimisation, the 1 mm dot grid (spacing, flatness), a sphere, the projector calibration.

Pipeline (every number from rendered images through the full pipeline, nothing tuned to the paper):

1. the unit: :func:`sightline.synth.fringe_rig.four_camera_rig` (issue 6: four Scheimpflug cameras,
   1024 × 768, 200 mm working distance, 30° views) plus a 1280 × 800 projector above the target
   center (:func:`sightline.synth.fringe.unit_from_rig`);
2. the common world frame (§3.4) *as a user would get it*: the 5 × 5 dot target imaged once by all
   cameras, dots detected (:func:`sightline.detect.dots.detect_dots`), each camera's extrinsics by
   :func:`sightline.calibrate.rig.calibrate_rig` with the true intrinsics (the intrinsic calibration
   itself is issue 6's study, reported under ``calibration``);
3. fringe scans (Gray + N-step, both directions) of a step block and of a sphere, decoded
   (:mod:`sightline.detect.fringe`), related pixel regions, closed-form ray bundles
   (:mod:`sightline.measure.triangulate`);
4. §5: refine-rig on the step-block scan; residuals before/after on that scan and on the held-out
   sphere scan;
5. §7: the 1 mm dot grid (21 × 21, 0.5 mm dots) imaged by all cameras under uniform light, dot
   centers detected, labelled by the nearest projection through the rig, triangulated; neighbour
   distances vs 1 mm and distances to the fitted plane;
6. the sphere: points 1 mm or more above the table, algebraic sphere fit with 3σ rejection;
7. §6: the projector from the refined rig's step + sphere points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PAPER = {"residual_um": {"before": 20.0, "after": 15.0, "before_std": 12.0, "after_std": 9.0},
         "dot_spacing_um": {"mean": 3.1, "std": 1.5}, "flatness_um": {"mean": 1.6, "std": 1.2}}

SETTINGS = {
    "fringe_noise_grey": 1.0, "fringe_blur_px": 0.8, "ambient": 0.08, "gain": 0.8, "image_dtype": "uint8",
    "phase_steps": 4, "period_px": 16.0, "projector": "1280x800 opencv5 (k1 0.03, k2 -0.01, p1 1e-4, p2 2e-4), ideal "
    "continuous patterns, straight above the target center at the cameras' mean distance",
    "dot_image_noise_grey": 1.0, "dot_image_blur_px": 0.8, "dot_supersample": 3,
    "world_view": "5x5 dots pitch 5 mm, one simultaneous image, noise 1 grey level, blur 0.8 px; the dot "
                  "coordinates are known only to ±20 µm (uniform, x and y, seeded): the target uncertainty §5 "
                  "compensates. residual_um.exact_target repeats the residuals with an exact target",
    "target_error_um": 20.0,
    "step_block": "16 x 16 x 5 mm block on the table at the target center",
    "sphere": "radius 8 mm standing on the table at the target center",
    "dot_grid": "21 x 21 dots, pitch 1 mm, diameter 0.5 mm, exact (the paper's target: ±3 µm)",
    "refine_rig": "5000 random correspondences of the step scan, gauge: cam1 fixed + baseline component of the "
                  "farthest camera",
    "residual": "per point: mean distance to its camera rays; reported: mean and std over points with residual "
                "< 100 µm (outliers at depth edges are counted in n_outliers)",
    "correspondence_cell_px": 1.0,
}


@dataclass
class FringeResult:
    data: dict

    def to_dict(self) -> dict:
        return self.data


class _UncertainTarget:
    """The world-view target as the user knows it: nominal dot coordinates off by ±``err`` mm (uniform, x and y)."""

    def __init__(self, target, err, seed):
        self._t = target
        self._d = np.random.default_rng(seed).uniform(-err, err, (target.n_features, 2))

    def points(self, ids=None):
        ids = self._t.ids if ids is None else np.asarray(ids, int)
        p = self._t.points(ids)
        p[:, :2] += self._d[ids]
        return p

    def __getattr__(self, name):
        return getattr(self._t, name)


def _world_rig(rig, seed, target_error_mm=0.0, models=None, images=None):
    """§3.4: extrinsics from one simultaneous image of the 5×5 target (detected dots, true intrinsics).

    ``target_error_mm``: the target's dot coordinates are known only to ± this (the uncertainty §5 is
    meant to compensate); 0: exact. ``models``: calibrate the world frame with these intrinsics
    instead of the true ones; ``images``: the world images of the true rig, if already rendered
    (:mod:`sightline.experiments.fringe_realistic` passes both)."""
    from sightline.calibrate.rig import calibrate_rig
    from sightline.detect.dots import detect_dots, turn_ids
    from sightline.observations import View
    from sightline.synth import true_pixels
    from sightline.synth.fringe_rig import world_images

    imgs = world_images(rig, noise=1.0, blur=0.8, supersample=3, seed=seed) if images is None else images
    views = []
    for cam, img in zip(rig.cameras, imgs):
        det = detect_dots(img, rig.target)
        _, tp = true_pixels(cam.model, cam.cam_from_world, rig.target)
        # the quarter turn of the symmetric grid that matches the rig drawing (known layout)
        best = min(range(4), key=lambda k: np.abs(det.pixels[np.argsort(turn_ids(rig.target, det.ids, k))] - tp).max())
        views.append(View(cam.name, turn_ids(rig.target, det.ids, best), det.pixels))
    tgt = _UncertainTarget(rig.target, target_error_mm, seed + 1000) if target_error_mm else rig.target
    models = [c.model for c in rig.cameras] if models is None else models
    return list(calibrate_rig(models, views, tgt, [c.name for c in rig.cameras]).cameras)


def _scan(unit, scene, patterns, seed):
    """Render, decode and relate one fringe scan: its :class:`~sightline.measure.correspondences.Correspondences`.

    Camera by camera — one camera's frames and truth exist at a time and are dropped once decoded — on
    one noise stream, so the frames are those of a single render of all cameras."""
    from sightline.detect.fringe import decode
    from sightline.measure.correspondences import correspondences
    from sightline.synth.fringe import render_fringe

    rng = np.random.default_rng(seed)
    decs = []
    for ci in range(len(unit.cameras)):
        r = render_fringe(unit, scene, patterns, noise=SETTINGS["fringe_noise_grey"], blur=SETTINGS["fringe_blur_px"],
                          ambient=SETTINGS["ambient"], gain=SETTINGS["gain"], seed=rng, cameras=[ci])
        decs.append(decode(r.images[0], patterns))
        del r
    return correspondences(decs, (patterns.width, patterns.height))


def _trim() -> None:
    """Give freed memory back to the system between the steps: the allocator keeps the pages of freed
    arrays (anything below its mmap threshold, which grows to 32 MiB as large arrays are freed) resident
    otherwise — a few hundred MB after a scan. glibc's ``malloc_trim``; a no-op where it is missing."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _residual_stats(cameras, corr, limit=0.1):
    from sightline.measure.triangulate import triangulate

    c = triangulate(corr, cameras)
    ok = c.residual < limit
    return {"mean": 1000 * float(c.residual[ok].mean()), "std": 1000 * float(c.residual[ok].std()),
            "n": int(ok.sum()), "n_outliers": int((~ok).sum())}, c


def _fit_sphere(P):
    A = np.c_[2 * P, np.ones(len(P))]
    b = (P ** 2).sum(1)
    keep = np.ones(len(P), bool)
    for _ in range(5):
        sol, *_ = np.linalg.lstsq(A[keep], b[keep], rcond=None)
        c = sol[:3]
        r = np.sqrt(sol[3] + c @ c)
        d = np.linalg.norm(P - c, axis=1) - r
        s = d[keep].std()
        new = np.abs(d) < 3 * s
        if new.sum() == keep.sum():
            break
        keep = new
    return c, r, d[keep]


_DOT_GRID = (21, 21, 1.0, 0.5)      # cols, rows, pitch, diameter (mm)


def _dot_detections(unit, seed):
    """§7's images of the 1 mm dot grid, one per camera of the unit, and their detected dots."""
    from sightline.detect.dots import detect_dots
    from sightline.synth.render import render_target
    from sightline.targets import DotGrid

    target = DotGrid(*_DOT_GRID)
    rng = np.random.default_rng(seed)
    dets = []
    for cam_true in unit.cameras:
        img = render_target(cam_true.model, cam_true.cam_from_world, target, supersample=SETTINGS["dot_supersample"],
                            blur=SETTINGS["dot_image_blur_px"], noise=SETTINGS["dot_image_noise_grey"], seed=rng)
        dets.append(detect_dots(img, target))
    return dets


def _dot_grid(unit, cameras, seed, detections=None):
    """§7: 1 mm dot grid seen by all cameras; neighbour spacing and flatness of the triangulated centers.

    ``detections``: the dots of :func:`_dot_detections` for ``seed``, if already found (the images
    depend on the true unit only, not on ``cameras``)."""
    from sightline.geometry.rays import closest_points_to_rays
    from sightline.measure.triangulate import world_rays
    from sightline.targets import DotGrid

    target = DotGrid(*_DOT_GRID)
    dets = _dot_detections(unit, seed) if detections is None else detections
    K = len(cameras)
    pix = np.full((target.n_features, K, 2), np.nan)
    for k, (det, cam) in enumerate(zip(dets, cameras)):
        # label: nearest projection of the nominal grid through the (calibrated) rig, grid on the table at z = 0
        pred = cam.project(target.points())
        d = np.linalg.norm(pred[:, None, :] - det.pixels[None], axis=-1)
        j = d.argmin(1)
        ok = d[np.arange(len(j)), j] < 4.0
        pix[ok, k] = det.pixels[j[ok]]
    C, D = world_rays(cameras, pix, table=False)
    X, dist, n = closest_points_to_rays(C, D)
    ids = np.arange(target.n_features)
    r, c = np.divmod(ids, target.cols)
    devs = []
    for a, b in ((ids[c < target.cols - 1], ids[c < target.cols - 1] + 1),
                 (ids[r < target.rows - 1], ids[r < target.rows - 1] + target.cols)):
        dd = np.linalg.norm(X[a] - X[b], axis=1) - target.pitch
        devs.append(dd[np.isfinite(dd)])
    dev = np.concatenate(devs) * 1000
    good = np.isfinite(X).all(1)
    Q = X[good]
    cen = Q.mean(0)
    nrm = np.linalg.svd(Q - cen)[2][2]
    flat = np.abs((Q - cen) @ nrm) * 1000
    return {"dot_spacing_um": {"mean": float(np.mean(np.abs(dev))), "std": float(np.std(dev)),
                               "bias": float(np.mean(dev)), "max": float(np.max(np.abs(dev))), "n": int(len(dev))},
            "flatness_um": {"mean": float(np.mean(flat)), "std": float(np.std(flat)), "max": float(flat.max()),
                            "n": int(len(flat))},
            "dot_residual_um": float(np.nanmean(dist) * 1000), "dots_seen_by_all": int((n == K).sum())}


def reproduce(trials: int = 1, seed: int = 0, progress=None, calibration: bool = True) -> FringeResult:
    """``sightline reproduce fringe``.

    ``trials`` is ignored (documented in docs/fringe.md): the experiment is one full simulated session
    at the stated noise levels, and its spreads are over points / dots, not over repeated trials.
    ``calibration``: run issue 6's ``calibration_study`` and report it under ``calibration``; if it
    raises, ``calibration`` is ``{"error": "..."}`` and the fringe results are still returned.
    """
    from sightline.calibrate.projector import calibrate_projector
    from sightline.calibrate.rig_refine import refine_rig
    from sightline.targets.fringe_patterns import PatternSet
    from sightline.measure.triangulate import triangulate
    from sightline.models.raytable import clear_cache, clear_grids
    from sightline.synth import fringe as sf
    from sightline.synth.fringe_rig import four_camera_rig, world_images

    steps = 7 if calibration else 6
    plan = ["world frame", "step scan", "sphere scan", "refine-rig", "dot grid", "projector", "calibration study"]

    def tick(i, label):                             # ``label`` finished: announce the next step
        if progress:
            progress(i, steps, plan[i] if i < steps else "done")

    tick(0, "")
    rig = four_camera_rig()
    unit = sf.unit_from_rig(rig)
    ps = PatternSet(unit.projector.model.image_size[0], unit.projector.model.image_size[1],
                    SETTINGS["phase_steps"], SETTINGS["period_px"])
    look = np.asarray(rig.look_at, float)
    # one render of the simultaneous view serves both world frames (the same seed: the same images)
    world = world_images(rig, noise=1.0, blur=0.8, supersample=3, seed=seed + 1)
    cams0 = _world_rig(rig, seed + 1, SETTINGS["target_error_um"] / 1000, images=world)
    cams_exact = _world_rig(rig, seed + 1, 0.0, images=world)
    del world
    clear_grids()                                   # memory: the renders' ray grids are not needed again
    _trim()
    tick(1, "world frame")
    step_scene = sf.step_scene(5.0, center_xy=look[:2])
    sphere = sf.sphere_scene(8.0, center_xy=look[:2])
    corr_step = _scan(unit, step_scene, ps, seed + 2)
    _trim()
    tick(2, "step scan")
    corr_sph = _scan(unit, sphere, ps, seed + 3)
    clear_grids()                                   # the fringe renders' pixel rays
    _trim()
    tick(3, "sphere scan")
    before_step = _residual_stats(cams0, corr_step)[0]
    before_sph = _residual_stats(cams0, corr_sph)[0]
    rr = refine_rig(cams0, corr_step.pixels, max_points=5000, seed=seed, max_residual=0.1)
    cams1 = rr.cameras
    after_step, cs = _residual_stats(cams1, corr_step)      # cs: the refined rig's step cloud (projector below)
    after_sph, cloud_sph = _residual_stats(cams1, corr_sph)
    true_step = _residual_stats(unit.cameras, corr_step)[0]
    exact_before = _residual_stats(cams_exact, corr_step)[0]
    rr_exact = refine_rig(cams_exact, corr_step.pixels, max_points=5000, seed=seed, max_residual=0.1)
    exact_after = _residual_stats(rr_exact.cameras, corr_step)[0]
    _trim()
    tick(4, "refine-rig")
    # extrinsic errors before / after
    ext = []
    for k, (t, a, b) in enumerate(zip(unit.cameras, cams0, cams1)):
        Ct = t.center
        ext.append({"camera": unit.names[k],
                    "center_error_um_before": 1000 * float(np.linalg.norm(a.center - Ct)),
                    "center_error_um_after": 1000 * float(np.linalg.norm(b.center - Ct))})
    dot_dets = _dot_detections(unit, seed + 4)     # the same images label and triangulate with both rigs
    dots = _dot_grid(unit, cams1, seed + 4, dot_dets)
    dots_before = _dot_grid(unit, cams0, seed + 4, dot_dets)
    del dot_dets
    clear_grids()
    tick(5, "dot grid")
    # sphere fit: points at least 1 mm above the table
    P = cloud_sph.points[(cloud_sph.points[:, 2] < -1.0) & (cloud_sph.residual < 0.1)]
    c, r, d = _fit_sphere(P)
    truth_c = np.asarray(sphere.truth["center"])
    sph = {"radius_error_um": 1000 * float(r - sphere.truth["radius"]),
           "center_error_um": 1000 * float(np.linalg.norm(c - truth_c)),
           "center_error_xyz_um": list(map(float, 1000 * (c - truth_c))),
           "fit_rms_um": 1000 * float(np.sqrt(np.mean(d ** 2))), "points": int(len(d))}
    # projector from the refined rig's step + sphere points
    keep_s = cs.residual < 0.05
    keep_p = cloud_sph.residual < 0.05
    pc = calibrate_projector(np.r_[cs.points[keep_s], cloud_sph.points[keep_p]],
                             np.r_[cs.proj[keep_s], cloud_sph.proj[keep_p]], (ps.width, ps.height))
    with_proj = triangulate(corr_sph, cams1, projector=pc.projector)
    tick(6, "projector")
    data = {
        "residual_um": {"before": before_step["mean"], "after": after_step["mean"], "before_std": before_step["std"],
                        "after_std": after_step["std"], "true_extrinsics": true_step["mean"],
                        "held_out_sphere": {"before": before_sph["mean"], "after": after_sph["mean"]},
                        "exact_target": {"before": exact_before["mean"], "after": exact_after["mean"]},
                        "n_points": before_step["n"], "n_outliers": before_step["n_outliers"]},
        "dot_spacing_um": dots["dot_spacing_um"], "flatness_um": dots["flatness_um"],
        "dot_grid_before_refine": {"dot_spacing_um": dots_before["dot_spacing_um"],
                                   "flatness_um": dots_before["flatness_um"]},
        "sphere": sph,
        "projector_rms_px": pc.rms,
        "projector": {"rms_steps_px": pc.rms_steps, "n_points": pc.n_points, "model": pc.model.as_dict(),
                      "truth": unit.projector.model.as_dict(),
                      "sphere_residual_with_projector_um": 1000 * with_proj.mean_residual},
        "refine_rig": rr.to_dict(), "extrinsic_errors": ext,
        "paper": PAPER,
        "setup": {"choices": SETTINGS, "seed": seed, "correspondences_step": len(corr_step),
                  "correspondences_sphere": len(corr_sph)},
    }
    if calibration:
        # memory: the study forks render workers, which would inherit (and count) everything held here
        del corr_step, corr_sph, cs, cloud_sph, with_proj, pc, keep_s, keep_p, P, d
        clear_cache()
        _trim()
        try:
            from sightline.experiments.scheimpflug import calibration_study
        except ImportError:
            data["calibration"] = None
        else:
            import time as _time

            t0 = _time.perf_counter()
            try:
                data["calibration"] = calibration_study(seed=seed).to_dict()
            except Exception as exc:  # issue 6's study: report its failure here instead of losing the fringe result
                data["calibration"] = {"error": f"issue 6 calibration_study failed after "
                                                f"{_time.perf_counter() - t0:.0f} s: {type(exc).__name__}: {exc}"}
        tick(7, "calibration study")
    return FringeResult(data)


def format_table(result) -> str:
    d = result.to_dict()
    p = PAPER
    rows = [
        ("mean point-to-ray residual before refine-rig (µm)", f"{d['residual_um']['before']:.2f} ± "
         f"{d['residual_um']['before_std']:.2f}", f"{p['residual_um']['before']} ± {p['residual_um']['before_std']}"),
        ("mean point-to-ray residual after refine-rig (µm)", f"{d['residual_um']['after']:.2f} ± "
         f"{d['residual_um']['after_std']:.2f}", f"{p['residual_um']['after']} ± {p['residual_um']['after_std']}"),
        ("  … with the true extrinsics (µm)", f"{d['residual_um']['true_extrinsics']:.2f}", "—"),
        ("  exact world-view target: before → after (µm)", f"{d['residual_um']['exact_target']['before']:.2f} → "
         f"{d['residual_um']['exact_target']['after']:.2f}", "—"),
        ("  held-out sphere scan before → after (µm)", f"{d['residual_um']['held_out_sphere']['before']:.2f} → "
         f"{d['residual_um']['held_out_sphere']['after']:.2f}", "—"),
        ("1 mm dot grid: neighbour distance |deviation| mean, std (µm)",
         f"{d['dot_spacing_um']['mean']:.2f}, {d['dot_spacing_um']['std']:.2f}", "3.1, 1.5"),
        ("1 mm dot grid: distance to fitted plane mean, std (µm)",
         f"{d['flatness_um']['mean']:.2f}, {d['flatness_um']['std']:.2f}", "1.6, 1.2"),
        ("sphere r = 8 mm: radius error, center error (µm)",
         f"{d['sphere']['radius_error_um']:.2f}, {d['sphere']['center_error_um']:.2f}", "—"),
        ("projector reprojection rms (px)", f"{d['projector_rms_px']:.4f}", "—"),
    ]
    w = max(len(r[0]) for r in rows)
    out = [f"{'quantity':<{w}}  {'sightline':>18}  {'paper':>12}"]
    out += [f"{a:<{w}}  {b:>18}  {c:>12}" for a, b, c in rows]
    return "\n".join(out)


__all__ = ["reproduce", "format_table", "FringeResult", "SETTINGS", "PAPER"]
