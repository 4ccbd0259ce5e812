"""``sightline <verb>``: the command line (CLI.md is the contract).

Thin: parses arguments, calls the library, prints and writes. Heavy imports (numpy, OpenCV,
matplotlib) happen inside the verbs so ``--help`` stays fast. Bad input raises a
:class:`sightline.errors.SightlineError`, which :func:`main` turns into one ``error: …`` line on
stderr and exit code 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from sightline import __version__

EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 1


class _State:
    debug = False


def _err_console():
    from rich.console import Console

    return Console(stderr=True, highlight=False)


def _warn(msg: str):
    click.echo(f"warning: {msg}", err=True)


def _progress(total: int, label: str):
    """A progress callback ``cb(done, total[, name])`` drawing a bar on stderr when stderr is a terminal."""
    if not sys.stderr.isatty() or total <= 1:
        return None, (lambda: None)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    prog = Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TextColumn("{task.description}"), console=_err_console(), transient=True)
    prog.start()
    task = prog.add_task("", total=total)

    def cb(done, n, name=""):
        prog.update(task, completed=done, description=str(name))

    return cb, prog.stop


def _make_output_dir(path) -> Path:
    """Create an output folder now (so an unwritable place fails before any work): ``OutputWriteError``."""
    from sightline.errors import OutputWriteError

    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputWriteError(f"cannot create folder {p}: {exc.strerror or exc}") from None
    return p


def _parse_list(text: str | None) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()] if text else []


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="sightline")
@click.option("--debug", is_flag=True, help="Show tracebacks instead of one-line errors.")
def cli(debug):
    """Geometric calibration of cameras, projectors and line-laser sensors, and 3D measurement."""
    _State.debug = debug


# ---------------------------------------------------------------------------------------- demo
@cli.command()
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="sightline-demo", show_default=True,
              help="Folder for the images, the model and the plots.")
@click.option("--views", type=click.IntRange(3, 200), default=15, show_default=True)
@click.option("--seed", type=int, default=1, show_default=True)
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
    cb, stop = _progress(views, "render")
    try:
        render_dataset(out / "images", truth, target, views, seed, noise=noise, blur=blur, progress=cb)
    finally:
        stop()
    paths = sorted((out / "images").glob("view_*.png"))
    cb, stop = _progress(len(paths), "detect")
    try:
        obs = detect_images(paths, target, progress=cb)
    finally:
        stop()
    cal = calibrate_camera(obs, truth.name, fix=("k3",))
    cam_path = out / "camera.json"
    from sightline.io.results import write_calibration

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


# ---------------------------------------------------------------------------------------- synth
@cli.group()
def synth():
    """Render synthetic images with exact ground truth."""


@synth.command("checkerboard")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True)
@click.option("--views", type=click.IntRange(1, 10000), default=15, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--noise", type=click.FloatRange(0), default=0.5, show_default=True, help="Noise std, grey levels of 255.")
@click.option("--blur", type=click.FloatRange(0), default=0.7, show_default=True, help="Gaussian blur std, px.")
@click.option("--target", "target_spec", default="checkerboard:9x6:30", show_default=True)
@click.option("--model", "model_path", type=click.Path(), default=None, help="Camera JSON to render through.")
@click.option("--supersample", type=click.IntRange(1, 16), default=4, show_default=True)
def synth_checkerboard(out_dir, views, seed, noise, blur, target_spec, model_path, supersample):
    """Render DIR/view_NNN.png and DIR/truth.json (camera model and every pose)."""
    from sightline.io import read_camera
    from sightline.synth import default_camera, render_dataset
    from sightline.targets import parse_target

    target = parse_target(target_spec)
    model = read_camera(model_path).model if model_path else default_camera()
    cb, stop = _progress(views, "render")
    try:
        path = render_dataset(Path(out_dir), model, target, views, seed, noise=noise, blur=blur,
                              supersample=supersample, progress=cb)
    finally:
        stop()
    click.echo(f"wrote {views} images and {path}", err=True)


# ---------------------------------------------------------------------------------------- detect
def _detect(images, target, refine):
    from sightline.detect import detect_images

    cb, stop = _progress(len(images), "detect")
    try:
        obs = detect_images([Path(p) for p in images], target, refine=refine, progress=cb)
    finally:
        stop()
    for name, reason in obs.rejected:
        _warn(f"{name}: {reason}; skipped")
    return obs


@cli.command()
@click.argument("images", nargs=-1, required=True)
@click.option("--target", "target_spec", required=True, help="Target spec, e.g. checkerboard:9x6:30.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="Observations JSON.")
@click.option("--refine", type=click.Choice(["sightline", "opencv", "none"]), default="sightline", show_default=True,
              help="Sub-pixel corner refinement.")
@click.option("--json", "as_json", is_flag=True)
def detect(images, target_spec, output, refine, as_json):
    """Find the target in IMAGES and write the observations."""
    from sightline.io import write_observations
    from sightline.targets import parse_target

    target = parse_target(target_spec)
    obs = _detect(images, target, refine)
    write_observations(output, obs)
    summary = {"observations": output, "views": len(obs.views), "features": sum(len(v) for v in obs.views),
               "rejected": [{"name": n, "reason": r} for n, r in obs.rejected]}
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        click.echo(f"{len(obs.views)} views, {summary['features']} features -> {output}", err=True)


# ---------------------------------------------------------------------------------------- calibrate
@cli.command()
@click.argument("inputs", nargs=-1, required=True)
@click.option("--target", "target_spec", default=None, help="Target spec (not needed with an observations file).")
@click.option("--model", "model_name", default="opencv5", show_default=True,
              help="Camera model: pinhole, radial1, radial2, radtan4, opencv5, opencv8.")
@click.option("--fix", "fix", default="", help="Comma-separated parameters to hold fixed, e.g. k3 or k3,p1,p2.")
@click.option("--free", "free", default="", help="Model defaults to release, e.g. skew.")
@click.option("--loss", type=click.Choice(["linear", "huber", "cauchy", "soft_l1"]), default="linear", show_default=True)
@click.option("--loss-scale", type=click.FloatRange(min=0, min_open=True), default=1.0, show_default=True,
              help="Robust loss scale, px.")
@click.option("--refine", type=click.Choice(["sightline", "opencv", "none"]), default="sightline", show_default=True)
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="Camera JSON to write.")
@click.option("--report", "report_dir", type=click.Path(file_okay=False), default=None, help="Write PNG plots here.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
@click.option("--strategy", type=click.Choice(["stepwise", "paper", "joint"]), default=None,
              help="With --model scheimpflug: paper 003's stepwise solves then all but the principal point "
                   "(stepwise, default), the paper's steps only (paper), or one joint solve.")
@click.option("--tilt-guess-deg", nargs=2, type=float, default=(0.0, 0.0), show_default=True,
              help="With --model scheimpflug: data-sheet sensor tilt alpha_s beta_s, degrees.")
def calibrate(inputs, target_spec, model_name, fix, free, loss, loss_scale, refine, output, report_dir, as_json,
              strategy=None, tilt_guess_deg=(0.0, 0.0)):
    """Calibrate a camera from IMAGES... or one OBSERVATIONS.json."""
    from sightline.calibrate import calibrate_camera
    from sightline.errors import SightlineError
    from sightline.models import get_spec
    from sightline.targets import parse_target

    get_spec(model_name)
    if report_dir:                                  # fail before the work, not after the camera file is written
        _make_output_dir(report_dir)
    if len(inputs) > 1 and any(p.lower().endswith(".json") for p in inputs):
        raise SightlineError("calibrate takes one observations file (.json) or images, not several files with "
                             "a .json among them; merge the observations with 'sightline detect' over all images")
    if len(inputs) == 1 and inputs[0].lower().endswith(".json"):
        from sightline.io import read_observations

        obs = read_observations(inputs[0])
        if target_spec:
            t = parse_target(target_spec)
            if t.to_dict() != obs.target.to_dict():
                raise SightlineError(f"--target {target_spec} differs from the observation file's target "
                                     f"{obs.target.spec()}; drop --target or use matching observations")
        for name, reason in obs.rejected:
            _warn(f"{name}: {reason}; skipped")
    else:
        if not target_spec:
            raise SightlineError("--target is required when calibrating from images (e.g. --target checkerboard:9x6:30)")
        obs = _detect(inputs, parse_target(target_spec), refine)
    if model_name == "scheimpflug":                 # paper 003's strategies (sightline.verbs.scheimpflug)
        from sightline.verbs.scheimpflug import calibrate_scheimpflug_verb

        ignored = [o for o, given in (("--fix", fix), ("--free", free), ("--loss", loss != "linear"),
                                      ("--report", report_dir)) if given]
        if ignored:                                 # the strategies choose their own steps: say so, don't ignore
            raise SightlineError(f"{', '.join(ignored)} {'does' if len(ignored) == 1 else 'do'} not apply to --model "
                                 "scheimpflug (its --strategy "
                                 "sets which parameters each step frees); drop them")

        return calibrate_scheimpflug_verb(obs, strategy, tilt_guess_deg, output, as_json)
    if strategy is not None:
        raise SightlineError("--strategy applies to --model scheimpflug only")
    if tuple(tilt_guess_deg) != (0.0, 0.0):
        raise SightlineError("--tilt-guess-deg applies to --model scheimpflug only")
    cal = calibrate_camera(obs, model_name, fix=_parse_list(fix), free=_parse_list(free), loss=loss,
                           loss_scale=loss_scale)
    for name, reason in cal.rejected:
        if (name, reason) not in obs.rejected:
            _warn(f"{name}: {reason}; skipped")
    from sightline.io.results import write_calibration

    write_calibration(output, cal, obs.target)
    plots = []
    if report_dir:
        from sightline.report.plots import write_calibration_report

        plots = [str(p) for p in write_calibration_report(cal, report_dir)]
    if as_json:
        d = cal.to_dict()
        d["output"] = output
        d["report"] = plots
        click.echo(json.dumps(d, indent=2))
        return
    click.echo(f"{cal.model.name}: rms {cal.rms:.4f} px over {len(cal.view_names)} views"
               f" ({len(cal.rejected)} rejected)")
    for name in cal.model.param_names:
        if name in cal.fixed:
            click.echo(f"  {name:>5} = {cal.model.get(name):.6g}  (fixed)")
        else:
            click.echo(f"  {name:>5} = {cal.model.get(name):.6g} ± {cal.std[name]:.2g}")
    click.echo(f"wrote {output}" + (f" and {len(plots)} plots in {report_dir}" if plots else ""), err=True)


# ---------------------------------------------------------------------------------------- export
@cli.command()
@click.argument("camera", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["opencv-yaml", "ros", "colmap"]), required=True)
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True)
def export(camera, fmt, output):
    """Export a camera JSON to a format other tools read."""
    from sightline.io import export_camera, read_camera

    export_camera(read_camera(camera).model, fmt, output)
    click.echo(f"wrote {output} ({fmt})", err=True)


# ---------------------------------------------------------------------------------------- reproduce
@cli.command("reproduce")
@click.argument("experiment")
@click.option("--trials", type=click.IntRange(1, 100000), default=100, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, help="Also write the result here.")
def reproduce_cmd(experiment, trials, seed, json_out):
    """Re-run a paper's experiment and print its table beside the paper's figures.

    EXPERIMENT: echigo, tomasi-zhang, liu, scheimpflug or fringe. --trials is the number of Monte
    Carlo trials for echigo; liu runs at most 3 simulations (it prints how many); tomasi-zhang,
    scheimpflug and fringe run one simulated session and ignore it."""
    from sightline.experiments import get_experiment

    run, mod = get_experiment(experiment)
    cb, stop = _progress(trials * 3, f"reproduce {experiment}")
    try:
        result = run(trials=trials, seed=seed, progress=cb)
    finally:
        stop()
    d = result.to_dict()
    if hasattr(mod, "format_table"):
        click.echo(mod.format_table(result))
    choices = d.get("setup", {}).get("choices", {})
    if choices:
        click.echo("choices the paper leaves open:")
        for k, v in choices.items():
            click.echo(f"  {k}: {v}")
    if json_out:
        from sightline.io import atomic_write_json, provenance

        d["provenance"] = provenance()
        atomic_write_json(json_out, d)
        click.echo(f"wrote {json_out}", err=True)




# ---------------------------------------------------------------------------------------- more verbs
def _register_verbs():
    from sightline.verbs import register_all

    register_all(cli)


_register_verbs()


# ---------------------------------------------------------------------------------------- main
def main(argv=None) -> int:
    """Entry point of the ``sightline`` console script."""
    from sightline.errors import SightlineError

    try:
        cli.main(args=argv, prog_name="sightline", standalone_mode=False)
        return 0
    except click.exceptions.Exit as e:
        return e.exit_code
    except click.exceptions.Abort:
        click.echo("error: aborted", err=True)
        return EXIT_BAD_INPUT
    except click.UsageError as e:
        hint = f" (see '{e.ctx.command_path} --help')" if e.ctx else ""
        click.echo(f"error: {e.format_message()}{hint}", err=True)
        return EXIT_BAD_INPUT
    except click.ClickException as e:
        click.echo(f"error: {e.format_message()}", err=True)
        return EXIT_BAD_INPUT
    except SightlineError as e:
        if _State.debug:
            raise
        click.echo(f"error: {e}", err=True)
        return EXIT_BAD_INPUT
    except OSError as e:  # a file or folder that cannot be read or written (e.g. -o /proc/x.json): bad input
        if _State.debug:
            raise
        where = f"{e.filename}: " if e.filename else ""
        click.echo(f"error: {where}{e.strerror or e}", err=True)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        click.echo("error: interrupted", err=True)
        return 130
    except Exception as e:  # an internal error: still one line unless --debug
        if _State.debug:
            raise
        click.echo(f"error: internal error: {type(e).__name__}: {e} (rerun with --debug for a traceback; "
                   "please report it)", err=True)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
