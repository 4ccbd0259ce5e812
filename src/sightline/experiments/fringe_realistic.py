"""``sightline reproduce fringe --realistic``: paper 003 §5's residual with a real unit's error sources.

The unit and the pipeline are those of :mod:`sightline.experiments.fringe` (four Scheimpflug cameras,
the world frame from one detected image of the 5 × 5 dot target, a step-block scan, refine-rig), but
the scan is rendered by :func:`sightline.synth.fringe_realism.render_realistic` with the error
sources of :data:`sightline.synth.fringe_realism.REALISTIC` (projector γ, camera and projector
defocus over depth, vignetting, subsurface scattering, sensor shot noise, each camera's unmodelled
lens field — which also moves the dot centers of the world-frame image, :func:`_world_rig_lens`)
and the world-view target's printing error
(``target_error_um``, uniform ±, x and y), and the error of calibrated intrinsics (``intrinsics``:
each camera's principal point :data:`INTRINSICS_PP_PX` px off in a random direction, f off by
:data:`INTRINSICS_F_REL`; the world frame and the scan use these models, the images the true ones).

Error budget: the residual (mean point-to-ray distance, µm, points < 100 µm) before and after
refine-rig with *no* source (noise 1 grey level and 0.8 px blur only, exact target), with each source
alone, and with all of them; ``excess`` is the quadrature excess over no source,
``sqrt(max(r² − r0², 0))``. Then what the response compensation recovers: the same "all" scan decoded
with the phase-error look-up table of the response calibrated from the scan's own gamma frame, and
re-rendered with patterns pre-distorted by that response. Sensitivity: the lens field at its upper
bound (:data:`~sightline.synth.fringe_realism.LENS_RESIDUAL_UPPER_PX`, a real set's whole calibration
rms as if it were all field), alone and with every source. The lens fields' magnitude is measured on
a real set by :func:`real_set_residual_field`.

``quick`` renders the same unit at a quarter of the pixels (512 × 384, 10 µm pixels, the same
field): about 6 minutes on a loaded 2-core machine instead of ≈ 25; its figures are for a coarser sensor and are labelled so.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sightline.experiments.fringe import PAPER, _residual_stats, _world_rig

TARGET_ERROR_UM = 20.0
#: calibrated-intrinsics error of the "intrinsics" source: principal point off by this (px, random
#: direction) and f by this fraction; docs/scheimpflug.md: the stepwise calibration's principal point is
#: 3.7–10.3 px off when the true one is off-center, the joint solve's has 6–9 px std
INTRINSICS_PP_PX = 3.0
INTRINSICS_F_REL = 3e-4


def systematic_residual_rms(residuals, pixels, view_index, image_size, *, degree: int = 5, splits: int = 20,
                            seed=0) -> float:
    """The image-position-consistent part of a calibration's residuals: a lens field the model lacks.

    The views are split in random halves; a polynomial field of total degree ``degree`` in the image
    coordinates is fitted to one half's residual vectors and evaluated at the other half's corners;
    the mean of ``field · residual`` there is the power of the field common to both halves (the
    per-view and per-corner noise, independent between halves, averages out). Mean over ``splits``
    splits, both ways.

    Parameters
    ----------
    residuals : (N, 2) projected − observed (px).
    pixels : (N, 2) the observations (px).
    view_index : (N,) view of each row.
    image_size : (width, height).
    degree : the field's highest total degree.
    splits : random halvings of the views.
    seed : seed of the halvings.

    Returns
    -------
    float, the systematic field's vector rms (px); 0 where the halves do not agree at all.

    Raises
    ------
    SightlineError
        Fewer than 4 views or mismatched shapes.
    """
    from sightline.errors import SightlineError
    from sightline.synth.fringe_realism import image_monomials

    r = np.asarray(residuals, float)
    px = np.asarray(pixels, float)
    vi = np.asarray(view_index)
    views = np.unique(vi)
    if r.shape != px.shape or r.ndim != 2 or r.shape[1] != 2 or len(vi) != len(r) or len(views) < 4:
        raise SightlineError("systematic_residual_rms needs (N, 2) residuals and pixels, (N,) views, ≥ 4 views")
    B = image_monomials(px, image_size, int(degree))
    rng = np.random.default_rng(seed)
    covs = []
    for _ in range(int(splits)):
        a = np.isin(vi, rng.permutation(views)[: len(views) // 2])
        for tr, te in ((a, ~a), (~a, a)):
            coef, *_ = np.linalg.lstsq(B[tr], r[tr], rcond=None)
            covs.append(float(np.mean(np.sum((B[te] @ coef) * r[te], 1))))
    return float(np.sqrt(max(np.mean(covs), 0.0)))


def real_set_residual_field(paths, target, model: str = "opencv5", **options) -> dict:
    """Calibrate a real image set and measure the lens field its model leaves (:func:`systematic_residual_rms`).

    Parameters
    ----------
    paths : image files of one camera.
    target : the board (e.g. ``Checkerboard(9, 6, 30.0)``).
    model : the camera model to calibrate.
    **options : passed to :func:`systematic_residual_rms` (``degree``, ``splits``, ``seed``).

    Returns
    -------
    dict: ``rms_px`` (the calibration's), ``systematic_px`` (the field's), ``views``, ``corners``.
    """
    from sightline.calibrate.camera import calibrate_camera
    from sightline.detect.images import detect_images

    cal = calibrate_camera(detect_images(paths, target), model)
    sys_px = systematic_residual_rms(cal.residuals, cal.pixels, cal.view_index, cal.model.image_size, **options)
    return {"rms_px": float(cal.rms), "systematic_px": sys_px, "views": int(len(cal.view_names)),
            "corners": int(len(cal.residuals)), "model": model}


def _world_rig_lens(rig, seed, target_error_mm=0.0, models=None, images=None, fields=None):
    """:func:`sightline.experiments.fringe._world_rig` through real lenses: each camera's detected dot
    centers moved by its unmodelled lens field (``p + δ(p)``, :class:`~sightline.synth.fringe_realism.LensResidualField`),
    then the world frame calibrated with the models, which lack the field. ``fields``: one per camera or None."""
    if fields is None or all(f is None for f in fields):
        return _world_rig(rig, seed, target_error_mm, models, images)
    from sightline.calibrate.rig import calibrate_rig
    from sightline.detect.dots import detect_dots, turn_ids
    from sightline.experiments.fringe import _UncertainTarget
    from sightline.observations import View
    from sightline.synth import true_pixels

    views = []
    for cam, img, fld in zip(rig.cameras, images, fields):
        det = detect_dots(img, rig.target)
        _, tp = true_pixels(cam.model, cam.cam_from_world, rig.target)
        best = min(range(4), key=lambda k: np.abs(det.pixels[np.argsort(turn_ids(rig.target, det.ids, k))] - tp).max())
        px = det.pixels if fld is None else fld.apply(det.pixels)
        views.append(View(cam.name, turn_ids(rig.target, det.ids, best), px))
    tgt = _UncertainTarget(rig.target, target_error_mm, seed + 1000) if target_error_mm else rig.target
    models = [c.model for c in rig.cameras] if models is None else models
    return list(calibrate_rig(models, views, tgt, [c.name for c in rig.cameras]).cameras)


def _perturbed_models(rig, seed, pp_px=INTRINSICS_PP_PX, f_rel=INTRINSICS_F_REL):
    """The rig's camera models as a calibration would leave them: principal point and f slightly off."""
    rng = np.random.default_rng(seed)
    out = []
    for c in rig.cameras:
        m = c.model
        a = rng.uniform(0, 2 * np.pi)
        s = 1 + f_rel * rng.choice([-1.0, 1.0])
        out.append(m.replace(cx=m.get("cx") + pp_px * np.cos(a), cy=m.get("cy") + pp_px * np.sin(a),
                             fx=m.get("fx") * s, fy=m.get("fy") * s))
    return out


@dataclass
class RealisticResult:
    """The result dict (``residual_um``, ``error_budget_um``, ``compensation_um``, ``setup``)."""

    data: dict

    def to_dict(self) -> dict:
        """The result as a dict.

        Returns
        -------
        dict
        """
        return self.data


_CACHE: dict = {}


def _scan_residuals(unit, scene, ps, sources, cams, seed, *, drive=None, response=None, refine=True):
    from sightline.calibrate.rig_refine import refine_rig
    from sightline.detect.fringe import decode
    from sightline.detect.fringe_response import compensate_decoding, response_from_gamma_frame
    from sightline.measure.correspondences import correspondences
    from sightline.synth.fringe_realism import render_realistic

    key = (id(unit), id(scene), sources, seed) if drive is None else None
    if key is not None and key in _CACHE:
        r, decs = _CACHE[key]
    else:
        r = render_realistic(unit, scene, ps, sources, seed=seed, drive=drive)
        decs = [decode(img, ps) for img in r.images]
        if key is not None:
            _CACHE.clear()
            _CACHE[key] = (r, decs)
    fitted = None
    if response == "lut":
        fitted = response_from_gamma_frame(r.images[0], ps, decs[0])
        decs = [compensate_decoding(d, fitted, ps) for d in decs]
    corr = correspondences(decs, (ps.width, ps.height))
    before, _ = _residual_stats(cams, corr)
    out = {"before": before["mean"], "before_std": before["std"], "n_points": before["n"]}
    if refine:
        rr = refine_rig(cams, corr.pixels, max_points=5000, seed=seed, max_residual=0.1)
        after, _ = _residual_stats(rr.cameras, corr)
        out.update(after=after["mean"], after_std=after["std"])
    true, _ = _residual_stats(unit.cameras, corr)
    out["true_extrinsics"] = true["mean"]
    return out, r, fitted


def reproduce(trials: int = 1, seed: int = 0, progress=None, *, quick: bool = False, optics=None,
              budget: bool = True, compensation: bool = True,
              target_error_um: float = TARGET_ERROR_UM, sources=None, sensitivity: bool = True) -> RealisticResult:
    """Run the realistic fringe experiment.

    Parameters
    ----------
    trials : ignored (one simulated session, as ``reproduce fringe``).
    seed : the seed of every render and of the target error.
    progress : ``cb(done, total, label)`` or None.
    quick : 512 × 384 cameras with 10 µm pixels (same field) instead of 1024 × 768, 5 µm.
    optics : a :class:`sightline.synth.fringe_rig.Optics` to use instead (tests: a tiny unit).
    budget : also run each source alone (the error budget); False: only "none" and "all".
    compensation : also run the response compensations (look-up table, pre-distortion, γ = 1).
    target_error_um : the world-view target's printing error (uniform ±, µm).
    sources : the "all" error sources (default :data:`sightline.synth.fringe_realism.REALISTIC`).
    sensitivity : also run the unmodelled lens field at its upper bound
        (:data:`~sightline.synth.fringe_realism.LENS_RESIDUAL_UPPER_PX`), alone and with every source.

    Returns
    -------
    RealisticResult
    """
    from sightline.models.response import ProjectorResponse
    from sightline.synth import fringe as sf
    from sightline.synth.fringe_realism import (IDEAL, LENS_RESIDUAL_UPPER_PX, REALISTIC, SOURCE_FIELDS,
                                                _kept_field, camera_lens_field, one_source)
    from sightline.synth.fringe_rig import Optics, four_camera_rig
    from sightline.targets.fringe_patterns import PatternSet

    if optics is None:
        optics = Optics(image_size=(512, 384), pixel_pitch_mm=0.010) if quick else Optics()
    rig = four_camera_rig(optics)
    unit = sf.unit_from_rig(rig)
    ps = PatternSet(unit.projector.model.image_size[0], unit.projector.model.image_size[1], 4, 16.0)
    look = np.asarray(rig.look_at, float)
    scene = sf.step_scene(5.0, center_xy=look[:2])
    full = REALISTIC if sources is None else sources
    names = (list(SOURCE_FIELDS) if budget else [])
    upper = replace(full, lens_residual_px=LENS_RESIDUAL_UPPER_PX)
    sens = ["lens residual upper bound", "all, lens residual upper bound"] if sensitivity else []
    plan = (["world frame", "no source"] + (["target printing", "intrinsics"] if budget else []) + list(names)
            + ["all sources but intrinsics", "all sources"]
            + (["all + look-up table", "all + pre-distortion", "all but gamma"] if compensation else []) + sens)
    total = len(plan)
    done = [0]

    def tick(label):                                # ``label`` finished: announce the next step
        done[0] += 1
        if progress:
            progress(done[0], total, plan[done[0]] if done[0] < total else "done")

    if progress:
        progress(0, total, plan[0])

    from sightline.synth.fringe_rig import world_images

    imgs = world_images(rig, noise=1.0, blur=0.8, supersample=3, seed=seed + 1)
    err_mm = target_error_um / 1000

    def fields(src):                                # each camera's unmodelled lens field (the images' truth)
        return [camera_lens_field(src, c.model, i) for i, c in enumerate(rig.cameras)]

    lens = fields(full)
    cams_exact = _world_rig(rig, seed + 1, 0.0, images=imgs)
    cams_err = _world_rig(rig, seed + 1, err_mm, images=imgs) if target_error_um > 0 else cams_exact
    models = _perturbed_models(rig, seed + 7)
    cams_intr = _world_rig(rig, seed + 1, 0.0, models, images=imgs) if budget else None
    cams_err_lens = _world_rig_lens(rig, seed + 1, err_mm, None, imgs, lens)
    cams_all = _world_rig_lens(rig, seed + 1, err_mm, models, imgs, lens)
    tick("world frame")
    rows = {}
    rows["none"], _, _ = _scan_residuals(unit, scene, ps, IDEAL, cams_exact, seed + 2)
    tick("no source")
    if budget:
        rows["target_printing"], _, _ = _scan_residuals(unit, scene, ps, IDEAL, cams_err, seed + 2)
        tick("target printing")
        rows["intrinsics"], _, _ = _scan_residuals(unit, scene, ps, IDEAL, cams_intr, seed + 2)
        tick("intrinsics")
    for n in names:
        one = one_source(n, full=full)
        cams = cams_exact if n != "lens_residual" else _world_rig_lens(rig, seed + 1, 0.0, None, imgs, fields(one))
        rows[n], _, _ = _scan_residuals(unit, scene, ps, one, cams, seed + 2)
        tick(n)
    rows["all_but_intrinsics"], _, _ = _scan_residuals(unit, scene, ps, full, cams_err_lens, seed + 2)
    tick("all sources but intrinsics")
    rows["all"], r_all, _ = _scan_residuals(unit, scene, ps, full, cams_all, seed + 2)
    tick("all sources")
    comp = {}
    fitted = None
    if compensation:
        comp["lut"], _, fitted = _scan_residuals(unit, scene, ps, full, cams_all, seed + 2, response="lut")
        tick("all + look-up table")

        def drive(p, resp=fitted):
            return np.rint(255.0 * resp.inverse(p)) / 255.0

        comp["predistorted"], _, _ = _scan_residuals(unit, scene, ps, full, cams_all, seed + 2, drive=drive)
        tick("all + pre-distortion")
        no_gamma = replace(full, projector_gamma=1.0)
        comp["linear_projector"], _, _ = _scan_residuals(unit, scene, ps, no_gamma, cams_all, seed + 2)
        tick("all but gamma")
    sens_um = {}
    if sensitivity:
        lens_up = fields(upper)
        alone = replace(IDEAL, lens_residual_px=upper.lens_residual_px, lens_field_seed=upper.lens_field_seed)
        v, _, _ = _scan_residuals(unit, scene, ps, alone, _world_rig_lens(rig, seed + 1, 0.0, None, imgs, lens_up),
                                  seed + 2)
        sens_um["lens_residual_upper"] = v
        tick("lens residual upper bound")
        v, _, _ = _scan_residuals(unit, scene, ps, upper, _world_rig_lens(rig, seed + 1, err_mm, models, imgs, lens_up),
                                  seed + 2)
        sens_um["all_lens_residual_upper"] = v
        tick("all, lens residual upper bound")
    _CACHE.clear()
    _kept_field.cache_clear()                        # the lens fields (≈ 13 MB each at 1024 × 768)
    r0 = rows["none"]
    budget_um = {}
    for k, v in rows.items():
        e = {"before": v["before"], "after": v["after"]}
        if k != "none":
            e["excess_before"] = float(np.sqrt(max(v["before"] ** 2 - r0["before"] ** 2, 0.0)))
            e["excess_after"] = float(np.sqrt(max(v["after"] ** 2 - r0["after"] ** 2, 0.0)))
        budget_um[k] = e
    a = rows["all"]
    data = {
        "residual_um": {"before": a["before"], "after": a["after"], "before_std": a["before_std"],
                        "after_std": a["after_std"], "true_extrinsics": a["true_extrinsics"],
                        "n_points": a["n_points"]},
        "error_budget_um": budget_um,
        "compensation_um": {k: {"before": v["before"], "after": v["after"]} for k, v in comp.items()},
        "sensitivity_um": {k: {"before": v["before"], "after": v["after"], "lens_residual_px": LENS_RESIDUAL_UPPER_PX}
                           for k, v in sens_um.items()},
        "fitted_gamma": fitted.gamma if isinstance(fitted, ProjectorResponse) else None,
        "paper": {"residual_um": PAPER["residual_um"]},
        "setup": {"sources": full.to_dict(), "target_error_um": target_error_um, "seed": seed,
                  "intrinsics_error": {"principal_point_px": INTRINSICS_PP_PX, "f_rel": INTRINSICS_F_REL},
                  "quick": bool(quick), "optics": optics.to_dict(), "scene": "16 x 16 x 5 mm step block",
                  "choices": {"realistic": "error sources of sightline.synth.fringe_realism.REALISTIC (docstring: "
                                           "each one's physical magnitude); world-view target printing error "
                                           f"±{target_error_um:g} µm; budget = each source alone, exact target"}},
    }
    return RealisticResult(data)


def format_table(result) -> str:
    """The error budget as text.

    Parameters
    ----------
    result : a :class:`RealisticResult`.

    Returns
    -------
    str
    """
    d = result.to_dict()
    p = d["paper"]["residual_um"]
    lines = [f"realistic fringe unit{' (quick: 512x384, 10 um pixels)' if d['setup']['quick'] else ''}: "
             f"point-to-ray residual (um) before -> after refine-rig",
             f"{'source':<22} {'before':>8} {'after':>8} {'excess before':>14} {'excess after':>13}"]
    for k, v in d["error_budget_um"].items():
        lines.append(f"{k:<22} {v['before']:>8.2f} {v['after']:>8.2f} {v.get('excess_before', 0):>14.2f} "
                     f"{v.get('excess_after', 0):>13.2f}")
    for k, v in d["compensation_um"].items():
        lines.append(f"{'all + ' + k:<22} {v['before']:>8.2f} {v['after']:>8.2f}")
    for k, v in d.get("sensitivity_um", {}).items():
        label = ("lens field " if k == "lens_residual_upper" else "all, lens field ") + f"{v['lens_residual_px']:g} px"
        lines.append(f"{label:<22} {v['before']:>8.2f} {v['after']:>8.2f}")
    lines.append(f"{'paper':<22} {p['before']:>8.2f} {p['after']:>8.2f}")
    return "\n".join(lines)


__all__ = ["reproduce", "format_table", "RealisticResult", "TARGET_ERROR_UM", "systematic_residual_rms",
           "real_set_residual_field"]
