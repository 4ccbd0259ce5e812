"""Observation files, ``"schema": "sightline.observations/1"`` (layout in CLI.md, "Files").

The document is :meth:`sightline.observations.Observations.to_dict` plus a ``provenance`` entry;
pixels follow the pixel-center convention ((0, 0) is the center of the top-left pixel).
"""

from __future__ import annotations

from pathlib import Path

from sightline._docs import fill
from sightline.errors import FileFormatError, SightlineError
from sightline.io._jsonfile import collector_paused, load_json
from sightline.io.atomic import atomic_write_json
from sightline.io.atomic import provenance as _provenance
from sightline.observations import SCHEMA, Observations
from sightline.geometry.arrays import checked


@checked(path="path", obs="observations")
def write_observations(path, obs: Observations, *, provenance=True) -> Path:
    """Write observations as a ``sightline.observations/1`` file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Where to write; missing folders are created.
    obs : Observations
        The detections.
    provenance : bool or dict, default True
        True adds a fresh provenance entry; a dict is written as given; False writes none.

    Returns
    -------
    Path
        The path written.
    """
    if not isinstance(obs, Observations):
        raise TypeError(f"write_observations needs an Observations, got {type(obs).__name__}")
    doc = obs.to_dict()
    if provenance is True:
        doc["provenance"] = _provenance()
    elif isinstance(provenance, dict):
        doc["provenance"] = dict(provenance)
    return atomic_write_json(path, doc)


@checked(path="path")
@fill
def read_observations(path) -> Observations:
    """Read a ``sightline.observations/1`` file.

    Unknown keys (``provenance`` among them) are ignored.

    %(path_json_in)s

    Returns
    -------
    Observations
        The target, the image size, the views and the rejected images the file records.

    Raises
    ------
    FileFormatError
        The file is missing, not JSON, of another schema or malformed; the message names the file.
    """
    # the decoded document (100 k small lists at 100 k points) holds no reference cycles and is freed
    # on return: the cycle collector, which would scan it at every collection while the views are
    # built from it, is paused until then
    with collector_paused():
        return _observations(path, load_json(path, "observations file"))


def _observations(path, d) -> Observations:
    schema = d.get("schema")
    if schema != SCHEMA:
        if isinstance(schema, str) and schema.startswith("sightline.camera"):
            raise FileFormatError(f"{path} is a camera file ({schema}), not an observations file")
        if schema is None:
            raise FileFormatError(f"{path} is not a sightline observations file (no \"schema\": \"{SCHEMA}\")")
        raise FileFormatError(f"{path}: unknown schema {schema!r}; expected {SCHEMA}")
    try:
        return Observations.from_dict(d)
    except SightlineError as exc:
        raise FileFormatError(f"{path}: {exc}") from None
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError) as exc:
        # a value of the wrong type or size deep in the file (found by tests/test_hygiene.py)
        raise FileFormatError(f"{path}: malformed observations file ({type(exc).__name__}: {exc})") from None
