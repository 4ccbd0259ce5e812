"""Textured boards for the renderer: ChArUco boards drawn from OpenCV's own board image.

:func:`renderable` is what :func:`sightline.synth.render_coverage` calls on every target: a
ChArUco target becomes a :class:`TexturedBoard` sampling ``CharucoBoard.generateImage`` (square
edges on texel boundaries, so the chessboard corners, the truth, are exact); other targets pass
through unchanged.
"""

from __future__ import annotations

import functools

import numpy as np

#: texels per board square of the ChArUco texture (marker cells are then ~10 texels at 4x4 bits)
PX_PER_SQUARE = 96


@functools.lru_cache(maxsize=16)
def _charuco_image(spec: str, squares_x: int, squares_y: int, px: int, board_dict: tuple) -> np.ndarray:
    from sightline.targets.charuco import charuco_from_dict

    board = charuco_from_dict(dict(board_dict)).opencv_board()
    img = board.generateImage((squares_x * px, squares_y * px), marginSize=0, borderBits=1)
    out = img.astype(np.float64) / 255.0
    out.setflags(write=False)
    return out


def charuco_texture(target, px_per_square: int = PX_PER_SQUARE) -> np.ndarray:
    """OpenCV's image of a ChArUco board, (squares_y · px, squares_x · px) float in 0..1.

    Parameters
    ----------
    target : sightline.targets.charuco.Charuco
    px_per_square : int
        Texels per square side.

    Returns
    -------
    ndarray
        Reflectance (0 black, 1 white), row 0 at the board's top edge (target y = -square).
    """
    d = target.to_dict()
    key = tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in sorted(d.items()))
    return _charuco_image(target.spec(), int(target.squares_x), int(target.squares_y), int(px_per_square), key)


class TexturedBoard:
    """A planar target whose reflectance is a texture over its printed area.

    Parameters
    ----------
    target : planar target
        Supplies ``extent`` (xmin, xmax, ymin, ymax of the texture) and the feature geometry.
    texture : ndarray (H, W)
        Reflectance 0..1; texel (0, 0) at (xmin, ymin). Sampled nearest-texel, white outside.
    """

    def __init__(self, target, texture: np.ndarray):
        self.target = target
        self.texture = np.asarray(texture, float)
        x0, x1, y0, y1 = target.extent
        self._origin = (x0, y0)
        self._scale = (self.texture.shape[1] / (x1 - x0), self.texture.shape[0] / (y1 - y0))

    def __getattr__(self, name):
        return getattr(self.target, name)

    @functools.cached_property
    def _padded(self) -> np.ndarray:
        # the texture in a white frame one texel wide, flat (what :meth:`color` gathers from)
        return np.pad(self.texture, 1, constant_values=1.0).ravel()

    def color(self, x, y) -> np.ndarray:
        """Reflectance at target-frame (x, y).

        Parameters
        ----------
        x, y : array_like
            Points of the board plane in the target frame, broadcast together; the texture is
            sampled at the texel that holds each (nearest texel).

        Returns
        -------
        ndarray
            The texel's reflectance at each point, 1 (white) outside the texture (and for NaN).
        """
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        h, w = self.texture.shape
        # texel row and column, clamped to the frame (-1 or h, w) outside; NaN: the frame (fmax)
        idx = []
        for v, o, sc, n in ((y, self._origin[1], self._scale[1], h), (x, self._origin[0], self._scale[0], w)):
            k = np.subtract(v, o, out=np.empty(v.shape))
            k *= sc
            np.floor(k, out=k)
            np.fmax(k, -1.0, out=k)
            np.fmin(k, float(n), out=k)
            idx.append(k.astype(np.intp))
        i, j = idx
        i += 1
        i *= w + 2
        i += j
        i += 1
        return self._padded.take(i.ravel()).reshape(i.shape)


def renderable(target):
    """The object the renderer samples: a :class:`TexturedBoard` for ChArUco boards, else ``target``."""
    if getattr(target, "kind", None) == "charuco" and not isinstance(target, TexturedBoard):
        return TexturedBoard(target, charuco_texture(target))
    return target
