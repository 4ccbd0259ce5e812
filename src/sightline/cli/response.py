"""The projector-response verb: ``calibrate-response`` (issue 14).

Only click and the standard library are imported at module level.
"""

from __future__ import annotations

import click

from sightline.cli._helpers import Number


def _camera_folders(root):
    """The camera folders of a capture: sub-folders holding images, or the folder itself."""
    from pathlib import Path

    from sightline.io.capture import EXTENSIONS

    root = Path(root)
    subs = sorted(p for p in root.iterdir() if p.is_dir() and any(q.suffix.lower() in EXTENSIONS for q in p.iterdir()))
    return subs or [root]


def _read_frames(folder):
    """Every image of a camera folder, by file stem."""
    from sightline.io.capture import EXTENSIONS, _read_image

    return {p.stem: _read_image(p) for p in sorted(folder.iterdir()) if p.suffix.lower() in EXTENSIONS}


@click.command("calibrate-response")
@click.argument("capture_dir", type=click.Path(file_okay=False, exists=True))
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Write the response (sightline.response/1 JSON) for scan --response / patterns --response.")
@click.option("--patterns", "patterns_path", type=click.Path(), default=None,
              help="Pattern manifest if CAPTURE_DIR has no patterns.json (for the gamma frame and the check).")
@click.option("--camera", "camera", default=None, help="Use only this camera folder.")
@click.option("--tolerance-px", type=Number(0, 10, min_open=True), default=0.02, show_default=True,
              help="Linearity check: largest acceptable coordinate error the response causes (projector px).")
@click.option("--json", "as_json", is_flag=True)
def calibrate_response_cmd(capture_dir, output, patterns_path, camera, tolerance_px, as_json):
    """Fit the projector–camera intensity response and check whether the unit needs compensation.

    CAPTURE_DIR is a fringe capture (patterns.json, <camera>/<frame>.png with the gamma, white and
    black frames) and/or frames of flat grey levels named flat_<level> (level 0..1 such as
    flat_0.25.png, or 0..255 such as flat_064.png), in camera folders or in CAPTURE_DIR itself.
    Flat frames, where present, give the response; the gamma frame is fitted too and reported.
    """
    import json
    from pathlib import Path

    import numpy as np

    from sightline.detect.fringe_response import (flat_level, linearity_check, response_from_flat_frames,
                                                  response_from_gamma_frame)
    from sightline.errors import SightlineError
    from sightline.io import atomic_write_json, provenance
    from sightline.io.capture import MANIFEST, read_manifest
    from sightline.models.response import ProjectorResponse
    from sightline.targets.fringe_patterns import PatternSet

    root = Path(capture_dir)
    ps = None
    if patterns_path or (root / MANIFEST).exists():
        ps = PatternSet.from_dict(read_manifest(patterns_path or root))
    folders = _camera_folders(root)
    if camera is not None:
        folders = [f for f in folders if f.name == camera]
        if not folders:
            raise SightlineError(f"{root}: no camera folder {camera!r}")
    per_camera, fits = {}, []
    for folder in folders:
        frames = _read_frames(folder)
        entry = {}
        if any(flat_level(n) is not None for n in frames):
            r = response_from_flat_frames(frames)
            entry["flat"] = r
        if ps is not None and ps.gamma_levels and "gamma" in frames:
            entry["gamma_frame"] = response_from_gamma_frame(frames, ps)
        if not entry:
            raise SightlineError(f"{folder}: neither flat_<level> frames nor a gamma frame with patterns.json")
        fits.append(entry.get("flat") or entry["gamma_frame"])
        per_camera[folder.name] = {k: {"gamma": v.gamma, "max_deviation": v.max_deviation,
                                       "levels": v.levels.tolist(), "response": v.response.tolist()}
                                   for k, v in entry.items()}
    # one projector: the cameras' responses averaged on a common grid of levels
    grid = np.linspace(0.0, 1.0, 65)
    resp = ProjectorResponse(grid, np.mean([f(grid) for f in fits], axis=0),
                             f"{fits[0].source}, {len(fits)} camera(s)")
    check = linearity_check(resp, ps if ps is not None else PatternSet(64, 64), tolerance_px=tolerance_px)
    if ps is None:
        check["note"] = "no pattern manifest: the check assumes 4 steps and a 16 px period"
    if output:
        d = resp.to_dict()
        d["provenance"] = provenance()
        atomic_write_json(output, d)
    summary = {"response": resp.to_dict(), "cameras": per_camera, "check": check, "output": output}
    if as_json:
        click.echo(json.dumps(summary))
        return
    click.echo(f"response from {resp.source}: gamma {resp.gamma:.3f}, largest deviation from linear "
               f"{resp.max_deviation:.3f}")
    for name, e in per_camera.items():
        click.echo("  " + name + ": " + ", ".join(f"{k} gamma {v['gamma']:.3f}" for k, v in e.items()))
    verdict = "NEEDS response compensation" if check["needs_compensation"] else "is linear enough"
    click.echo(f"linearity check: predicted phase error up to {check['max_coordinate_error_px']:.4f} projector px "
               f"({check['max_phase_error_rad']:.4f} rad); tolerance {tolerance_px:g} px: the unit {verdict}"
               + (" (scan --response FILE, or patterns --response FILE)" if check["needs_compensation"] else ""))
    if output:
        click.echo(f"wrote {output}")


COMMANDS = (calibrate_response_cmd,)
