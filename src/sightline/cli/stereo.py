"""Verbs of stereo and camera–projector calibration: ``calibrate-stereo``, ``decode``, ``calibrate-procam``,
and the ``opencv-stereo`` / ``ros-stereo`` formats of ``export`` (issue 18).

Heavy imports happen inside the commands (``sightline --help`` stays fast).
"""

from __future__ import annotations

import json

import click

from sightline.cli._helpers import Integer, Number, parse_list, progress, warn


def _projector_size(text: str):
    from sightline.errors import SightlineError

    try:
        w, h = (int(s) for s in text.lower().split("x"))
        ok = w >= 2 and h >= 2
    except (ValueError, AttributeError):
        ok = False
    if not ok:
        raise SightlineError(f"--projector takes WIDTHxHEIGHT in projector pixels, e.g. 1024x768, got {text!r}")
    return w, h


def _observations_with_std(path):
    """An observations file and the per-point std its views may carry (``views[].std``, as calibrate-procam
    writes for the projector)."""
    from sightline.io import read_observations
    from sightline.io._jsonfile import load_json

    obs = read_observations(path)
    raw = load_json(path, "observations file")
    std = {v["name"]: v["std"] for v in raw.get("views", []) if isinstance(v, dict) and "std" in v}
    return obs, (std or None)


def _write_observations_with_std(path, obs, std=None, joint=None):
    """Write observations with per-point std; ``joint`` (optional): ``{"with": file name, "shared_sigma_px",
    "projector_extra_sigma_px", "fit_covariance": {view: (n, 2, 2)}, "jacobian": {view: (n, 2, 2)}}`` — what
    ``calibrate-stereo`` needs to whiten each point jointly with the same corner in the file named."""
    from sightline.io import atomic_write_json, provenance

    d = obs.to_dict()
    if std:
        for v in d["views"]:
            if v["name"] in std:
                v["std"] = [float(s) for s in std[v["name"]]]
    if joint:
        for v in d["views"]:
            if v["name"] in joint["fit_covariance"]:
                v["fit_covariance"] = [[float(c[0, 0]), float(c[0, 1]), float(c[1, 1])]
                                       for c in joint["fit_covariance"][v["name"]]]
                v["jacobian"] = [[float(x) for x in a.reshape(-1)] for a in joint["jacobian"][v["name"]]]
        d["joint_with"] = {"file": joint["with"], "shared_sigma_px": float(joint["shared_sigma_px"]),
                           "projector_extra_sigma_px": float(joint["projector_extra_sigma_px"])}
    d["provenance"] = provenance()
    atomic_write_json(path, d)


def _joint_from_files(paths, stds):
    """``joint`` for :func:`calibrate_stereo` from files ``calibrate-procam`` wrote (``joint_with``), or None.

    A file whose partner (named by ``joint_with.file``) is not among ``paths`` is solved with its marginal
    std, as independent points (a warning says so)."""
    from pathlib import Path

    import numpy as np

    from sightline.calibrate.procam import joint_covariance
    from sightline.errors import FileFormatError
    from sightline.io._jsonfile import load_json

    names = [Path(p).name for p in paths]
    out = []
    for j, p in enumerate(paths):
        raw = load_json(p, "observations file")
        jw = raw.get("joint_with")
        if not isinstance(jw, dict):
            continue
        partner = jw.get("file")
        if partner not in names or names.index(partner) == j:
            warn(f"{p}: its points are correlated with those of {partner!r}, which is not among the inputs; "
                 "solved as independent points with their marginal std")
            continue
        i = names.index(partner)
        covs = {}
        try:
            for v in raw.get("views", []):
                if "fit_covariance" not in v:
                    continue
                c = np.asarray(v["fit_covariance"], float).reshape(-1, 3)
                C = np.stack([np.c_[c[:, 0], c[:, 1]], np.c_[c[:, 1], c[:, 2]]], axis=1)
                A = np.asarray(v["jacobian"], float).reshape(-1, 2, 2)
                partner_std = (stds[i] or {}).get(v["name"])
                s = float(np.median(partner_std)) if partner_std else None
                if s is None:
                    raise FileFormatError(f"{paths[i]}: view {v['name']!r} has no std for the joint solve")
                covs[v["name"]] = joint_covariance(np.full(len(C), s), A, C,
                                                   np.full(len(C), float(jw["shared_sigma_px"])),
                                                   float(jw["projector_extra_sigma_px"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"{p}: malformed joint covariance ({type(exc).__name__}: {exc})") from None
        out.append((i, j, covs))
    return out or None


def _print_stereo(res, output):
    click.echo(f"rms {res.rms:.4f} px over {len(res.view_names)} views, {len(res.devices)} devices")
    for d, p in zip(res.devices, res.poses):
        click.echo(f"{d.name} ({d.model.name}): rms {d.rms:.4f} px, {d.n_views} views, {d.n_points} points")
        for name in d.model.param_names:
            if name in d.fixed:
                continue
            click.echo(f"  {name:>5} = {d.model.get(name):.6g} ± {d.std[name]:.2g}")
        if p.std.any():
            r, t = p.pose.rvec, p.pose.t
            click.echo(f"  pose from {res.devices[0].name}: rvec ({r[0]:.5f}, {r[1]:.5f}, {r[2]:.5f}) ± "
                       f"({p.std[0]:.2g}, {p.std[1]:.2g}, {p.std[2]:.2g}), t ({t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}) ± "
                       f"({p.std[3]:.2g}, {p.std[4]:.2g}, {p.std[5]:.2g})")
    click.echo(f"wrote {output}", err=True)



@click.command("calibrate-stereo")
@click.argument("observations", nargs=-1, required=True)
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="Stereo JSON to write.")
@click.option("--model", "model_name", default="opencv5", show_default=True,
              help="Camera model of every device, or one per device, comma-separated.")
@click.option("--fix", "fix", default="", help="Parameters held fixed for every device, e.g. k3.")
@click.option("--fix-intrinsics", "fix_intrinsics", default="",
              help="Camera JSON files holding intrinsics to keep fixed, one per device in order, comma-separated "
                   "('-' or an empty entry leaves that device free).")
@click.option("--names", default="", help="Device names, comma-separated (default: the files' stems).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
def calibrate_stereo_cmd(observations, output, model_name, fix, fix_intrinsics, names, as_json):
    """Calibrate N >= 2 devices jointly from OBSERVATIONS files of the same board (views matched by name)."""
    from pathlib import Path

    from sightline.calibrate.stereo import calibrate_stereo
    from sightline.errors import SightlineError
    from sightline.io import read_camera
    from sightline.io.stereo_file import write_stereo
    from sightline.models import get_spec

    if len(observations) < 2:
        raise SightlineError(f"calibrate-stereo needs at least 2 observation files (one per device), got "
                             f"{len(observations)}")
    models = parse_list(model_name) or ["opencv5"]
    if len(models) not in (1, len(observations)):
        raise SightlineError(f"--model: give one model or one per device ({len(observations)}), got {len(models)}")
    for m in models:
        get_spec(m)
    dev_names = parse_list(names) or [Path(p).stem for p in observations]
    if len(dev_names) != len(observations) or len(set(dev_names)) != len(dev_names):
        dev_names = [f"{Path(p).stem}_{i}" for i, p in enumerate(observations)] if not names else dev_names
    if len(dev_names) != len(observations) or len(set(dev_names)) != len(dev_names):
        raise SightlineError(f"--names: need {len(observations)} distinct names, got {names!r}")
    entries = [e.strip() for e in fix_intrinsics.split(",")] if fix_intrinsics else []
    if len(entries) > len(observations):
        raise SightlineError(f"--fix-intrinsics names {len(entries)} files for {len(observations)} devices")
    given = [read_camera(e).model if e and e != "-" else None for e in entries]
    given += [None] * (len(observations) - len(given))
    obs, stds = zip(*(_observations_with_std(p) for p in observations))
    for p, o in zip(observations, obs):
        for n, reason in o.rejected:
            warn(f"{p}: {n}: {reason}; skipped")
    res = calibrate_stereo(list(obs), names=dev_names, model=models[0] if len(models) == 1 else models,
                           fix=parse_list(fix), intrinsics=given,
                           point_std=list(stds) if any(s is not None for s in stds) else None,
                           joint=_joint_from_files(list(observations), stds))
    d = res.to_dict()
    d["inputs"] = list(observations)
    write_stereo(output, d)
    if as_json:
        d["output"] = output
        click.echo(json.dumps(d, indent=2))
        return
    _print_stereo(res, output)

@click.command("decode")
@click.argument("capture_dir", type=click.Path())
@click.option("--layout", type=click.Choice(["opencv-graycode", "sightline"]), required=True,
              help="opencv-graycode: OpenCV structured_light's Gray code (patterns, inverses, then white, black); "
                   "sightline: our own 'sightline patterns' capture (patterns.json + <camera>/<frame>.png).")
@click.option("--projector", "projector", required=True, help="Projector size WIDTHxHEIGHT, e.g. 1024x768.")
@click.option("--black-threshold", type=Number(0, 65535), default=40.0, show_default=True,
              help="A pixel is lit when white - black exceeds this (grey levels).")
@click.option("--white-threshold", type=Number(0, 65535), default=5.0, show_default=True,
              help="A bit is reliable when |pattern - inverse| is at least this (grey levels).")
@click.option("--camera", default=None, help="sightline layout: the camera sub-folder (default: the only one).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="maps .npz (column, row, reason, white, black); quick-look PNGs are written beside it.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
def decode_cmd(capture_dir, layout, projector, black_threshold, white_threshold, camera, output, as_json):
    """Decode a structured-light capture: projector column and row per camera pixel, with a validity mask
    saying why a pixel is masked (not lit, saturated, unreliable bit, code out of range)."""
    from pathlib import Path

    import cv2

    from sightline.detect.graycode import decode_capture
    from sightline.io import atomic_write_bytes

    size = _projector_size(projector)
    maps = decode_capture(capture_dir, layout, size, black_threshold, white_threshold, camera=camera)
    out = Path(output)
    pngs = {}
    for name, img in maps.quicklook().items():
        ok, buf = cv2.imencode(".png", img)
        pngs[out.with_name(f"{out.stem}_{name}.png")] = buf.tobytes()
    atomic_write_bytes(out, maps.to_npz_bytes())
    for p, b in pngs.items():
        atomic_write_bytes(p, b)
    summary = {"output": str(out), "quicklook": [str(p) for p in pngs], "layout": layout,
               "projector_size": list(size), "image_size": [int(maps.white.shape[1]), int(maps.white.shape[0])],
               "decoded_fraction": maps.fraction(), "pixels": maps.counts()}
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    c = maps.counts()
    click.echo(f"{maps.fraction():.1%} of the pixels decoded ({', '.join(f'{k} {v}' for k, v in c.items())})")
    click.echo(f"wrote {out} and {len(pngs)} quick-look PNGs", err=True)

@click.command("calibrate-procam")
@click.argument("capture_dirs", nargs=-1, required=True, type=click.Path())
@click.option("--target", "target_spec", required=True, help="Board, e.g. checkerboard:9x7:75.")
@click.option("--projector", "projector", required=True, help="Projector size WIDTHxHEIGHT, e.g. 1024x768.")
@click.option("--layout", type=click.Choice(["opencv-graycode", "sightline"]), default="opencv-graycode",
              show_default=True, help="Capture layout (see 'sightline decode --help').")
@click.option("--black-threshold", type=Number(0, 65535), default=40.0, show_default=True)
@click.option("--white-threshold", type=Number(0, 65535), default=5.0, show_default=True)
@click.option("--window", type=Integer(3, 1001), default=41, show_default=True,
              help="Side of the square window of decoded pixels for each corner's local homography, px (odd).")
@click.option("--model", "model_name", default="opencv5", show_default=True, help="Model of both devices.")
@click.option("--fix", "fix", default="k3", show_default=True, help="Parameters held fixed for both devices.")
@click.option("--refine", type=click.Choice(["sightline", "opencv", "none"]), default="sightline",
              show_default=True, help="Camera corner refinement.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="Stereo JSON (camera + projector); OUTPUT stem + .camera.json / .projector.json observations "
                   "are written beside it (the projector's with each corner's std).")
@click.option("--correlated", is_flag=True,
              help="Whiten each corner's camera and projector residuals jointly (4x4 covariance: the projector point "
                   "carries the camera corner's error); default: independent points with their marginal std.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
def calibrate_procam_cmd(capture_dirs, target_spec, projector, layout, black_threshold, white_threshold, window,
                         model_name, fix, refine, output, correlated, as_json):
    """Calibrate a camera and a projector from Gray-code captures of a board (one CAPTURE_DIR per pose)."""
    from pathlib import Path

    from sightline.calibrate.procam import calibrate_procam
    from sightline.detect.graycode import check_thresholds, decode_capture
    from sightline.errors import SightlineError, TargetSpecError
    from sightline.io.stereo_file import write_stereo
    from sightline.models import get_spec
    from sightline.targets import parse_target

    target = parse_target(target_spec)
    if getattr(target, "kind", None) != "checkerboard":
        raise TargetSpecError(f"calibrate-procam needs a checkerboard target, got {target_spec!r}")
    size = _projector_size(projector)
    get_spec(model_name)
    check_thresholds(black_threshold, white_threshold, 65535.0)
    if window < 5 or window % 2 == 0:
        raise SightlineError(f"--window must be an odd number of pixels >= 5, got {window}")
    caps = []
    cb, stop = progress(len(capture_dirs), "decode")
    try:
        for i, d in enumerate(capture_dirs, 1):
            caps.append((Path(d).name or str(d), decode_capture(d, layout, size, black_threshold, white_threshold)))
            if cb:
                cb(i, len(capture_dirs), Path(d).name)
    finally:
        stop()
    names = [n for n, _ in caps]
    if len(set(names)) != len(names):
        caps = [(str(d), m) for d, (_, m) in zip(capture_dirs, caps)]
    res = calibrate_procam(caps, target, size, model=model_name, fix=parse_list(fix), window=window, refine=refine,
                           warn=warn, correlated=correlated)
    out = Path(output)
    cam_obs = out.with_name(f"{out.stem}.camera.json")
    proj_obs = out.with_name(f"{out.stem}.projector.json")
    _write_observations_with_std(cam_obs, res.observations.camera,
                                 {v.name: [res.camera_sigma_px] * len(v) for v in res.observations.camera.views})
    joint = None
    if res.settings.get("correlated"):
        joint = {"with": cam_obs.name, "shared_sigma_px": res.settings["shared_camera_sigma_px"],
                 "projector_extra_sigma_px": res.settings["projector_extra_sigma_px"],
                 "fit_covariance": res.observations.fit_covariance, "jacobian": res.observations.jacobian}
    _write_observations_with_std(proj_obs, res.observations.projector, res.observations.projector_std, joint)
    d = res.to_dict()
    d["inputs"] = list(capture_dirs)
    d["observations"] = [str(cam_obs), str(proj_obs)]
    write_stereo(out, d)
    if as_json:
        d["output"] = output
        click.echo(json.dumps(d, indent=2))
        return
    for p in res.observations.poses:
        click.echo(f"{p.name}: {p.board_decoded_fraction:.1%} of the board decoded, {p.n_projector}/{p.n_corners} "
                   f"corners, projector corner std {p.median_std_px:.3f} px (median)")
    _print_stereo(res.stereo, output)
    click.echo(f"wrote {cam_obs} and {proj_obs}", err=True)


#: the commands of this group (added to the ``sightline`` group by :mod:`sightline.cli`)
COMMANDS = [calibrate_stereo_cmd, decode_cmd, calibrate_procam_cmd]
