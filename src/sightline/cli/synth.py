"""``sightline synth``: render synthetic images with exact ground truth (``checkerboard``, ``fringe``)."""

from __future__ import annotations

from pathlib import Path

import click

from sightline.cli._helpers import SEED, Number, Size, progress, write_rig, wxh


@click.group()
def synth():
    """Render synthetic images with exact ground truth."""


@synth.command("checkerboard")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True)
@click.option("--views", type=click.IntRange(1, 10000), default=15, show_default=True)
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--noise", type=Number(0, 255), default=0.5, show_default=True, help="Noise std, grey levels of 255.")
@click.option("--blur", type=Number(0, 100), default=0.7, show_default=True, help="Gaussian blur std, px.")
@click.option("--target", "target_spec", default="checkerboard:9x6:30", show_default=True)
@click.option("--model", "model_path", type=click.Path(), default=None, help="Camera JSON to render through.")
@click.option("--supersample", type=click.IntRange(1, 16), default=4, show_default=True)
def synth_checkerboard(out_dir, views, seed, noise, blur, target_spec, model_path, supersample):
    """Render DIR/view_NNN.png and DIR/truth.json (camera model and every pose)."""
    from sightline.io import read_camera
    from sightline.synth import default_camera, render_dataset
    from sightline.targets import parse_target

    target = parse_target(target_spec)
    if not hasattr(target, "extent"):               # e.g. a 3D line grid: not a planar board to render
        from sightline.errors import TargetSpecError

        raise TargetSpecError(f"--target: synth checkerboard renders planar boards (checkerboard, dots, "
                              f"concentric), got {target_spec!r}")
    model = read_camera(model_path).model if model_path else default_camera()
    cb, stop = progress(views, "render")
    try:
        path = render_dataset(Path(out_dir), model, target, views, seed, noise=noise, blur=blur,
                              supersample=supersample, progress=cb)
    finally:
        stop()
    click.echo(f"wrote {views} images and {path}", err=True)


@synth.command("fringe")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True)
@click.option("--scene", type=click.Choice(["plane", "sphere", "step", "dots"]), default="step",
              show_default=True)
@click.option("--camera-size", type=Size(16, 4096), default="640x512", show_default=True)
@click.option("--projector", "psize", type=Size(16, 4096), default="1280x800", show_default=True)
@click.option("--noise", type=Number(0, 255), default=1.0, show_default=True)
@click.option("--blur", type=Number(0, 100), default=0.8, show_default=True)
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--gamma", type=Number(0, 10, min_open=True), default=1.0, show_default=True,
              help="Projector response exponent (pattern^gamma; 1: linear).")
def synth_fringe(out_dir, scene, camera_size, psize, noise, blur, seed, gamma):
    """Render a fringe capture of the stand-in four-camera unit: OUT/rig.json, OUT/capture/…, truth."""
    from pathlib import Path

    from sightline.targets.fringe_patterns import PatternSet
    from sightline.io.capture import write_capture
    from sightline.synth import fringe as sf
    from sightline.targets import DotGrid

    cw, ch = wxh(camera_size)
    pw, ph = wxh(psize)
    unit = sf.demo_unit((cw, ch), (pw, ph))
    scenes = {"plane": sf.plane_scene, "sphere": lambda: sf.sphere_scene(8.0), "step": sf.step_scene,
              "dots": lambda: sf.dot_grid_scene(DotGrid(21, 21, 1.0, 0.5))}
    ps = PatternSet(pw, ph)
    r = sf.render_fringe(unit, scenes[scene](), ps, noise=noise, blur=blur, seed=seed, gamma=gamma)
    out = Path(out_dir)
    write_rig(out / "rig.json", unit.names, unit.cameras)
    write_rig(out / "rig-truth.json", unit.names, unit.cameras, unit.projector)
    write_capture(out / "capture", dict(zip(unit.names, r.images)), ps.to_dict())
    click.echo(f"wrote {out}/rig.json, {out}/rig-truth.json (with projector) and {out}/capture/")


COMMANDS = (synth,)
