"""Verbs on the quality of a calibration: ``sightline uncertainty``, ``sightline diff`` and
``sightline next-view``, and the
``calibrate --cross-validate`` / ``--report`` cross-validation (:func:`cross_validation_result`, called from
``calibrate``).

Heavy imports happen inside the commands (``sightline --help`` stays fast).
"""

from __future__ import annotations

import json

import click


#: options that several verbs of this group share
_json_option = click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
_grid_option = click.option("--grid", "grid_text", default="16x12", show_default=True,
                            help="Cells over the image, WxH.")


def _plot_option(what: str):
    """The ``--plot PATH`` option of a verb that draws ``what`` as a heat map over the image."""
    return click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
                        help=f"Write a PNG heat map of {what} here.")


def _grid(text: str):
    from sightline.errors import SightlineError

    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise SightlineError(f"--grid takes WxH cells, e.g. 16x12, got {text!r}") from None
    if w < 1 or h < 1 or w * h > 100000:
        raise SightlineError(f"--grid cells must be between 1 and 100000 in all, got {text!r}")
    return w, h


def _distance(text):
    """None (infinity) for 'inf', else a float; <= 0 is refused by the library with a named error."""
    if text is None or str(text).lower() in ("inf", "infinity"):
        return None
    from sightline.calibrate.uncertainty import UncertaintyInputError

    try:
        d = float(text)
    except ValueError:
        raise UncertaintyInputError(f"--distance takes a range in target units (e.g. 1000) or inf, got {text!r}") \
            from None
    if not d > 0:
        raise UncertaintyInputError(f"--distance must be > 0 (target units, e.g. mm), got {text}")
    return d


def _noise(text, solve):
    """The pixel noise for the covariance: 'fit' (σ̂), 'measured' (model-free, from the file) or a number."""
    from sightline.calibrate.uncertainty import MissingCovarianceError

    t = str(text).lower()
    if t == "fit":
        return None
    if t == "measured":
        if solve.noise_px is None:
            raise MissingCovarianceError("the camera file holds no measured pixel noise (noise_px); use --noise fit "
                                         "or a number of px")
        return solve.noise_px
    return _noise_px(text, "fit, measured or a number of px")


def _noise_px(text, takes="a number of px") -> float:
    """A positive ``--noise`` in px; ``takes`` says what the option accepts in the error message."""
    from sightline.calibrate.uncertainty import UncertaintyInputError

    try:
        v = float(text)
    except ValueError:
        raise UncertaintyInputError(f"--noise takes {takes}, got {text!r}") from None
    if not 0 < v <= 1e6:                            # a million px: beyond any image (its square overflows later)
        raise UncertaintyInputError(f"--noise must be a number in (0, 1e6] px, got {text}")
    return v


def cross_validation_result(obs, cal, model_name, fix, free, loss, loss_scale):
    """Run :func:`sightline.calibrate.crossval.cross_validate` for ``calibrate --cross-validate`` / ``--report``.

    Parameters
    ----------
    obs : Observations
    cal : CameraCalibration on all views
    model_name, fix, free, loss, loss_scale : the calibration settings

    Returns
    -------
    CrossValidation
        ``.to_dict()`` is the ``cross_validation`` JSON entry.
    """
    from sightline.calibrate.crossval import cross_validate

    return cross_validate(obs, model_name, fix=fix, free=free, loss=loss, loss_scale=loss_scale, full=cal)


def format_cross_validation(d: dict) -> str:
    """One or two lines for the terminal.

    Parameters
    ----------
    d : dict, ``CrossValidation.to_dict()``

    Returns
    -------
    str
    """
    lines = [f"cross-validation: {d['verdict']} — {d['reason']}"]
    for w in d.get("warnings", []):
        lines.append(f"  warning: {w}")
    return "\n".join(lines)



@click.command("uncertainty")
@click.argument("camera", type=click.Path(dir_okay=False))
@click.option("--distance", default=None,
              help="Range of the projected points along their rays, target units (mm); default: infinity.")
@_grid_option
@click.option("--how", type=click.Choice(["worst", "rms"]), default="worst", show_default=True,
              help="worst: std in the worst direction; rms: sqrt of half the 2x2 covariance's trace.")
@click.option("--noise", "noise_text", default="fit", show_default=True,
              help="Pixel noise to scale the covariance with: fit (the fit's sigma), measured (model-free, "
                   "kept in the camera file) or a number of px.")
@_plot_option("the projection std")
@_json_option
def uncertainty(camera, distance, grid_text, how, noise_text, plot_path, as_json):
    """Projection uncertainty of CAMERA.json over the image: the std (px) of where a point fixed
    relative to the calibration boards projects, from the covariance of intrinsics and poses."""
    from sightline.calibrate.uncertainty import projection_uncertainty, solve_covariance
    from sightline.io import read_camera

    d = _distance(distance)
    grid = _grid(grid_text)
    solve = solve_covariance(read_camera(camera))
    std, stats = projection_uncertainty(solve, d, grid, how=how, sigma=_noise(noise_text, solve))
    out = {"camera": camera, "model": solve.model.name, **stats, "views": solve.n_views,
           "noise": str(noise_text).lower()}
    if plot_path:
        from sightline.report.quality_plots import write_heatmap

        where = "infinity" if d is None else f"{d:g}"
        write_heatmap(plot_path, std, solve.model.image_size,
                      f"{solve.model.name}: projection std ({how}) at distance {where}, "
                      f"noise {stats['sigma_px']:.3g} px", "std (px)")
        out["plot"] = plot_path
    if as_json:
        out["std_px"] = std.tolist()
        click.echo(json.dumps(out, indent=2))
        return
    where = "infinity" if d is None else f"{d:g}"
    click.echo(f"{solve.model.name}: projection uncertainty at distance {where} ({how}, noise "
               f"{stats['sigma_px']:.3g} px, {grid[0]}x{grid[1]} cells): median {stats['median_px']:.3g} px, "
               f"95th percentile {stats['p95_px']:.3g} px, max {stats['max_px']:.3g} px")
    if plot_path:
        click.echo(f"wrote {plot_path}", err=True)

@click.command("diff")
@click.argument("camera_a", type=click.Path(dir_okay=False))
@click.argument("camera_b", type=click.Path(dir_okay=False))
@click.option("--distance", default=None,
              help="Range of the compared points, target units (mm); default: infinity (rotation-only fit).")
@_grid_option
@click.option("--noise", "noise_text", default=None,
              help="Pixel noise for the expected difference, px (default: each file's measured noise, else "
                   "its fit's sigma).")
@_plot_option("|difference|")
@_json_option
def diff_cmd(camera_a, camera_b, distance, grid_text, noise_text, plot_path, as_json):
    """Difference of two calibrations of one camera over the image (drift of a deployed camera),
    after the rotation (and translation at a finite distance) that best aligns them, against what
    their covariances predict."""
    from sightline.calibrate.crossval import diff
    from sightline.io import read_camera

    d = _distance(distance)
    grid = _grid(grid_text)
    noise = None if noise_text is None else _noise_px(noise_text)
    a, b = read_camera(camera_a), read_camera(camera_b)
    r = diff(a, b, d, grid, noise_px=noise)
    out = {"a": camera_a, "b": camera_b, **r.to_dict()}
    if plot_path:
        from sightline.report.quality_plots import write_heatmap

        where = "infinity" if d is None else f"{d:g}"
        write_heatmap(plot_path, r.diff, a.model.image_size,
                      f"|{a.model.name} A − {b.model.name} B| at distance {where}: rms {r.diff_rms_px:.3g} px",
                      "difference (px)")
        out["plot"] = plot_path
    if as_json:
        click.echo(json.dumps(out, indent=2))
        return
    line = f"difference: rms {r.diff_rms_px:.3g} px, max {out['diff_max_px']:.3g} px"
    if r.expected_rms_px is not None:
        line += (f"; the covariances predict {r.expected_rms_px:.3g} px (ratio {r.ratio:.2f}, p = "
                 f"{r.p_value:.2g})")
    else:
        line += " (no covariance in the files: no prediction)"
    click.echo(line + f"; aligning rotation {out['rotation_deg']:.3g} deg")
    if plot_path:
        click.echo(f"wrote {plot_path}", err=True)

@click.command("next-view")
@click.argument("camera", type=click.Path(dir_okay=False))
@click.argument("observations", type=click.Path(dir_okay=False))
@click.option("-n", "--views", "n_views", type=click.IntRange(1, 20), default=3, show_default=True,
              help="How many board placements to suggest.")
@click.option("--distance", default=None,
              help="Range of the points of the uncertainty, target units (mm); default: infinity.")
@_json_option
def next_view(camera, observations, n_views, distance, as_json):
    """Board placements (where in the image, which tilt, which distance) that most lower the worst
    projection uncertainty of CAMERA.json, simulated through its solve; OBSERVATIONS.json is what it
    was calibrated from (the board, and a check that the two belong together)."""
    from sightline.calibrate.crossval import CalibrationMismatchError
    from sightline.calibrate.nextview import next_views
    from sightline.io import read_camera, read_observations

    d = _distance(distance)
    cf = read_camera(camera)
    obs = read_observations(observations)
    if tuple(obs.image_size) != tuple(cf.model.image_size):
        raise CalibrationMismatchError(f"{observations} is of {obs.image_size[0]}x{obs.image_size[1]} images but "
                                       f"{camera} of {cf.model.image_size[0]}x{cf.model.image_size[1]}")
    names = {v.name for v in obs.views}
    missing = [v.name for v in cf.views if v.name not in names]
    if missing:
        raise CalibrationMismatchError(f"{camera} was calibrated from views not in {observations} (e.g. "
                                       f"{missing[0]!r}); give the observations it was calibrated from")
    tgt = cf.extra.get("target")
    if isinstance(tgt, dict) and tgt != obs.target.to_dict():
        raise CalibrationMismatchError(f"{camera} was calibrated with target {tgt} but {observations} has "
                                       f"{obs.target.to_dict()}")
    current, sug = next_views(cf, obs.target, n_views, d)
    out = {"camera": camera, "distance": d, "current_max_px": current[0], "current_median_px": current[1],
           "suggestions": [s.to_dict() for s in sug]}
    if as_json:
        click.echo(json.dumps(out, indent=2))
        return
    w, h = cf.model.image_size
    click.echo(f"worst projection std now {current[0]:.3g} px (median {current[1]:.3g} px); capture next:")
    for i, s in enumerate(sug, 1):
        c = s.candidate
        again = any(o.candidate is c for o in sug[:i - 1])
        where = f"board centre at ({c.pixel[0]:.0f}, {c.pixel[1]:.0f}) px of {w}x{h}"
        tilt = ("facing the camera" if c.tilt_deg == 0
                else f"tilted {c.tilt_deg:g} deg about axis {c.axis_deg:g} deg")
        click.echo(f"  {i}. {where}, {tilt}, at depth {c.depth:.0f}{' (the same placement again)' if again else ''}"
                   f" -> worst {s.max_px:.3g} px, median {s.median_px:.3g} px")


#: the commands of this group (added to the ``sightline`` group by :mod:`sightline.cli`)
COMMANDS = [uncertainty, diff_cmd, next_view]
