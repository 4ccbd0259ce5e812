"""detect: images → observations.

Chessboards: :func:`detect_chessboard` (one image → :class:`ChessboardDetection`) and
:func:`detect_images` (image files → :class:`sightline.observations.Observations`). The
sub-pixel corner fit is :func:`refine_saddle`; :func:`refine_opencv` wraps ``cv2.cornerSubPix``
for comparison. ChArUco boards: :func:`detect_charuco`. Each name loads its submodule on first use
(:mod:`sightline._lazy`): a detection worker that imports ``sightline.detect.each`` loads only what it uses.
"""

from typing import TYPE_CHECKING

from sightline._lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "ChessboardDetection": "chessboard", "detect_charuco": "charuco", "detect_chessboard": "chessboard",
    "detect_images": "images", "order_grid": "chessboard", "refine_saddle": "subpixel", "refine_opencv": "subpixel",
})

if TYPE_CHECKING:  # the same names, for static tools (tests/test_lazy.py checks they agree)
    from sightline.detect.charuco import detect_charuco
    from sightline.detect.chessboard import ChessboardDetection, detect_chessboard, order_grid
    from sightline.detect.images import detect_images
    from sightline.detect.subpixel import refine_opencv, refine_saddle
