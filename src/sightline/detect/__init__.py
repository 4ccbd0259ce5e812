"""detect: images → observations.

Chessboards: :func:`detect_chessboard` (one image → :class:`ChessboardDetection`) and
:func:`detect_images` (image files → :class:`sightline.observations.Observations`). The
sub-pixel corner fit is :func:`refine_saddle`; :func:`refine_opencv` wraps ``cv2.cornerSubPix``
for comparison. ChArUco boards: :func:`detect_charuco`.
"""

from sightline.detect.charuco import detect_charuco
from sightline.detect.chessboard import ChessboardDetection, detect_chessboard, order_grid
from sightline.detect.images import detect_images
from sightline.detect.subpixel import refine_opencv, refine_saddle

__all__ = ["ChessboardDetection", "detect_charuco", "detect_chessboard", "detect_images", "order_grid", "refine_saddle",
           "refine_opencv"]
