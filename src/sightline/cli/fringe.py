"""Fringe-projection verbs: patterns, scan, refine-rig, calibrate-projector (``synth fringe`` is in
:mod:`sightline.cli.synth`).

Only click and the standard library are imported at module level.
"""

from __future__ import annotations

import click

from sightline.cli._batch import report_failures, run_items, scheduler_option, workers_option
from sightline.cli._helpers import SEED, Number, Size, make_output_dir, read_rig, warn, write_rig, wxh


# ---------------------------------------------------------------------------------------- helpers
def _read_response(path):
    """A ``sightline.response/1`` file (``calibrate-response -o``) as a ProjectorResponse, or None."""
    if path is None:
        return None
    from sightline.io._jsonfile import load_json
    from sightline.models.response import ProjectorResponse

    return ProjectorResponse.from_dict(load_json(path, "response file"))


def _load_and_decode(rig_path, capture_dirs, patterns_path=None, min_modulation=0.03, response=None):
    """Rig + capture folders → (names, cameras, projector, patterns, [per-capture list of decodings]).

    ``response`` (a ProjectorResponse) removes its phase error from every decoding (look-up table)."""
    from sightline.detect.fringe import decode, validate_frames
    from sightline.targets.fringe_patterns import PatternSet
    from sightline.io.capture import load_capture, read_manifest

    names, cams, proj = read_rig(rig_path)
    out = []
    patterns = None
    for cd in capture_dirs:
        man = read_manifest(patterns_path) if patterns_path else None
        cap = load_capture(cd, names, manifest=man)
        ps = PatternSet.from_dict(cap.manifest)
        if patterns is not None and ps != patterns:
            from sightline.errors import SightlineError

            raise SightlineError(f"{cd}: pattern set differs from the first capture's")
        patterns = ps
        decs = []
        for n, m in zip(names, (c.model for c in cams)):
            frames = cap.frames[n]
            labels = {k: str(v) for k, v in cap.paths[n].items()}
            h, w = validate_frames(frames, ps, labels=labels, camera=n)
            if (w, h) != tuple(m.image_size):
                from sightline.detect.fringe import CaptureError

                raise CaptureError(f"camera {n}: images are {w}x{h} but the rig's model is "
                                   f"{m.image_size[0]}x{m.image_size[1]} ({labels[ps.frame_names[0]]})")
            dec = decode(frames, ps, min_modulation=min_modulation)
            if response is not None:
                from sightline.detect.fringe_response import compensate_decoding

                dec = compensate_decoding(dec, response, ps)
            decs.append(dec)
            if not decs[-1].mask.any():             # reported, not silently dropped from the scan
                warn(f"{cd}: camera {n}: no fringes decoded (no pixel above --min-modulation "
                     f"{min_modulation:g}); it adds no rays")
        out.append(decs)
    return names, cams, proj, patterns, out


def _one_camera_scan(rig, capture_dir, output, min_cameras, max_residual, layout, columns_only, patterns_path,
                     black_threshold, white_threshold, pixel_sigma, ascii_ply=False):
    """``scan`` of one camera + projector (a stereo/procam file, or a Gray-code capture): its summary, or None
    when the capture is for the rig route."""
    from pathlib import Path

    from sightline.io._jsonfile import load_json

    stereo = str(load_json(rig, "rig file").get("schema", "")) == "sightline.stereo/1"
    if layout == "auto":
        has_manifest = patterns_path is not None or (Path(capture_dir) / "patterns.json").is_file()
        layout = "sightline" if has_manifest or not stereo and min_cameras > 1 else "opencv-graycode"
    if not stereo and layout == "sightline" and not columns_only:
        return None                                            # the rig route (min_cameras 1: + projector ray)
    import numpy as np

    from sightline.detect.graycode import decode_capture
    from sightline.errors import SightlineError
    from sightline.io import write_ply
    from sightline.io.rig_file import read_scan_rig
    from sightline.measure.triangulate import procam_cloud

    from sightline.io.rig_file import read_scan_covariance

    names, cams, proj = read_scan_rig(rig)
    calibration = read_scan_covariance(rig)
    if proj is None:
        raise SightlineError(f"{rig} has no projector; run 'sightline calibrate-procam' (or calibrate-projector)")
    if len(cams) != 1 or min_cameras != 1:
        raise SightlineError(f"a one-camera scan ({layout} layout or a procam file) needs --min-cameras 1 and a "
                             f"rig of one camera and a projector; {rig} has {len(cams)} camera(s)")
    cam = cams[0]
    maps = decode_capture(capture_dir, layout, tuple(proj.model.image_size), black_threshold, white_threshold)
    if maps.column.shape[::-1] != tuple(cam.model.image_size):
        from sightline.detect.fringe import CaptureError

        raise CaptureError(f"camera {cam.name}: images are {maps.column.shape[1]}x{maps.column.shape[0]} but the "
                           f"rig's model is {cam.model.image_size[0]}x{cam.model.image_size[1]}")
    cloud, corr = procam_cloud((maps.column, None if columns_only else maps.row), cam, proj, max_residual=max_residual)
    mode = "column-surface" if columns_only or not np.isfinite(maps.row).any() else "two-ray"
    props = {"residual": cloud.residual, "n_cameras": cloud.n_cameras, "n_rays": cloud.n_cameras + 1}
    sigma_cal, column_sigma = None, None
    if mode == "two-ray" and len(cloud):
        pixel_sigma, props["sigma"], sigma_cal, sigma_pix = _sigma(cloud, [cam], proj, pixel_sigma, calibration)
        if sigma_cal is not None:
            props["sigma_pixel"] = sigma_pix
    elif len(cloud) and len(cloud) == len(corr):
        column_sigma, props["sigma"], sigma_cal, sigma_pix = _column_sigma(cloud, corr, maps.column, cam, proj,
                                                                            pixel_sigma, calibration)
        if sigma_cal is not None:
            props["sigma_pixel"] = sigma_pix
    noise, share = ("pixel noise", "pixel") if mode == "two-ray" else ("the decoded column's noise", "column")
    what = (f"{noise} and the calibration's covariance (sigma_pixel: the {share} share alone)"
            if sigma_cal is not None else noise)
    write_ply(output, cloud.points, properties=props,
              comment=f"one camera + projector scan ({mode}): residual = mean point-to-ray distance "
                      f"(world units); n_rays = camera + projector rays; sigma = std of the point from {what}",
              binary=not ascii_ply)
    summary = {"points": len(cloud), "mode": mode, "mean_residual": cloud.mean_residual,
               "mean_residual_um": 1000 * cloud.mean_residual,
               "std_residual_um": 1000 * float(np.std(cloud.residual)) if len(cloud) else None,
               "cameras_per_point": {"1": len(cloud)}, "valid_pixels": {cam.name: int(maps.mask.sum())},
               "pixel_sigma": pixel_sigma if mode == "two-ray" or column_sigma is not None else None,
               **({"column_sigma": column_sigma} if column_sigma is not None else {}),
               **_sigma_summary(props.get("sigma"), sigma_cal),
               "output": output}
    return summary


def _sigma(cloud, cams, proj, pixel_sigma, calibration=None):
    """(pixel std used, per-point std, per-point std of the calibration's share or None, of the pixel share).

    The std is from pixel noise plus, when the rig file holds one (``calibrate-procam`` /
    ``calibrate-stereo`` files, ``calibrate-rig`` files from camera files with a covariance), the
    calibration's covariance (none when the projector's ray is in the bundles but not in the covariance)."""
    import numpy as np

    from sightline.measure.triangulate import calibration_point_covariance, cloud_sigma, estimate_pixel_std

    if calibration is not None and cloud.uses_projector and proj is not None and \
            not any(str(n).startswith(f"{proj.name}.") for n in calibration[0]):
        calibration = None                  # the projector ray's calibration error is not in the file: no share
    if pixel_sigma is None:
        pixel_sigma = estimate_pixel_std(cloud, cams, projector=proj)
    sigma, cov = cloud_sigma(cloud, cams, pixel_sigma, projector=proj)
    pix, cal = sigma, None
    if calibration is not None:
        devs = list(cams) + ([proj] if cloud.uses_projector and proj is not None else [])
        ccal = calibration_point_covariance(cloud, devs, *calibration)
        cal = np.sqrt(np.trace(ccal, axis1=1, axis2=2))
        sigma = np.sqrt(np.trace(cov + ccal, axis1=1, axis2=2))       # as cloud_sigma(..., calibration=...)
    return float(pixel_sigma), sigma, cal, pix


def _column_sigma(cloud, corr, column_map, cam, proj, pixel_sigma, calibration=None):
    """Column-surface points: (column std used: {median, how}, per-point std, calibration share or None, column
    share).

    The camera pixel is the decoded pixel's center; the decoded column carries the noise: with
    ``--pixel-sigma`` (a camera correspondence's std, px, as in the two-ray mode) the column error that
    moving the pixel by that much across the stripe makes (``σ |∇c|``, the column map's gradient at the
    pixel, central differences over ±3 px), otherwise
    :func:`~sightline.measure.triangulate.estimate_column_std` of the map. The calibration share is from the
    file's covariance when it names the projector."""
    import numpy as np

    from sightline.measure.triangulate import column_surface_covariance, estimate_column_std

    pix = np.asarray(corr.pixels, float)[:, 0, :]
    if pixel_sigma is None:
        s, how = estimate_column_std(column_map)
    else:
        u, k = np.asarray(column_map, float), 3                # differences over ±3 px: a Gray code's steps
        gx, gy = np.full(u.shape, np.nan), np.full(u.shape, np.nan)
        if u.shape[1] > 2 * k:
            gx[:, k:-k] = (u[:, 2 * k:] - u[:, :-2 * k]) / (2 * k)
        if u.shape[0] > 2 * k:
            gy[k:-k] = (u[2 * k:] - u[:-2 * k]) / (2 * k)
        g = np.hypot(gx, gy)
        xs, ys = pix[:, 0].astype(int), pix[:, 1].astype(int)
        gp = g[ys, xs]
        fallback = np.nanmedian(g) if np.isfinite(g).any() else np.nan
        s, how = pixel_sigma * np.where(np.isfinite(gp), gp, fallback), "pixel sigma x column gradient"
    if calibration is not None and not any(str(n).startswith(f"{proj.name}.") for n in calibration[0]):
        calibration = None                  # the projector's calibration error is not in the file: no share
    pc, cc = column_surface_covariance(cam, proj, pix, cloud.points, s, *(calibration or (None, None)))
    pix_s = np.sqrt(np.trace(pc, axis1=1, axis2=2))
    if cc is None:
        return {"median": float(np.median(s)), "how": how}, pix_s, None, pix_s
    return ({"median": float(np.median(s)), "how": how}, np.sqrt(np.trace(pc + cc, axis1=1, axis2=2)),
            np.sqrt(np.trace(cc, axis1=1, axis2=2)), pix_s)


def _sigma_summary(sigma, sigma_cal) -> dict:
    """``sigma_includes`` and median sigma (µm) of the scan summary."""
    import numpy as np

    if sigma is None or not len(sigma):
        return {}
    out = {"sigma_includes": ["pixel"] + (["calibration"] if sigma_cal is not None else []),
           "median_sigma_um": 1000 * float(np.nanmedian(sigma))}
    if sigma_cal is not None:
        out["median_sigma_calibration_um"] = 1000 * float(np.nanmedian(sigma_cal))
    return out


# ---------------------------------------------------------------------------------------- verbs
@click.command("patterns")
@click.option("--projector", "size", type=Size(), default="1280x800", show_default=True, help="Projector WIDTHxHEIGHT (px).")
@click.option("--phase-steps", type=click.IntRange(3, 64), default=4, show_default=True)
@click.option("--period", type=Number(4, 1e5), default=16.0, show_default=True, help="Fringe period (px).")
@click.option("--directions", type=click.Choice(["xy", "x", "y"]), default="xy", show_default=True)
@click.option("--gamma-levels", type=click.IntRange(0, 256), default=16, show_default=True,
              help="Grey bands of the response-check frame (0: none).")
@click.option("--bits", type=click.Choice(["8", "16"]), default="8", show_default=True)
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True)
@click.option("--response", "response_path", type=click.Path(dir_okay=False, exists=True), default=None,
              help="Projector response (calibrate-response -o): pre-distort every frame with its inverse.")
@click.option("--json", "as_json", is_flag=True)
def patterns_cmd(size, phase_steps, period, directions, gamma_levels, bits, out_dir, response_path, as_json):
    """Write the projector images (phase shifting + complementary Gray code) and patterns.json."""
    import json
    from pathlib import Path

    import cv2
    import numpy as np

    from sightline.targets.fringe_patterns import PatternSet
    from sightline.io import atomic_write_bytes, atomic_write_json, provenance

    w, h = wxh(size)
    ps = PatternSet(w, h, phase_steps, period, tuple(directions), gamma_levels if gamma_levels != 1 else 2)
    out = Path(out_dir)
    dtype = np.uint8 if bits == "8" else np.uint16
    resp = _read_response(response_path)
    full = 255 if dtype == np.uint8 else 65535
    for name in ps.frame_names:
        img = ps.image(name, dtype) if resp is None else \
            np.rint(full * resp.inverse(ps.image(name, np.float64))).astype(dtype)
        ok, buf = cv2.imencode(".png", img)
        atomic_write_bytes(out / f"{name}.png", buf.tobytes())
    man = ps.to_dict()
    if resp is not None:
        man["predistorted"] = {"response": resp.to_dict(), "note": "every frame is g^-1(pattern); decode as usual, "
                               "without scan --response"}
    man["provenance"] = provenance()
    atomic_write_json(out / "patterns.json", man)
    if as_json:
        click.echo(json.dumps({"out": str(out), "frames": list(ps.frame_names), "n_frames": len(ps.frame_names)}))
    else:
        click.echo(f"wrote {len(ps.frame_names)} pattern images ({w}x{h}) and patterns.json to {out}")


def scan_one(rig, capture_dir, output, patterns_path, cell, min_cameras, max_residual, with_projector,
             min_modulation, ascii_ply=False, layout="auto", columns_only=False, black_threshold=40.0,
             white_threshold=5.0, pixel_sigma=None, response_path=None) -> dict:
    """Decode one capture set, triangulate it and write its PLY; the summary ``scan`` prints.

    Module-level so that a Dask worker can run it (``sightline scan --workers``).

    Parameters
    ----------
    rig, capture_dir, output : str
        The rig file, the capture folder and the PLY to write.
    patterns_path, cell, min_cameras, max_residual, with_projector, min_modulation, ascii_ply, layout,
    columns_only, black_threshold, white_threshold, pixel_sigma, response_path
        As the ``scan`` options.

    Returns
    -------
    dict
        points, mean/std residual (µm), cameras per point, valid pixels per camera, output.
    """
    import numpy as np

    from sightline.errors import SightlineError
    from sightline.io import write_ply
    from sightline.measure.triangulate import scan_cloud

    one = _one_camera_scan(rig, capture_dir, output, min_cameras, max_residual, layout, columns_only, patterns_path,
                           black_threshold, white_threshold, pixel_sigma, ascii_ply)
    if one is not None:
        return one
    names, cams, proj, ps, (decs,) = _load_and_decode(rig, [capture_dir], patterns_path, min_modulation,
                                                      _read_response(response_path))
    with_projector = with_projector or min_cameras == 1
    if with_projector and proj is None:
        raise SightlineError(f"{rig} has no projector; run 'sightline calibrate-projector' first")
    cloud, corr = scan_cloud(decs, cams, (ps.width, ps.height), cell=cell, min_cameras=min_cameras,
                             projector=proj if with_projector else None, max_residual=max_residual)
    from sightline.io.rig_file import read_scan_covariance

    calibration = read_scan_covariance(rig)
    pixel_sigma, sigma, sigma_cal, sigma_pix = _sigma(cloud, cams, proj if with_projector else None, pixel_sigma,
                                                      calibration)
    props = {"residual": cloud.residual, "n_cameras": cloud.n_cameras, "sigma": sigma}
    if sigma_cal is not None:
        props["sigma_pixel"] = sigma_pix
    what = ("pixel noise and the calibration's covariance (sigma_pixel: the pixel share alone)"
            if sigma_cal is not None else "pixel noise")
    write_ply(output, cloud.points, properties=props,
              comment="fringe scan: residual = mean point-to-ray distance (mm); n_cameras = camera rays; "
                      f"sigma = std of the point from {what} (mm)",
              binary=not ascii_ply)
    return {"points": len(cloud), "mean_residual_um": 1000 * cloud.mean_residual,
            "std_residual_um": 1000 * float(np.std(cloud.residual)) if len(cloud) else None,
            "cameras_per_point": {str(k): int(v) for k, v in
                                  enumerate(np.bincount(cloud.n_cameras)) if v},
            "valid_pixels": {n: int(d.mask.sum()) for n, d in zip(names, decs)},
            "pixel_sigma": pixel_sigma,
            "median_sigma_um": 1000 * float(np.nanmedian(sigma)) if len(cloud) else None,
            "sigma_includes": ["pixel"],
            **_sigma_summary(sigma, sigma_cal),
            "output": output}

@click.command("scan")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("capture_dirs", nargs=-1, required=True, type=click.Path(file_okay=False))
@click.option("-o", "--output", type=click.Path(), required=True,
              help="PLY point cloud; with several CAPTURE_DIRs a folder, one <capture folder name>.ply each.")
@click.option("--patterns", "patterns_path", type=click.Path(), default=None,
              help="Pattern manifest if CAPTURE_DIR has no patterns.json.")
@click.option("--cell", type=Number(min=0, max=1e4, min_open=True), default=1.0, show_default=True,
              help="Correspondence cell size (projector px).")
@click.option("--min-cameras", type=click.IntRange(1, 64), default=2, show_default=True,
              help="Cameras per point; 1: one camera + the calibrated projector as the second ray.")
@click.option("--max-residual", type=Number(min=0, max=1e6), default=None,
              help="Drop points whose mean ray distance exceeds this (mm).")
@click.option("--with-projector", is_flag=True, help="Add the rig's calibrated projector ray to each bundle.")
@click.option("--min-modulation", type=Number(0, 1), default=0.03, show_default=True,
              help="Mask pixels with fringe modulation below this fraction of full scale.")
@click.option("--layout", type=click.Choice(["auto", "sightline", "opencv-graycode"]), default="auto",
              show_default=True, help="Capture layout (auto: sightline if CAPTURE_DIR has patterns.json).")
@click.option("--columns-only", is_flag=True, help="One camera + projector: camera ray ∩ projector column surface.")
@click.option("--black-threshold", type=Number(0, 255), default=40.0, show_default=True,
              help="opencv-graycode: not lit below.")
@click.option("--white-threshold", type=Number(0, 255), default=5.0, show_default=True,
              help="opencv-graycode: unreliable bit.")
@click.option("--pixel-sigma", type=Number(min=0, max=1e3, min_open=True), default=None,
              help="Std of a camera correspondence (px) for the PLY's per-point sigma (default: from the residuals; "
                   "column-only scans: the decoded column's quantisation or roughness, docs/uncertainty.md).")
@click.option("--response", "response_path", type=click.Path(dir_okay=False, exists=True), default=None,
              help="Projector response (calibrate-response -o): remove its phase error (look-up table). Not for "
                   "patterns already pre-distorted with patterns --response.")
@workers_option
@scheduler_option
@click.option("--json", "as_json", is_flag=True)
@click.option("--ascii", "ascii_ply", is_flag=True, help="Write an ASCII PLY (default: binary little-endian).")
def scan_cmd(rig, capture_dirs, output, patterns_path, cell, min_cameras, max_residual, with_projector,
             min_modulation, layout, columns_only, black_threshold, white_threshold, pixel_sigma, response_path,
             workers, scheduler, as_json, ascii_ply=False):
    """Decode capture sets and triangulate each into a PLY cloud (residual, n_cameras, sigma per vertex).

    RIG is a rig file, or a camera–projector calibration (``calibrate-procam`` / ``calibrate-stereo``
    output): then one camera and the projector are triangulated (``--min-cameras 1``).
    """
    import json
    from pathlib import Path

    from sightline.errors import SightlineError

    opts = (patterns_path, cell, min_cameras, max_residual, with_projector, min_modulation, ascii_ply, layout,
            columns_only, black_threshold, white_threshold, pixel_sigma, response_path)
    if len(capture_dirs) == 1 and workers is None and scheduler is None:
        summary = scan_one(rig, capture_dirs[0], output, *opts)
        if as_json:
            click.echo(json.dumps(summary))
        elif "mode" in summary:                     # one camera + projector
            click.echo(f"{summary['points']} points ({summary['mode']}), mean residual {summary['mean_residual']:.4g} "
                       f"(rig units: mm if the board's were) → {output}")
        else:
            click.echo(f"{summary['points']} points, mean residual {summary['mean_residual_um']:.2f} µm → {output}")
        return
    if len(capture_dirs) > 1:
        out_dir = make_output_dir(output)
        stems = [Path(c).resolve().name for c in capture_dirs]
        if len(set(stems)) != len(stems):
            raise SightlineError("the capture folders' names repeat; each gives <name>.ply in the output folder")
        outputs = [str(out_dir / f"{s}.ply") for s in stems]
    else:
        outputs = [output]
    outcomes = run_items(scan_one, [(rig, c, o, *opts) for c, o in zip(capture_dirs, outputs)], capture_dirs,
                         workers=workers, scheduler=scheduler, label="scan")
    done = [o.value for o in outcomes if o.ok]
    if as_json:
        click.echo(json.dumps(done[0] if len(capture_dirs) == 1 and done else
                              {"scans": [{"capture": o.name, **o.value} if o.ok else {"capture": o.name, "error": o.error}
                                         for o in outcomes]}))
    else:
        for o in outcomes:
            if o.ok:
                click.echo(f"{o.name}: {o.value['points']} points, mean residual "
                           f"{o.value['mean_residual_um']:.2f} µm → {o.value['output']}")
    report_failures(outcomes, "capture sets")


def _carry_covariance(compute, extra, summary, what, through, output):
    """Put the covariance ``compute()`` gives (``(names, matrix)``) into the output file's ``extra`` and say so
    in ``summary``; a solve it cannot be carried through, or a non-finite result, is a warning (no covariance)."""
    import numpy as np

    from sightline.errors import SightlineError

    try:
        names, matrix = compute()
    except SightlineError as exc:
        warn(f"{what} cannot be carried through {through} ({exc}); {output} gets none")
        return
    if np.all(np.isfinite(matrix)):
        extra["covariance"] = {"names": list(names), "matrix": matrix.tolist()}
        summary["calibration_covariance"] = True
    else:
        warn(f"{what} carried through {through} is not finite; {output} gets none")


@click.command("refine-rig")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("capture_dirs", nargs=-1, required=True, type=click.Path(file_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="Refined rig JSON.")
@click.option("--max-points", type=click.IntRange(100), default=5000, show_default=True)
@click.option("--gauge", "gauge", default=None, help="Camera whose extrinsics stay fixed (default: the first).")
@click.option("--patterns", "patterns_path", type=click.Path(), default=None)
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True)
def refine_rig_cmd(rig, capture_dirs, output, max_points, gauge, patterns_path, seed, as_json):
    """Jointly refine all cameras' extrinsics and the points over the scans' correspondences (§5).

    A rig file with a ``covariance`` (calibrate-rig) gets it carried through the re-solve."""
    import json

    from sightline.calibrate.rig_refine import refine_rig
    from sightline.errors import SightlineError
    from sightline.measure.correspondences import Correspondences, correspondences

    names, cams, proj, ps, all_decs = _load_and_decode(rig, capture_dirs, patterns_path)
    corr = Correspondences.concatenate([correspondences(d, (ps.width, ps.height)) for d in all_decs])
    g = 0
    if gauge is not None:
        if gauge not in names:
            raise SightlineError(f"--gauge {gauge!r}: no such camera; the rig has {', '.join(names)}")
        g = names.index(gauge)
    rr = refine_rig(cams, corr.pixels, max_points=max_points, seed=seed, gauge_camera=g)
    d = rr.to_dict()
    extra = {"refinement": d}
    from sightline.io.rig_file import read_scan_covariance

    cov = read_scan_covariance(rig)
    d["calibration_covariance"] = False
    if cov is not None:                      # carried through the re-solve (docs/uncertainty.md)
        from sightline.calibrate.rig import refined_rig_covariance

        _carry_covariance(lambda: refined_rig_covariance(cams, cov, corr.pixels, rr, max_points=max_points,
                                                         seed=seed, gauge_camera=g),
                          extra, d, f"{rig}: its covariance", "the refinement", output)
    write_rig(output, names, rr.cameras, proj, extra=extra)
    if as_json:
        click.echo(json.dumps(d))
    else:
        click.echo(f"mean point-to-ray residual {d['before_um']['mean']:.2f} → {d['after_um']['mean']:.2f} µm "
                   f"({d['n_points']} points; {rr.gauge}) → {output}")


@click.command("calibrate-projector")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("capture_dirs", nargs=-1, required=True, type=click.Path(file_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="Projector JSON (a rig file with the projector added).")
@click.option("--fix-skew", is_flag=True, help="Hold the projector skew at 0 (the paper frees it).")
@click.option("--max-residual", type=Number(min=0, max=1e6), default=0.05, show_default=True,
              help="Use points whose mean ray distance is at most this (mm).")
@click.option("--patterns", "patterns_path", type=click.Path(), default=None)
@click.option("--json", "as_json", is_flag=True)
def calibrate_projector_cmd(rig, capture_dirs, output, fix_skew, max_residual, patterns_path, as_json):
    """Calibrate the projector as an inverse camera from scanned points (§6: DLT → RQ → engine)."""
    import json

    import numpy as np

    from sightline.calibrate.projector import calibrate_projector
    from sightline.io.rig_file import read_scan_covariance
    from sightline.measure.triangulate import scan_cloud, triangulate

    names, cams, _, ps, all_decs = _load_and_decode(rig, capture_dirs, patterns_path)
    kept = []
    for decs in all_decs:
        cloud, corr = scan_cloud(decs, cams, (ps.width, ps.height), max_residual=max_residual)
        key = corr.proj[:, 1] * 1e7 + corr.proj[:, 0]          # the correspondences behind the kept points
        kept.append(corr.subset(np.isin(key, cloud.proj[:, 1] * 1e7 + cloud.proj[:, 0])))
    pts = np.concatenate([triangulate(c, cams).points for c in kept])
    q = np.concatenate([c.proj for c in kept])
    ok = np.isfinite(pts).all(1) & np.isfinite(q).all(1)
    sel = np.flatnonzero(ok)
    if len(sel) > 20000:                                         # calibrate_projector's own subset (max_points, seed 0)
        sel = sel[np.sort(np.random.default_rng(0).choice(len(sel), 20000, replace=False))]
    pc = calibrate_projector(pts[sel], q[sel], (ps.width, ps.height), fix_skew=fix_skew)
    d = pc.to_dict()
    extra = {"projector_calibration": d}
    calibration = read_scan_covariance(rig)
    d["calibration_covariance"] = False
    if calibration is not None:
        from sightline.calibrate.projector import projector_covariance

        sub = sel if len(sel) <= 3000 else sel[np.sort(np.random.default_rng(1).choice(len(sel), 3000, replace=False))]
        used = np.zeros(len(q), bool)                            # G from a 3000-point subset's solves (speed)
        used[sub] = True
        offs = np.cumsum([0] + [len(c) for c in kept])
        subsets = [c.subset(used[offs[k]:offs[k + 1]]) for k, c in enumerate(kept)]   # sub is sorted: same order

        def points_of(cs):                                       # the solve's points, re-triangulated by cs
            return np.concatenate([triangulate(c, cs, table=False).points for c in subsets])

        _carry_covariance(lambda: projector_covariance(cams, calibration, points_of, q[sub], pc,
                                                       (ps.width, ps.height), fix_skew=fix_skew),
                          extra, d, f"{rig}: its covariance", "the projector's solve", output)
    write_rig(output, names, cams, pc.projector, extra=extra)
    if as_json:
        click.echo(json.dumps(d))
    else:
        click.echo(f"projector rms {pc.rms:.4f} px over {pc.n_points} points "
                   f"(DLT {pc.rms_steps['dlt']:.4f} px) → {output}")


COMMANDS = (patterns_cmd, scan_cmd, refine_rig_cmd, calibrate_projector_cmd)
