"""Lens verbs: ``undistort`` (any camera model) and ``rectify`` (a stereo pair).

Both read the camera(s) through :func:`sightline.io.read_camera` / :func:`sightline.measure.rectify.read_stereo`
and resample with the model's own projection (:mod:`sightline.measure.rectify`).
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from sightline.cli._helpers import Number, output_dir, warn


def _read_image(path):
    """The image as stored (grey or colour, 8 or 16 bit); ImageReadError if missing or corrupt."""
    import cv2

    from sightline.detect.each import REASON_FOLDER, REASON_MISSING, REASON_UNREADABLE, _quiet_opencv
    from sightline.errors import ImageReadError
    from sightline.io.quiet import decode_image_file

    p = Path(path)
    if p.is_dir():
        raise ImageReadError(f"{p}: {REASON_FOLDER}")
    if not p.is_file():
        raise ImageReadError(f"{p}: {REASON_MISSING}")
    img = decode_image_file(p, cv2.IMREAD_UNCHANGED, _quiet_opencv)
    if img is None or img.size == 0:
        raise ImageReadError(f"{p}: {REASON_UNREADABLE}")
    return img


def _write_image(path, img):
    import cv2

    from sightline.io import atomic_write_bytes

    ok, buf = cv2.imencode(Path(path).suffix or ".png", img)
    if not ok:
        from sightline.errors import OutputWriteError

        raise OutputWriteError(f"cannot encode {path}")
    atomic_write_bytes(path, buf.tobytes())


def _fit(img, size, what):
    from sightline.errors import SightlineError

    if img.shape[1] != size[0] or img.shape[0] != size[1]:
        raise SightlineError(f"{what} is {img.shape[1]}x{img.shape[0]}, the camera {size[0]}x{size[1]}")


def _view_options(alpha_like: str, field_of: str):
    """The ``--out``, ``--alpha``, ``--fov`` and ``--json`` options of ``undistort`` and ``rectify``.

    Parameters
    ----------
    alpha_like : str
        The OpenCV function whose free scaling ``--alpha`` follows (named in its help).
    field_of : str
        What ``--fov`` bounds (named in its help).

    Returns
    -------
    callable
        A decorator adding the four options, in that order, to a click command.
    """
    options = [
        click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True,
                     help="Folder for the images."),
        click.option("--alpha", type=Number(0, 1), default=0.0, show_default=True,
                     help=f"Free scaling: 0 keeps only valid pixels, 1 every source pixel ({alpha_like})."),
        click.option("--fov", "fov_deg", type=Number(0, 180, min_open=True, max_open=True), default=None,
                     help=f"Widest field (degrees) of {field_of}, for wide lenses (default 120)."),
        click.option("--json", "as_json", is_flag=True),
    ]

    def add(command):
        for option in reversed(options):
            command = option(command)
        return command

    return add


@click.command()
@click.argument("camera", type=click.Path(dir_okay=False))
@click.argument("images", nargs=-1, required=True)
@_view_options("cv2.getOptimalNewCameraMatrix", "the ideal pinhole image")
def undistort(camera, images, out_dir, alpha, fov_deg, as_json):
    """Undistort IMAGES of CAMERA onto an ideal pinhole (any model; writes OUT/NAME and OUT/camera_undistorted.json)."""
    from sightline.io import read_camera, write_camera
    from sightline.measure.rectify import undistortion

    model = read_camera(camera).model
    with output_dir(out_dir) as out:                # all or nothing: a bad image leaves no output
        u = undistortion(model, alpha, fov_deg=fov_deg)
        written = []
        for p in images:
            img = _read_image(p)
            _fit(img, model.image_size, p)
            dst = out / Path(p).name
            _write_image(dst, u.apply(img))
            written.append(str(dst))
        write_camera(out / "camera_undistorted.json", u.pinhole_model(),
                     extra={"undistorted_from": {"camera": str(camera), "model": model.name, "alpha": alpha,
                                                 "fov_deg": fov_deg}})
    K = u.K
    if as_json:
        click.echo(json.dumps({"images": written, "K": K.tolist(), "camera": str(out / "camera_undistorted.json")},
                              indent=2))
    else:
        click.echo(f"{len(written)} image(s) undistorted -> {out} (fx' {K[0, 0]:.2f}, fy' {K[1, 1]:.2f}, "
                   f"cx' {K[0, 2]:.2f}, cy' {K[1, 2]:.2f})", err=True)


@click.command()
@click.argument("stereo", type=click.Path(dir_okay=False))
@click.argument("left", type=click.Path(dir_okay=False))
@click.argument("right", type=click.Path(dir_okay=False))
@_view_options("cv2.stereoRectify", "the rectified images")
def rectify(stereo, left, right, out_dir, alpha, fov_deg, as_json):
    """Rectify a stereo pair LEFT RIGHT with STEREO.json (devices + poses) so rows correspond."""
    from sightline.io import atomic_write_json
    from sightline.measure.rectify import read_stereo, stereo_rectify

    lm, rm, right_from_left, names = read_stereo(stereo)
    with output_dir(out_dir) as out:                # all or nothing: a bad image leaves no output
        li, ri = _read_image(left), _read_image(right)
        _fit(li, lm.image_size, left)
        _fit(ri, rm.image_size, right)
        rect = stereo_rectify(lm, rm, right_from_left, alpha, fov_deg=fov_deg)
        lo, ro = rect.apply(li, ri)
        dl, dr = out / Path(left).name, out / Path(right).name
        if dl == dr:
            dl, dr = out / f"left_{Path(left).name}", out / f"right_{Path(right).name}"
            warn(f"both images are named {Path(left).name}; writing {dl.name} and {dr.name}")
        _write_image(dl, lo)
        _write_image(dr, ro)
        info = {"devices": list(names), "route": rect.route, "R1": rect.R1.tolist(), "R2": rect.R2.tolist(),
                "P1": rect.P1.tolist(), "P2": rect.P2.tolist(), "Q": rect.Q.tolist(), "alpha": alpha}
        atomic_write_json(out / "rectification.json", info)
    if as_json:
        click.echo(json.dumps({"left": str(dl), "right": str(dr), **info}, indent=2))
    else:
        click.echo(f"rectified ({rect.route}) -> {dl}, {dr}; baseline {abs(rect.P2[0, 3] / rect.P2[0, 0]):.3f}", err=True)


COMMANDS = (undistort, rectify)
