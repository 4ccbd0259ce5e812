"""Residual plots of a camera calibration (PNG, matplotlib's Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sightline.geometry.arrays import checked, has

#: what the plots read of a :class:`sightline.calibrate.CameraCalibration` (duck-typed)
_CALIBRATION = has("model", "pixels", "residuals", "view_index", "view_names", "per_view_rms", "rms",
                  what="camera calibration (sightline.calibrate.CameraCalibration)")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path):
    import io

    from sightline.io.atomic import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write_bytes(path, buf.getvalue())


@checked(ax=has("bar", "axhline", what="matplotlib Axes"), cal=_CALIBRATION)
def per_view_rms_bars(ax, cal) -> None:
    """Draw each view's rms as a bar, the overall rms as a line, with view names below and a legend.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axes to draw on (per_view_rms.png here, the HTML report's per-view figure).
    cal : sightline.calibrate.CameraCalibration
        Its ``view_names``, ``per_view_rms`` and ``rms``.
    """
    x = np.arange(len(cal.view_names))
    ax.bar(x, cal.per_view_rms, color="tab:blue")
    ax.axhline(cal.rms, color="tab:red", lw=1, label=f"overall {cal.rms:.3f} px")
    ax.set_xticks(x)
    ax.set_xticklabels(cal.view_names, rotation=70, fontsize=7)
    ax.set_ylabel("rms (px)")
    ax.legend()


@checked(fig=has("colorbar", what="matplotlib Figure"), ax=has("quiver", what="matplotlib Axes"), cal=_CALIBRATION)
def residual_quiver(fig, ax, cal) -> float:
    """Draw the residuals as arrows at their pixels over the image area, scaled so the 95th percentile is 5 % of
    the image width, coloured by ``|residual|`` with a colour bar.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure of ``ax`` (for the colour bar).
    ax : matplotlib.axes.Axes
        The axes to draw on (image coordinates, v downwards).
    cal : sightline.calibrate.CameraCalibration
        Its ``pixels``, ``residuals`` and ``model.image_size``.

    Returns
    -------
    float
        The arrow length per pixel of residual.
    """
    w, h = cal.model.image_size
    res = cal.residuals
    mag = np.hypot(res[:, 0], res[:, 1])
    scale = 0.05 * w / max(float(np.nanpercentile(mag, 95)), 1e-6)
    q = ax.quiver(cal.pixels[:, 0], cal.pixels[:, 1], res[:, 0] * scale, res[:, 1] * scale, mag,
                  angles="xy", scale_units="xy", scale=1, cmap="viridis", width=0.003)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    fig.colorbar(q, ax=ax, label="|residual| (px)", fraction=0.035)
    return scale


@checked(cal=_CALIBRATION, out_dir="path")
def write_calibration_report(cal, out_dir) -> list[Path]:
    """Write residual_scatter.png, per_view_rms.png and residual_vectors.png into ``out_dir``.

    Parameters
    ----------
    cal : sightline.calibrate.CameraCalibration
        The calibration to plot.
    out_dir : str or Path
        An existing directory; the three files are written there atomically.

    Returns
    -------
    list of Path
        The written paths.
    """
    plt = _pyplot()
    out = Path(out_dir)
    paths = []
    res = cal.residuals
    vi = cal.view_index

    fig, ax = plt.subplots(figsize=(5.5, 5))
    sc = ax.scatter(res[:, 0], res[:, 1], c=vi, s=6, cmap="tab20", alpha=0.8)
    lim = max(1e-3, float(np.nanmax(np.abs(res))) * 1.1)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.7", lw=0.5)
    ax.axvline(0, color="0.7", lw=0.5)
    ax.set_xlabel("residual u (px)")
    ax.set_ylabel("residual v (px)")
    ax.set_title(f"{cal.model.name}: rms {cal.rms:.3f} px over {len(res)} points")
    fig.colorbar(sc, ax=ax, label="view")
    fig.tight_layout()
    paths.append(out / "residual_scatter.png")
    _save(fig, paths[-1])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(max(5, 0.35 * len(cal.view_names) + 2), 4))
    per_view_rms_bars(ax, cal)
    ax.set_title("per-view rms")
    fig.tight_layout()
    paths.append(out / "per_view_rms.png")
    _save(fig, paths[-1])
    plt.close(fig)

    w, h = cal.model.image_size
    fig, ax = plt.subplots(figsize=(7, 7 * h / w + 0.6))
    scale = residual_quiver(fig, ax, cal)
    ax.set_title(f"residual vectors (×{scale:.0f})")
    fig.tight_layout()
    paths.append(out / "residual_vectors.png")
    _save(fig, paths[-1])
    plt.close(fig)
    return paths


__all__ = ["per_view_rms_bars", "residual_quiver", "write_calibration_report"]
