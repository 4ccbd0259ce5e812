"""Verbs of the line-laser sensor: ``calibrate-laser`` and ``measure-laser`` (``reproduce liu`` is in
:data:`sightline.experiments.EXPERIMENTS`).

Heavy imports happen inside the commands (``sightline --help`` stays fast).
"""

from __future__ import annotations

import json

import click

from sightline.cli._helpers import Number, parse_list, progress, warn


def _read_or_warn(read, path, failed):
    """The image at ``path``, or None after a warning (one bad image among good ones does not abort)."""
    from pathlib import Path

    from sightline.errors import ImageReadError

    try:
        return read(path)
    except ImageReadError as e:
        failed.append((Path(path).name, str(e)))
        warn(f"{e}; skipped")
        return None


@click.command("calibrate-laser")
@click.argument("target_images", nargs=-1, required=True)
@click.option("--target", "target_spec", required=True, help="Target spec, e.g. concentric:25,50,75,100:width=2.")
@click.option("--stripe-images", "stripe_images", multiple=True, required=True,
              help="Laser-on images with the stripe through the circle center (repeat the option or give a "
                   "comma-separated list).")
@click.option("--method", type=click.Choice(["vanishing", "standard"]), default="vanishing", show_default=True,
              help="vanishing: Liu's vanishing-point camera (+ bundle adjustment) and light plane; standard: "
                   "Zhang's camera and a plane fitted to the stripe points.")
@click.option("--no-refine", is_flag=True, help="vanishing: keep the linear camera (no bundle adjustment).")
@click.option("--sigma", type=Number(min=0.5, max=100), default=2.0, show_default=True,
              help="Ridge-detector scale, px (about half the drawn line width in px).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="Sensor JSON to write.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
def calibrate_laser(target_images, target_spec, stripe_images, method, no_refine, sigma, output, as_json):
    """Calibrate a camera + line-laser sensor from images of the concentric-circle target."""
    from pathlib import Path

    import numpy as np

    from sightline.calibrate.light_plane import calibrate_sensor
    from sightline.detect.concentric import detect_concentric
    from sightline.detect.images import read_gray
    from sightline.detect.stripe import detect_stripe_view
    from sightline.errors import SightlineError, TargetSpecError, TooFewViewsError
    from sightline.io.laser_file import write_laser_sensor
    from sightline.models.laser import LaserSensor
    from sightline.targets import parse_target

    target = parse_target(target_spec)
    if getattr(target, "kind", None) != "concentric":
        raise TargetSpecError(f"calibrate-laser needs a concentric target (concentric:R1,R2,...), got {target_spec!r}")
    stripes = [p for s in stripe_images for p in parse_list(s)]
    size = None
    tviews, failed = [], []
    cb, stop = progress(len(target_images) + len(stripes), "detect")
    try:
        for i, path in enumerate(target_images):
            img = _read_or_warn(read_gray, path, failed)
            if img is None:
                continue
            size = (img.shape[1], img.shape[0])
            try:
                tviews.append(detect_concentric(img, target, sigma=sigma).view(Path(path).name))
            except SightlineError as e:
                failed.append((Path(path).name, str(e)))
                warn(f"{Path(path).name}: target not found ({e}); skipped")
            if cb:
                cb(i + 1, None, Path(path).name)
        sviews = []
        for j, path in enumerate(stripes):
            img = _read_or_warn(read_gray, path, failed)
            if img is None:
                continue
            try:
                sviews.append(detect_stripe_view(img, target, Path(path).name, sigma=sigma))
            except SightlineError as e:
                failed.append((Path(path).name, str(e)))
                warn(f"{Path(path).name}: target or stripe not found ({e}); skipped")
            if cb:
                cb(len(target_images) + j + 1, None, Path(path).name)
    finally:
        stop()
    if not tviews:
        raise TooFewViewsError("the target was found in none of the target images")
    camera = ("vanishing" if not no_refine else "vanishing-linear") if method == "vanishing" else "zhang"
    plane = "vanishing" if method == "vanishing" else "fit"
    sc = calibrate_sensor(tviews, sviews, target, size, camera=camera, plane=plane)
    for w in sc.light.warnings:
        warn(w)
    cres = sc.camera_result
    for n, r in getattr(cres, "rejected", ()):
        warn(f"{n}: {r}")
    lp = sc.light.plane
    sensor = LaserSensor(sc.camera, lp.normal, lp.offset, sc.camera_std,
                         {"normal": lp.normal_std, "normal_deg": lp.normal_std_deg, "offset": lp.offset_std,
                          "method": lp.method}, method)
    views = [{"name": n, "rvec": p.rvec.tolist(), "tvec": p.t.tolist(), "kind": "target"}
             for n, p in zip(sc.target_names, sc.target_poses)]
    views += [{"name": v.name, "rvec": p.rvec.tolist(), "tvec": p.t.tolist(), "kind": "stripe",
               "stripe_center_offset_px": v.center_offset}
              for v, p in zip(sviews, sc.stripe_poses)]
    extra = {"target": target.to_dict(), "camera_method": camera, "camera_rms_px": sc.camera_rms,
             "light_plane_rms_mm": sc.light.rms_mm,
             "rejected": [{"name": n, "reason": r} for n, r in list(failed) + list(sc.light.rejected)
                          + list(getattr(cres, "rejected", ()))],
             "warnings": list(sc.light.warnings)}
    rms = [v.line_rms for v in sviews if np.isfinite(v.line_rms) and v.line_rms > 0]
    if rms:
        extra["stripe_sigma_px"] = float(np.median(rms))     # the stripe-center noise, for measure-laser's sigma
    if sc.sensor_covariance is not None:
        extra["covariance"] = {"names": list(sc.sensor_covariance[0]), "matrix": sc.sensor_covariance[1].tolist(),
                               "note": "camera intrinsics and light plane (n, d), jointly; first order"}
    if camera == "vanishing":
        extra["camera_linear"] = cres.linear.as_dict()
        extra["camera_rms_linear_px"] = cres.rms_linear
    write_laser_sensor(output, sensor, views=views, extra=extra)
    summary = {"output": str(output), **sc.to_dict(), **{k: extra[k] for k in ("rejected", "warnings")}}
    if camera == "vanishing":
        summary["camera"]["linear"] = cres.linear.as_dict()
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        p = sc.camera.as_dict()
        s = sc.camera_std
        click.echo(f"camera ({camera}): " + ", ".join(f"{k} {p[k]:.3f} ± {s.get(k, 0):.3f}"
                                                      for k in ("fx", "fy", "cx", "cy")) +
                   f"; rms {sc.camera_rms:.4f} px")
        click.echo(f"light plane ({plane}): n = ({lp.normal[0]:.6f}, {lp.normal[1]:.6f}, {lp.normal[2]:.6f}) "
                   f"± {lp.normal_std_deg:.4f}°, d = {lp.offset:.4f} ± {lp.offset_std:.4f} mm; "
                   f"rms {sc.light.rms_mm:.4f} mm")
        click.echo(f"wrote {output}", err=True)


@click.command("measure-laser")
@click.argument("sensor_file", type=click.Path(dir_okay=False))
@click.argument("images", nargs=-1, required=True)
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="PLY point cloud to write.")
@click.option("--marks", is_flag=True, help="Also measure the distance between the first and the last dark "
                                            "mark on the stripe of each image.")
@click.option("--pixel-sigma", type=Number(min=0, max=1e3, min_open=True), default=None,
              help="Std of a stripe center (px) for the per-point sigma (default: the sensor file's stripe_sigma_px, "
                   "measured on its calibration stripes; 0.1 if it has none).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
@click.option("--ascii", "ascii_ply", is_flag=True, help="Write an ASCII PLY (default: binary little-endian).")
def measure_laser(sensor_file, images, output, marks, as_json, ascii_ply=False, pixel_sigma=None):
    """3D stripe points (ray ∩ light plane) of laser images, as a PLY point cloud (with each point's sigma)."""
    from pathlib import Path

    import numpy as np

    from sightline.detect.images import read_gray
    from sightline.errors import SightlineError, TargetNotFoundError
    from sightline.io import write_ply
    from sightline.io.laser_file import read_laser_sensor
    from sightline.measure.laser import mark_distance, point_sigma, profile, read_sensor_covariance, stripe_sigma_px

    sensor = read_laser_sensor(sensor_file)
    covariance = read_sensor_covariance(sensor_file)
    if pixel_sigma is None:
        pixel_sigma = stripe_sigma_px(sensor_file) or 0.1
    allX, allS, allP, per = [], [], [], []
    for path in images:
        name = Path(path).name
        img = _read_or_warn(read_gray, path, [])
        if img is None:
            per.append({"name": name, "points": 0, "error": "unreadable or corrupt image"})
            continue
        try:
            px, X = profile(sensor, img)
        except SightlineError as e:
            warn(f"{name}: {e}; skipped")
            per.append({"name": name, "points": 0, "error": str(e)})
            continue
        ok = np.isfinite(X).all(1)
        allX.append(X[ok])
        sig = point_sigma(sensor, X[ok], pixel_sigma, covariance)[0]
        allS.append(sig)
        allP.append(point_sigma(sensor, X[ok], pixel_sigma)[0] if covariance is not None else sig)
        entry = {"name": name, "points": int(ok.sum()), "columns_rejected": int(img.shape[1] - len(px)),
                 "median_sigma_mm": float(np.median(sig)) if len(sig) else None}
        if marks:
            try:
                entry["mark_distance_mm"] = mark_distance(sensor, img)
            except SightlineError as e:
                entry["mark_error"] = str(e)
                warn(f"{name}: {e}")
        per.append(entry)
    if not allX:
        raise TargetNotFoundError("no laser stripe found in any image")
    X = np.concatenate(allX)
    S = np.concatenate(allS)
    includes = ["pixel"] + (["calibration"] if covariance is not None else [])
    props = {"sigma": S}
    if covariance is not None:
        props["sigma_pixel"] = np.concatenate(allP)
    write_ply(output, X, properties=props,
              comment=f"sightline measure-laser {Path(sensor_file).name}; sigma = std of the point (mm) from "
                      + " and ".join(["stripe-center noise", "the sensor calibration's covariance"][:len(includes)])
                      + ("; sigma_pixel = the stripe-center share alone" if covariance is not None else ""),
              binary=not ascii_ply)
    result = {"output": str(output), "points": int(len(X)), "pixel_sigma": float(pixel_sigma),
              "sigma_includes": includes, "median_sigma_mm": float(np.median(S)) if len(S) else None, "images": per}
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        for e in per:
            click.echo(f"{e['name']}: {e['points']} points" +
                       (f", mark distance {e['mark_distance_mm']:.4f} mm" if "mark_distance_mm" in e else ""))
        click.echo(f"wrote {len(X)} points to {output}", err=True)


COMMANDS = (calibrate_laser, measure_laser)
