"""Verbs for Scheimpflug multi-camera units (paper 003): ``calibrate-rig``, ``convert-model``, and the
``--model scheimpflug --strategy`` route of ``calibrate`` (:func:`calibrate_scheimpflug_verb`)."""

from __future__ import annotations

import json

import click

from sightline.cli._helpers import parse_list, warn


def calibrate_scheimpflug_verb(obs, strategy, tilt_guess_deg, output, as_json):
    """``sightline calibrate --model scheimpflug``: run the strategy, write the camera file, print."""
    import numpy as np

    from sightline.calibrate.scheimpflug import calibrate_scheimpflug
    from sightline.io.results import write_scheimpflug_calibration

    a, b = (np.radians(float(x)) for x in tilt_guess_deg)
    cal = calibrate_scheimpflug(obs, strategy or "stepwise", tilt_guess=(a, b))
    for name, reason in cal.rejected:
        warn(f"{name}: {reason}; skipped")
    summary = cal.to_dict()
    write_scheimpflug_calibration(output, cal, obs.target)
    if as_json:
        summary["output"] = output
        click.echo(json.dumps(summary, indent=2))
        return
    click.echo(f"scheimpflug ({cal.strategy}): rms {cal.rms:.4f} px over {len(cal.view_names)} views")
    for n in cal.model.param_names:
        v = cal.model.get(n)
        if n in ("alpha_s", "beta_s"):
            click.echo(f"  {n:>7} = {np.degrees(v):.5f}° ± {np.degrees(cal.std[n]):.2g}°")
        else:
            click.echo(f"  {n:>7} = {v:.6g} ± {cal.std[n]:.2g}")
    for k, v in summary["correlations"].items():
        click.echo(f"  corr {k} = {v:+.4f}")
    eq = summary["equivalent_pinhole"]
    click.echo("  equivalent untilted pinhole (what the data determine; tilt vs principal point is fixed only by "
               "the distortion center):")
    click.echo("   " + ", ".join(f"{k}' = {v:.6g} ± {eq['std'][k]:.2g}" for k, v in eq["parameters"].items()))
    click.echo(f"wrote {output}", err=True)
@click.command("calibrate-rig")
@click.option("--cameras", required=True, help="Comma-separated camera JSON files, one per camera.")
@click.option("--world-images", required=True, help="Comma-separated images of the simultaneous view, same order.")
@click.option("--target", "target_spec", default="dots:5x5:5:2.5", show_default=True)
@click.option("--quarter-turns", default="", help="Comma-separated quarter turns relabelling each camera's dot "
              "ids (a square dot grid is symmetric: every camera must label it alike).")
@click.option("--names", default="", help="Comma-separated camera names (default: the file stems).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="Rig JSON to write.")
@click.option("--json", "as_json", is_flag=True)
def calibrate_rig_cmd(cameras, world_images, target_spec, quarter_turns, names, output, as_json):
    """Put calibrated cameras in one world frame from one simultaneous view of the target."""
    from pathlib import Path

    import numpy as np

    from sightline.calibrate.rig import calibrate_rig
    from sightline.detect.dots import detect_dots, turn_ids
    from sightline.detect.images import read_gray
    from sightline.errors import SightlineError
    from sightline.io import read_camera
    from sightline.io.rig_file import write_rig
    from sightline.observations import View
    from sightline.targets import parse_target

    cams, imgs = parse_list(cameras), parse_list(world_images)
    if not cams:
        raise SightlineError("--cameras names no camera file; give one camera JSON per camera, comma-separated")
    if len(cams) != len(imgs):
        raise SightlineError(f"{len(cams)} cameras but {len(imgs)} world images; give one image per camera")
    try:
        turns = [int(t) for t in parse_list(quarter_turns)] or [0] * len(cams)
    except ValueError:
        raise SightlineError(f"--quarter-turns takes whole numbers, one per camera, got {quarter_turns!r}") from None
    if len(turns) != len(cams):
        raise SightlineError(f"--quarter-turns has {len(turns)} entries for {len(cams)} cameras")
    nm = parse_list(names) or [Path(c).stem for c in cams]
    if len(nm) != len(cams):
        raise SightlineError(f"--names has {len(nm)} entries for {len(cams)} cameras")
    if len(set(nm)) != len(nm):                 # file stems alike (a/cam.json, b/cam.json): say how to fix it
        raise SightlineError(f"camera names repeat ({', '.join(nm)}); pass distinct --names")
    target = parse_target(target_spec)
    if target.kind != "dots":
        raise SightlineError(f"calibrate-rig needs a dot grid target, got {target_spec}")
    models, views, covs = [], [], []
    for c, im, k, n in zip(cams, imgs, turns, nm):
        cf = read_camera(c)
        model = getattr(cf, "model", cf)
        cov = getattr(cf, "covariance", None)
        if cov is not None and not np.all(np.isfinite(cov["matrix"])):
            warn(f"{c}: its covariance has non-finite entries; the rig file gets no calibration covariance")
            cov = None
        elif cov is not None and not set(cov["names"]) <= set(model.param_names):
            warn(f"{c}: its covariance names parameters its {model.name} model lacks; the rig file gets no "
                 f"calibration covariance")
            cov = None
        elif cov is None:
            warn(f"{c} holds no covariance; the rig file gets no calibration covariance (scan sigma: pixel share)")
        covs.append(cov)
        img = read_gray(im)
        if (img.shape[1], img.shape[0]) != tuple(model.image_size):
            raise SightlineError(f"{im} is {img.shape[1]}x{img.shape[0]} but camera {c} was calibrated at "
                                 f"{model.image_size[0]}x{model.image_size[1]}; give that camera's own image")
        det = detect_dots(img, target)
        models.append(model)
        views.append(View(n, turn_ids(target, det.ids, k) if k else det.ids, det.pixels))
    rig = calibrate_rig(models, views, target, nm, covariances=covs if all(v is not None for v in covs) else None)
    write_rig(output, rig)
    s = rig.summary()
    if as_json:
        s["output"] = output
        click.echo(json.dumps(s, indent=2))
        return
    for c in s["cameras"]:
        x, y, z = c["center_mm"]
        click.echo(f"{c['name']}: center ({x:.4f}, {y:.4f}, {z:.4f}) mm  rms {c['rms_px']:.4f} px")
    click.echo(f"wrote {output}", err=True)


@click.command("convert-model")
@click.argument("camera", type=click.Path(dir_okay=False))
@click.option("--to", "to_model", required=True, help="Registered model to fit, e.g. opencv-tilted.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True)
@click.option("--grid", type=click.IntRange(5, 200), default=25, show_default=True)
@click.option("--json", "as_json", is_flag=True)
def convert_model_cmd(camera, to_model, output, grid, as_json):
    """Convert a camera model to another (e.g. scheimpflug -> opencv-tilted) by fitting over the image."""
    from sightline.calibrate.scheimpflug import fit_model
    from sightline.io import read_camera, write_camera

    cf = read_camera(camera)
    src = getattr(cf, "model", cf)
    fit = fit_model(src, to_model, grid=grid)
    write_camera(output, fit.model, extra={"converted_from": {"model": src.name, "rms_px": fit.rms_px,
                                                              "max_px": fit.max_px}})
    if as_json:
        click.echo(json.dumps({**fit.to_dict(), "output": output}, indent=2))
        return
    click.echo(f"{src.name} -> {to_model}: rms {fit.rms_px:.3g} px, max {fit.max_px:.3g} px over {fit.n_points} "
               f"pixels")
    click.echo(f"wrote {output}", err=True)


COMMANDS = (calibrate_rig_cmd, convert_model_cmd)
