"""Heat maps of calibration quality over the image: projection uncertainty, a difference of two cameras."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from sightline.geometry.arrays import check_array, checked
from sightline.io.atomic import atomic_write_bytes


def _check_cells(x, name):
    check_array(x, name, shape=(-1, -1), min_size=1)


@checked(values=_check_cells, image_size="vec2", title="str", label="str")
def heatmap_png(values, image_size, title: str, label: str = "px") -> bytes:
    """A PNG (bytes) of per-cell values over the image, with contours.

    Parameters
    ----------
    values : (H_cells, W_cells) array (NaN cells left blank)
    image_size : (width, height) of the image the cells tile
    title : str
    label : str
        Colour bar label.

    Returns
    -------
    bytes
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    v = np.asarray(values, float)
    w, h = image_size
    fig, ax = plt.subplots(figsize=(6.4, 5.0))
    try:
        extent = (-0.5, w - 0.5, h - 0.5, -0.5)
        im = ax.imshow(v, extent=extent, origin="upper", cmap="viridis", interpolation="bilinear", aspect="equal")
        finite = v[np.isfinite(v)]
        if finite.size and np.ptp(finite) > 0 and min(v.shape) >= 2:
            gh, gw = v.shape
            xs = (np.arange(gw) + 0.5) * w / gw - 0.5
            ys = (np.arange(gh) + 0.5) * h / gh - 0.5
            cs = ax.contour(xs, ys, v, levels=6, colors="white", linewidths=0.6)
            ax.clabel(cs, fontsize=7, fmt="%.3g")
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_xlabel("x (px)")
        ax.set_ylabel("y (px)")
        ax.set_title(title, fontsize=10)
        fig.colorbar(im, ax=ax, label=label, shrink=0.85)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
    finally:
        plt.close(fig)
    return buf.getvalue()


@checked(path="path", values=_check_cells, image_size="vec2", title="str", label="str")
def write_heatmap(path, values, image_size, title: str, label: str = "px") -> Path:
    """Write :func:`heatmap_png` to ``path`` atomically.

    Parameters
    ----------
    path : str or Path
    values, image_size, title, label : as for :func:`heatmap_png`

    Returns
    -------
    Path
    """
    return atomic_write_bytes(path, heatmap_png(values, image_size, title, label))


__all__ = ["heatmap_png", "write_heatmap"]
