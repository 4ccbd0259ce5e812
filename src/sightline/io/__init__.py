"""Files: native camera and observation files, exports for other tools, point clouds.

* :func:`write_camera` / :func:`read_camera` — ``sightline.camera/1`` JSON;
* :func:`write_observations` / :func:`read_observations` — ``sightline.observations/1`` JSON;
* :func:`export_camera` — OpenCV FileStorage YAML, ROS camera_info YAML, COLMAP ``cameras.txt``,
  mrcal ``.cameramodel``, Kalibr camchain (:data:`EXPORT_FORMATS`); :func:`read_camera` reads
  every one of them but COLMAP back (by suffix: ``.cameramodel``, ``.yaml``); mrcal and Kalibr
  in :mod:`sightline.io.mrcal_file` and :mod:`sightline.io.kalibr_file`;
* :func:`write_ply` / :func:`read_ply` — PLY point clouds (binary little-endian or ASCII; reads both).

Every writer is atomic (temporary file in the same folder + rename, see :mod:`sightline.io.atomic`)
and records provenance. Readers raise :class:`sightline.errors.FileFormatError` with the file
name and the problem; exporters raise :class:`ExportError` for what a format cannot express.
``cv2`` is imported only by the OpenCV functions, and each name below loads its submodule on first use
(:mod:`sightline._lazy`), so importing one submodule (``sightline.io.quiet``) does not load the rest.
"""

from typing import TYPE_CHECKING

from sightline._lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "CAMERA_SCHEMA": "camera_file:SCHEMA", "CameraFile": "camera_file", "CameraView": "camera_file",
    "camera_document": "camera_file", "camera_from_document": "camera_file", "read_camera": "camera_file",
    "write_camera": "camera_file",
    "read_observations": "observations_file", "write_observations": "observations_file",
    "EXPORT_FORMATS": "exports", "ExportError": "exports", "UnsupportedLensModelError": "exports",
    "export_camera": "exports", "import_opencv_yaml": "exports", "import_ros_yaml": "exports",
    "opencv_yaml_text": "exports", "ros_yaml_text": "exports",
    "colmap_camera_line": "exports", "colmap_cameras_text": "exports",
    "write_ply": "ply", "read_ply": "ply",
    "atomic_write_bytes": "atomic", "atomic_write_text": "atomic", "atomic_write_json": "atomic",
    "provenance": "atomic",
})

if TYPE_CHECKING:  # the same names, for static tools (tests/test_lazy.py checks they agree)
    from sightline.io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text, provenance
    from sightline.io.camera_file import (
        SCHEMA as CAMERA_SCHEMA,
        CameraFile,
        CameraView,
        camera_document,
        camera_from_document,
        read_camera,
        write_camera,
    )
    from sightline.io.exports import (
        EXPORT_FORMATS,
        ExportError,
        UnsupportedLensModelError,
        colmap_camera_line,
        colmap_cameras_text,
        export_camera,
        import_opencv_yaml,
        import_ros_yaml,
        opencv_yaml_text,
        ros_yaml_text,
    )
    from sightline.io.observations_file import read_observations, write_observations
    from sightline.io.ply import read_ply, write_ply
