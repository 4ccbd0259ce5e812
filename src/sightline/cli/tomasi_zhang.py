"""Verbs of the Tomasi–Zhang method: ``sightline center`` (and the ``reproduce tomasi-zhang`` experiment,
registered in :data:`sightline.experiments.EXPERIMENTS`)."""

from __future__ import annotations

import click

from sightline.cli._helpers import Number, parse_list, warn


@click.command("center")
@click.argument("images", nargs=-1, required=True, type=click.Path())
@click.option("--angles", required=True, help="stage angle of each image, degrees, comma-separated (same order)")
@click.option("--near-distance", required=True, type=Number(0, 1e5, min_open=True), help="near edge's distance from the axis, mm")
@click.option("--far-distance", required=True, type=Number(0, 1e5, min_open=True), help="far edge's distance from the axis, mm")
@click.option("--camera", "camera_path", type=click.Path(), default=None,
              help="calibrated camera (sightline.camera/1 JSON): exact rays under distortion (recommended)")
@click.option("--focal-px", type=Number(0, 1e6, min_open=True), default=None,
              help="without --camera: pinhole focal length in px (default: estimated from the far edge's motion)")
@click.option("--near-rows", default="0.65,0.95", show_default=True,
              help="band of image rows holding the near edge, fractions of the height")
@click.option("--far-rows", default="0.05,0.40", show_default=True,
              help="band of image rows holding the far edge, fractions of the height")
@click.option("--json", "as_json", is_flag=True, help="print the result as JSON only")
def center(images, angles, near_distance, far_distance, camera_path, focal_px, near_rows, far_rows, as_json):
    """Signed misalignment per image, the eccentricity of the center of projection from the
    rotation axis (lateral, fore–aft, mm, with std) and the translation-stage move that removes it."""
    import json

    import numpy as np

    from sightline.detect.images import read_gray
    from sightline.errors import SightlineError
    from sightline.stage import MisalignmentMeter, fit_eccentricity, focal_from_far_edge

    try:
        ang = [float(a) for a in parse_list(angles)]
    except ValueError:
        raise SightlineError(f"--angles takes numbers (degrees), comma-separated, got {angles!r}") from None
    if not np.all(np.isfinite(ang)):
        raise SightlineError(f"--angles must be finite, got {angles!r}")
    if len(ang) != len(images):
        raise SightlineError(f"got {len(images)} images but {len(ang)} angles (one angle per image)")
    try:
        nr = tuple(float(x) for x in near_rows.split(","))
        fr = tuple(float(x) for x in far_rows.split(","))
        ok = len(nr) == 2 and len(fr) == 2 and all(0.0 <= b[0] < b[1] <= 1.0 for b in (nr, fr))
    except ValueError:
        ok = False
    if not ok:
        raise SightlineError("--near-rows and --far-rows take two fractions 0 <= LO < HI <= 1 of the image "
                             "height, e.g. 0.65,0.95")
    from sightline.errors import ImageReadError

    kept_paths, kept_ang, imgs = [], [], []
    for p, a in zip(images, ang):                      # an unreadable image is dropped, with its angle
        try:
            imgs.append(read_gray(p))
        except ImageReadError as exc:
            warn(f"{exc}; skipped")                  # the message names the file already
            continue
        kept_paths.append(p)
        kept_ang.append(a)
    if len(imgs) < 3:
        raise SightlineError(f"the eccentricity fit needs at least 3 readable images, got {len(imgs)}")
    images, ang = kept_paths, kept_ang
    sizes = {(g.shape[1], g.shape[0]) for g in imgs}
    if len(sizes) > 1:
        raise SightlineError(f"the images differ in size ({', '.join(f'{w}x{h}' for w, h in sorted(sizes))}); "
                             "give images from one camera")
    cam = None
    if camera_path is not None:
        from sightline.io import read_camera

        cam = read_camera(camera_path).model
        if tuple(cam.image_size) not in sizes:
            w, h = next(iter(sizes))
            raise SightlineError(f"the images are {w}x{h} but camera {camera_path} was calibrated at "
                                 f"{cam.image_size[0]}x{cam.image_size[1]}")
    phi = np.radians(ang)
    focal_source = "camera" if cam is not None else "given"
    if cam is None and focal_px is None:
        from sightline.stage import trace_edge

        far_x = [float(np.mean(trace_edge(g, fr).pixels[:, 0])) for g in imgs]
        focal_px = focal_from_far_edge(far_x, phi, imgs[0].shape[1])
        focal_source = "estimated from the far edge's motion"
    meter = MisalignmentMeter(cam, focal_px=focal_px, near_rows=nr, far_rows=fr)
    ms = [meter.measure(g) for g in imgs]
    al = np.array([m.alpha for m in ms])
    fit = fit_eccentricity(phi, al, near_distance, far_distance,
                           weights=1.0 / np.array([max(m.std, 1e-7) for m in ms]))
    out = {"images": [dict(name=str(p), angle_deg=a, **m.to_dict()) for p, a, m in zip(images, ang, ms)],
           "eccentricity_mm": {"lateral": float(fit.eccentricity[0]), "fore_aft": float(fit.eccentricity[1])},
           "std_mm": {"lateral": float(fit.std[0]), "fore_aft": float(fit.std[1])},
           "magnitude_mm": fit.magnitude,
           "move_mm": {"lateral": float(fit.move[0]), "fore_aft": float(fit.move[1])},
           "residual_rms_deg": float(np.degrees(fit.residual_rms)),
           "rays": focal_source if cam is not None else f"pinhole f = {focal_px:.2f} px ({focal_source})"}
    if as_json:
        click.echo(json.dumps(out, indent=2))
        return
    click.echo("image                          angle (deg)   misalignment (deg)")
    for d in out["images"]:
        click.echo(f"{d['name'][-30:]:<30} {d['angle_deg']:>10.2f}   {d['alpha_deg']:>+12.5f} ± {d['std_deg']:.5f}")
    e, s, m = out["eccentricity_mm"], out["std_mm"], out["move_mm"]
    click.echo(f"eccentricity: lateral {e['lateral']:+.3f} ± {s['lateral']:.3f} mm, fore-aft "
               f"{e['fore_aft']:+.3f} ± {s['fore_aft']:.3f} mm (|e| = {out['magnitude_mm']:.3f} mm)")
    click.echo(f"move the translation stage by: lateral {m['lateral']:+.3f} mm, fore-aft {m['fore_aft']:+.3f} mm "
               "(+lateral = camera's right, +fore-aft = toward the scene)")
    click.echo(f"rays: {out['rays']}")


@click.command("misalignment-curves")
@click.option("--out", "out_png", type=click.Path(dir_okay=False), required=True, help="PNG of Fig. 2 (a), (b)")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, help="also write the curves")
def misalignment_curves(out_png, json_out):
    """Tomasi & Zhang's Fig. 2: misalignment vs stage angle (r = 0.01 … 1 mm, d = 175, D = 4500 mm)."""
    import io
    from pathlib import Path

    from sightline.experiments.tomasi_zhang import fig2_curves, plot_fig2
    from sightline.io import atomic_write_bytes, atomic_write_json, provenance

    f = fig2_curves()
    png = io.BytesIO()
    plot_fig2(f, png)                       # rendered first; then both files, or neither
    json_existed = bool(json_out) and Path(json_out).exists()
    if json_out:
        atomic_write_json(json_out, dict(f, provenance=provenance()))
    try:
        atomic_write_bytes(out_png, png.getvalue())
    except Exception:
        if json_out and not json_existed:
            Path(json_out).unlink(missing_ok=True)
        raise
    click.echo(f"alpha at 120 deg, r = 0.1 mm: {f['alpha_deg_at_120_r0.1']:.4f} deg (law of cosines), "
               f"{f['alpha_deg_at_120_r0.1_exact']:.4f} deg (exact, D = 4500 mm); wrote {out_png}")


COMMANDS = (center, misalignment_curves)
