"""Verbs of issue 3: Echigo's line calibration (``calibrate-lines``) and Tsai's method (``tsai``)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from sightline.cli._helpers import Number, Numbers


def _i3_pair(text, what: str):
    if isinstance(text, tuple):                     # already parsed by the option type (Numbers)
        return text
    try:
        a, b = (float(x) for x in text.split(","))
        return a, b
    except ValueError:
        raise click.BadParameter(f"{what} must be two numbers A,B, got {text!r}") from None


@click.command("calibrate-lines")
@click.argument("source", type=click.Path(dir_okay=False))
@click.option("--target", "target_spec", default=None, help="linegrid spec (required for an image), e.g. "
              "linegrid:xy=10x5,yz=10x5+5.")
@click.option("--center", "center_text", type=Numbers(2, what="U0,V0"), default=None, help="Image center U0,V0 in px (default: the lines file's, "
              "else the image's middle).")
@click.option("--aspect", type=Number(min=0, max=1e3, min_open=True), default=None,
              help="Aspect ratio fx/fy (default: the lines file's, else 1).")
@click.option("--threshold", "threshold_deg", type=Number(min=0, max=90), default=0.5, show_default=True,
              help="Rejection threshold, degrees off the family's vanishing point.")
@click.option("--rounds", type=click.IntRange(0, 1000), default=9, show_default=True,
              help="Most rejection rounds (the paper: 9).")
@click.option("--no-refine", is_flag=True, help="Skip the joint refinement.")
@click.option("--sigma", type=Number(min=0.3, max=100), default=1.5, show_default=True,
              help="Line detector smoothing, px (images only).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None, help="Camera JSON to write.")
@click.option("--json", "as_json", is_flag=True)
def calibrate_lines(source, target_spec, center_text, aspect, threshold_deg, rounds, no_refine, sigma, output,
                    as_json):
    """Echigo 1990: pose and f from one IMAGE of a line grid, or from a lines file (.json)."""
    from sightline.calibrate.echigo import LineFamily, calibrate_echigo
    from sightline.errors import SightlineError

    rejected_detect = []
    if source.lower().endswith(".json"):
        from sightline.io.tsai_file import read_lines_file

        lf = read_lines_file(source)
        center = _i3_pair(center_text, "--center") if center_text else lf.center
        if center is None:
            raise SightlineError("the image center is unknown: pass --center U0,V0 (or put 'center' in the lines file)")
        aspect = aspect or lf.aspect or 1.0
        image_size = lf.image_size or (int(round(2 * center[0] + 1)), int(round(2 * center[1] + 1)))
        fams = [LineFamily(f.direction, f.lines, f.names, f.midpoints, f.world, f.name) for f in lf.families]
        Pw, px = lf.points_world, lf.pixels
    else:
        from sightline.detect.images import read_gray
        from sightline.detect.lines import detect_linegrid
        from sightline.targets import parse_target
        from sightline.targets.linegrid import LineGrid

        if not target_spec:
            raise SightlineError("--target is required for an image, e.g. --target linegrid:xy=10x5,yz=10x5+5")
        target = parse_target(target_spec)
        if not isinstance(target, LineGrid):
            raise SightlineError(f"calibrate-lines needs a linegrid target, got {target_spec}")
        img = read_gray(source)
        h, w = img.shape
        image_size = (w, h)
        center = _i3_pair(center_text, "--center") if center_text else ((w - 1) / 2, (h - 1) / 2)
        aspect = aspect or 1.0
        from sightline.calibrate.echigo import families_from_dicts, hypothesis_score

        det = detect_linegrid(img, target, hypothesis_score(center, aspect), sigma=sigma)
        fams = families_from_dicts(det.family_data(target))
        Pw, px = det.points_world, det.pixels
        rejected_detect = [{"line": n, "reason": r, "stage": "detection"} for n, r in det.rejected]
    res = calibrate_echigo(fams, Pw, px, center, aspect, reject_threshold_deg=threshold_deg, max_rounds=rounds,
                           refine=not no_refine, image_size=image_size)
    d = res.to_dict()
    d["rejected"] = rejected_detect + [dict(r.__dict__, stage="echigo") for r in res.rejected]
    d["points"] = len(Pw)
    d["lines"] = int(sum(len(f.lines) for f in fams))
    if output:
        from sightline.geometry import rotvec_from_matrix
        from sightline.io import write_camera

        best = res.refined if res.refined is not None else res
        model = res.camera_model(image_size).replace(fx=aspect * best.f, fy=best.f)
        # the rms of the model written: the refined one's (known points only, as res.rms) when refined
        rms = best.point_rms if res.refined is not None else res.rms
        write_camera(output, model, rms=float(rms),
                     per_view=[{"name": Path(source).name, "rvec": rotvec_from_matrix(best.cam_from_world.R).tolist(),
                                "tvec": best.cam_from_world.t.tolist()}],
                     extra={"method": "echigo1990", "echigo": d})
        d["output"] = output
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    e = res.euler_deg
    C = res.lens_center
    click.echo(f"Echigo ({res.rotation_method}): {d['lines']} lines, {len(Pw)} points, rms {res.rms:.4f} px")
    click.echo(f"  theta {e['theta']:.4f}°  phi {e['phi']:.4f}°  psi {e['psi']:.4f}°  f {res.f:.2f} px")
    click.echo(f"  lens center (world) {C[0]:.3f} {C[1]:.3f} {C[2]:.3f} mm   t_cam_world "
               + " ".join(f"{x:.3f}" for x in res.cam_from_world.t))
    if res.refined is not None:
        r = d["refined"]
        click.echo(f"  refined: theta {r['euler_deg']['theta']:.4f}°  phi {r['euler_deg']['phi']:.4f}°  "
                   f"psi {r['euler_deg']['psi']:.4f}°  f {r['f_px']:.2f} ± {r['std']['f']:.2f} px, "
                   f"rms {r['rms_px']:.4f} px")
    for r in d["rejected"]:
        click.echo(f"  rejected {r.get('line')} ({r.get('stage')}): {r.get('reason')}")
    if output:
        click.echo(f"wrote {output}", err=True)


@click.command("tsai")
@click.argument("points", type=click.Path(dir_okay=False))
@click.option("--sensor", "sensor_text", type=Numbers((4, 6), Number(min=0, min_open=True), "NCX,NFX,DX,DY[,DPX,DPY]"), required=True, help="NCX,NFX,DX,DY[,DPX,DPY] (sensor elements, mm).")
@click.option("--center", "center_text", type=Numbers(2, what="CX,CY"), required=True, help="Image center CX,CY in px (initial for --optimize full).")
@click.option("--sx", type=Number(min=0, max=100, min_open=True), default=1.0, show_default=True)
@click.option("--optimize", type=click.Choice(["none", "basic", "full"]), default="full", show_default=True)
@click.option("--coplanar/--noncoplanar", "coplanar", default=None, help="Default: coplanar when every zw is 0.")
@click.option("--json", "as_json", is_flag=True)
def tsai_cmd(points, sensor_text, center_text, sx, optimize, coplanar, as_json):
    """Tsai 1987 from Willson's point file (xw yw zw Xf Yf per line)."""
    from sightline.calibrate.tsai import TsaiSensor, calibrate_tsai
    from sightline.io.tsai_file import read_tsai_points

    vals = list(sensor_text)                        # 4 or 6 finite positive numbers (the option type)
    if len(vals) not in (4, 6):
        raise click.BadParameter(f"--sensor takes 4 or 6 numbers NCX,NFX,DX,DY[,DPX,DPY], got {len(vals)}")
    sensor = TsaiSensor(*vals)
    Pw, px = read_tsai_points(points)
    res = calibrate_tsai(Pw, px, sensor, _i3_pair(center_text, "--center"), sx, optimize=optimize, coplanar=coplanar)
    d = res.to_dict()
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    click.echo(f"Tsai {'coplanar' if res.coplanar else 'non-coplanar'}, optimize {optimize}: {len(Pw)} points, "
               f"rms {res.rms:.6f} px (mean {res.mean:.4f}, max {res.max:.4f})")
    for k in ("f", "kappa1", "Tx", "Ty", "Tz", "Rx", "Ry", "Rz", "Cx", "Cy", "sx"):
        click.echo(f"  {k:>6} = {d[k]:.10g}" + (f" ± {d['std'][k]:.2g}" if d["std"].get(k) else ""))


COMMANDS = (calibrate_lines, tsai_cmd)
