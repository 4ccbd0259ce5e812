"""``sightline demo``: render a synthetic chessboard set through a known camera, calibrate it, compare."""

from __future__ import annotations

import json
from pathlib import Path

import click

from sightline.cli._helpers import SEED, progress, write_calibration


@click.command()
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="sightline-demo", show_default=True,
              help="Folder for the images, the model and the plots.")
@click.option("--views", type=click.IntRange(3, 200), default=15, show_default=True)
@click.option("--seed", type=SEED, default=1, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def demo(out_dir, views, seed, as_json):
    """Render a synthetic chessboard set through a known camera, calibrate it, compare with the truth."""
    from sightline.calibrate import calibrate_camera
    from sightline.detect import detect_images
    from sightline.report.plots import write_calibration_report
    from sightline.synth import default_camera, default_target, render_dataset

    out = Path(out_dir)
    truth = default_camera()
    target = default_target()
    noise, blur = 0.5, 0.7
    if not as_json:
        click.echo(f"sightline demo: {views} views of a {target.cols}x{target.rows} chessboard "
                   f"({target.square:g} mm) through a known {truth.name} camera, noise {noise} grey levels, "
                   f"blur {blur} px", err=True)
    cb, stop = progress(views, "render")
    try:
        render_dataset(out / "images", truth, target, views, seed, noise=noise, blur=blur, progress=cb)
    finally:
        stop()
    paths = sorted((out / "images").glob("view_*.png"))
    cb, stop = progress(len(paths), "detect")
    try:
        obs = detect_images(paths, target, progress=cb)
    finally:
        stop()
    cal = calibrate_camera(obs, truth.name, fix=("k3",))
    cam_path = out / "camera.json"
    write_calibration(cam_path, cal, target)
    plots = write_calibration_report(cal, out / "report")
    rows = []
    for name in truth.param_names:
        if name in cal.fixed:
            continue
        t, e, s = truth.get(name), cal.model.get(name), cal.std[name]
        rows.append({"name": name, "true": t, "estimate": e, "std": s, "error_in_std": (e - t) / s if s else None})
    if as_json:
        click.echo(json.dumps({"rows": rows, "rms_px": cal.rms, "views_used": len(cal.view_names),
                               "rejected": [list(r) for r in cal.rejected], "camera": str(cam_path)}, indent=2))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{truth.name}: recovered vs true (rms {cal.rms:.3f} px, {len(cal.view_names)} views)")
    for col in ("parameter", "true", "recovered", "std", "error / std"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r["name"], f"{r['true']:.5g}", f"{r['estimate']:.5g}", f"{r['std']:.2g}",
                      f"{r['error_in_std']:+.2f}" if r["error_in_std"] is not None else "-")
    Console(highlight=False).print(table)
    click.echo(f"model: {cam_path}\nplots: {', '.join(str(p) for p in plots)}")


COMMANDS = (demo,)
