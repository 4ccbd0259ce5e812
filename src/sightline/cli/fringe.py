"""Fringe-projection verbs: patterns, scan, refine-rig, calibrate-projector (``synth fringe`` is in
:mod:`sightline.cli.synth`).

Only click and the standard library are imported at module level.
"""

from __future__ import annotations

import click

from sightline.cli._helpers import read_rig, write_rig, wxh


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
        out.append(decs)
    return names, cams, proj, patterns, out


# ---------------------------------------------------------------------------------------- verbs
@click.command("patterns")
@click.option("--projector", "size", default="1280x800", show_default=True, help="Projector WIDTHxHEIGHT (px).")
@click.option("--phase-steps", type=click.IntRange(3, 64), default=4, show_default=True)
@click.option("--period", type=click.FloatRange(4), default=16.0, show_default=True, help="Fringe period (px).")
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


@click.command("scan")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("capture_dir", type=click.Path(file_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="PLY point cloud.")
@click.option("--patterns", "patterns_path", type=click.Path(), default=None,
              help="Pattern manifest if CAPTURE_DIR has no patterns.json.")
@click.option("--cell", type=click.FloatRange(min=0, min_open=True), default=1.0, show_default=True,
              help="Correspondence cell size (projector px).")
@click.option("--min-cameras", type=click.IntRange(2, 64), default=2, show_default=True)
@click.option("--max-residual", type=click.FloatRange(min=0), default=None,
              help="Drop points whose mean ray distance exceeds this (mm).")
@click.option("--with-projector", is_flag=True, help="Add the rig's calibrated projector ray to each bundle.")
@click.option("--min-modulation", type=click.FloatRange(0, 1), default=0.03, show_default=True,
              help="Mask pixels with fringe modulation below this fraction of full scale.")
@click.option("--response", "response_path", type=click.Path(dir_okay=False, exists=True), default=None,
              help="Projector response (calibrate-response -o): remove its phase error (look-up table). Not for "
                   "patterns already pre-distorted with patterns --response.")
@click.option("--json", "as_json", is_flag=True)
def scan_cmd(rig, capture_dir, output, patterns_path, cell, min_cameras, max_residual, with_projector,
             min_modulation, response_path, as_json):
    """Decode a capture set and triangulate it into a PLY cloud (residual, n_cameras per vertex)."""
    import json

    import numpy as np

    from sightline.errors import SightlineError
    from sightline.io import write_ply
    from sightline.measure.triangulate import scan_cloud

    names, cams, proj, ps, (decs,) = _load_and_decode(rig, [capture_dir], patterns_path, min_modulation,
                                                      _read_response(response_path))
    if with_projector and proj is None:
        raise SightlineError(f"{rig} has no projector; run 'sightline calibrate-projector' first")
    cloud, corr = scan_cloud(decs, cams, (ps.width, ps.height), cell=cell, min_cameras=min_cameras,
                             projector=proj if with_projector else None, max_residual=max_residual)
    write_ply(output, cloud.points, properties={"residual": cloud.residual, "n_cameras": cloud.n_cameras},
              comment="fringe scan: residual = mean point-to-ray distance (mm); n_cameras = camera rays")
    summary = {"points": len(cloud), "mean_residual_um": 1000 * cloud.mean_residual,
               "std_residual_um": 1000 * float(np.std(cloud.residual)) if len(cloud) else None,
               "cameras_per_point": {str(k): int(v) for k, v in
                                     enumerate(np.bincount(cloud.n_cameras)) if v},
               "valid_pixels": {n: int(d.mask.sum()) for n, d in zip(names, decs)},
               "output": output}
    if as_json:
        click.echo(json.dumps(summary))
    else:
        click.echo(f"{len(cloud)} points, mean residual {summary['mean_residual_um']:.2f} µm → {output}")


@click.command("refine-rig")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("capture_dirs", nargs=-1, required=True, type=click.Path(file_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="Refined rig JSON.")
@click.option("--max-points", type=click.IntRange(100), default=5000, show_default=True)
@click.option("--gauge", "gauge", default=None, help="Camera whose extrinsics stay fixed (default: the first).")
@click.option("--patterns", "patterns_path", type=click.Path(), default=None)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True)
def refine_rig_cmd(rig, capture_dirs, output, max_points, gauge, patterns_path, seed, as_json):
    """Jointly refine all cameras' extrinsics and the points over the scans' correspondences (§5)."""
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
    write_rig(output, names, rr.cameras, proj, extra={"refinement": d})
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
@click.option("--max-residual", type=click.FloatRange(min=0), default=0.05, show_default=True,
              help="Use points whose mean ray distance is at most this (mm).")
@click.option("--patterns", "patterns_path", type=click.Path(), default=None)
@click.option("--json", "as_json", is_flag=True)
def calibrate_projector_cmd(rig, capture_dirs, output, fix_skew, max_residual, patterns_path, as_json):
    """Calibrate the projector as an inverse camera from scanned points (§6: DLT → RQ → engine)."""
    import json

    import numpy as np

    from sightline.calibrate.projector import calibrate_projector
    from sightline.measure.triangulate import scan_cloud

    names, cams, _, ps, all_decs = _load_and_decode(rig, capture_dirs, patterns_path)
    pts, q = [], []
    for decs in all_decs:
        cloud, _ = scan_cloud(decs, cams, (ps.width, ps.height), max_residual=max_residual)
        pts.append(cloud.points)
        q.append(cloud.proj)
    pc = calibrate_projector(np.concatenate(pts), np.concatenate(q), (ps.width, ps.height), fix_skew=fix_skew)
    d = pc.to_dict()
    write_rig(output, names, cams, pc.projector, extra={"projector_calibration": d})
    if as_json:
        click.echo(json.dumps(d))
    else:
        click.echo(f"projector rms {pc.rms:.4f} px over {pc.n_points} points "
                   f"(DLT {pc.rms_steps['dlt']:.4f} px) → {output}")


COMMANDS = (patterns_cmd, scan_cmd, refine_rig_cmd, calibrate_projector_cmd)
