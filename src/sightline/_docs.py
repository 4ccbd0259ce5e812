"""Docstring fragments shared by several functions: one text where a parameter is described the same way.

A docstring names a fragment on a line of its own, ``%(name)s``, indented as the fragment's first line
is to stand; :func:`fill` (a decorator) replaces that line with the fragment from :data:`FRAGMENTS`,
every line of it indented like the placeholder (scipy's ``doccer`` works the same way). The numpydoc
checker (tests/test_docstrings.py) expands the placeholders of a ``@fill`` docstring with
:func:`expand`, so it checks the text ``__doc__`` holds at run time (a test compares the two).

This module imports only :mod:`re`: the CLI's ``--help`` loads modules that use it.
"""

from __future__ import annotations

import re

#: fragment name -> numpydoc text (no indentation of its own; lines below an entry indented by 4)
FRAGMENTS: dict[str, str] = {
    # ------------------------------------------------------------------ files
    "camera_json_path": """
Parameters
----------
path : str or os.PathLike
    The camera JSON to write (atomically).
""",
    "camera_json_target_provenance": """
target : target
    The calibration target (its ``to_dict()`` is stored under ``target``).
provenance : bool or dict, default True
    As :func:`sightline.io.write_camera`.
""",
    "path_in": """
Parameters
----------
path : str or os.PathLike
    The file.
""",
    "path_json_in": """
Parameters
----------
path : str or os.PathLike
    The JSON file.
""",
    "returns_path_written": """
Returns
-------
Path
    The path written.
""",
    "yaml_document_test": """
Parameters
----------
doc : object
    The decoded YAML.

Returns
-------
bool
""",
    "yaml_document_path": """
Parameters
----------
doc : dict
    The decoded YAML.
path : str
    The file name for messages.
""",
    # ------------------------------------------------------------------ argument checks
    "check_x_name": """
Parameters
----------
x : object
    The argument.
name : str
    Its name, for the message.
""",
    # ------------------------------------------------------------------ calibrate
    "poses_used_views": """
poses : tuple of Pose
    ``cam_from_target`` of each used view.
""",
    "calibrated_model_std": """
model : CameraModel
    The calibrated model.
std : dict
    Parameter name -> standard deviation (0 for fixed ones).
""",
    "engine_block_column": """
Parameters
----------
block, column : str
    The block's name and one of its ``columns``.

Returns
-------
float or ndarray
""",
    "echigo_center_aspect": """
center : (u0, v0), px.
aspect : float
    fx / fy.
""",
    "tsai_points_world": """
Parameters
----------
points_world : (N, 3) array
    World points, mm.
""",
    # ------------------------------------------------------------------ measure
    "undistort_source_camera": """
Parameters
----------
model : CameraModel
    The source camera.
""",
    # ------------------------------------------------------------------ synth
    "linegrid_scene": """
model : CameraModel
    The camera (any registered model).
cam_from_world : Pose
    Camera ← world (the grid's frame, mm).
grid : LineGrid
    The multi-plane line-grid object.
""",
    # ------------------------------------------------------------------ models
    "pixels_in": """
Parameters
----------
pixels : (..., 2) array
    Pixel coordinates (the center of the top-left pixel is (0, 0)).
""",
    "projection_q_p": """
Parameters
----------
q : (..., 3) array
    Points in the camera frame.
p : (k,) array
    The projection's parameters.
""",
}

_SLOT = re.compile(r"^(?P<indent>[ \t]*)%\((?P<name>[A-Za-z_]\w*)\)s[ \t]*$", re.MULTILINE)


def has_placeholders(doc: str | None) -> bool:
    """Whether a docstring names a fragment.

    Parameters
    ----------
    doc : str or None
        A docstring (None under ``python -OO``).

    Returns
    -------
    bool
    """
    return doc is not None and _SLOT.search(doc) is not None


def expand(doc: str | None) -> str | None:
    """A docstring with each ``%(name)s`` line replaced by its fragment, indented like the placeholder.

    Parameters
    ----------
    doc : str or None
        The docstring as written (None under ``python -OO``: stays None).

    Returns
    -------
    str or None

    Raises
    ------
    KeyError
        A placeholder names no fragment of :data:`FRAGMENTS`.
    """
    if doc is None:
        return None

    def one(m):
        name = m.group("name")
        if name not in FRAGMENTS:
            raise KeyError(f"no docstring fragment {name!r} (sightline._docs.FRAGMENTS)")
        return "\n".join(m.group("indent") + line if line.strip() else ""
                         for line in FRAGMENTS[name].strip("\n").splitlines())

    return _SLOT.sub(one, doc)


def fill(obj):
    """Decorator: expand the fragments named in a function's or class's docstring (:func:`expand`).

    Parameters
    ----------
    obj : function or class
        What the docstring belongs to (for a method under ``@classmethod`` / ``@property``, put
        ``@fill`` innermost).

    Returns
    -------
    function or class
        ``obj`` itself, its ``__doc__`` expanded.
    """
    obj.__doc__ = expand(obj.__doc__)
    return obj
