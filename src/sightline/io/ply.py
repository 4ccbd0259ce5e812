"""Point clouds as ASCII PLY files (vertices only, optional colors).

The header declares ``double`` coordinates written with 17 significant digits (exact) and
``uchar`` colors; MeshLab, CloudCompare, Open3D and PCL read it.
"""

from __future__ import annotations

import io as _io
from pathlib import Path

import numpy as np

from sightline.errors import FileFormatError, ShapeError
from sightline.io._jsonfile import read_text
from sightline.io.atomic import atomic_write_text, provenance


def write_ply(path, points, colors=None, *, comment: str | None = None, skip_nonfinite: bool = False,
              properties: dict | None = None) -> Path:
    """Write points (and colors) as an ASCII PLY file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Where to write; missing folders are created.
    points : (N, 3) array_like
        Coordinates, in the unit of the measurement (mm by default).
    colors : (N, 3) array_like, optional
        RGB per point: integers 0–255, or floats 0–1 (scaled by 255 and rounded).
    comment : str, optional
        An extra ``comment`` line for the header (a provenance comment is always written).
    skip_nonfinite : bool, default False
        Leave out points with a NaN or infinite coordinate (e.g. rays that missed the light
        plane) instead of refusing them.
    properties : dict of str -> (N,) array_like, optional
        Extra per-vertex scalar properties (e.g. ``{"residual": r, "n_cameras": n}``), written after
        x y z (and the colors) as ``int`` for integer arrays and ``double`` otherwise.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    ShapeError
        ``points`` is not (N, 3), ``colors`` not (N, 3), colors out of range, or non-finite
        points without ``skip_nonfinite``.
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ShapeError(f"points must be (N, 3), got {P.shape}")
    C = None
    if colors is not None:
        C = np.asarray(colors)
        if C.shape != P.shape:
            raise ShapeError(f"colors must be (N, 3) like points {P.shape}, got {C.shape}")
        if np.issubdtype(C.dtype, np.floating):
            if not np.all(np.isfinite(C)) or C.min(initial=0) < 0 or C.max(initial=0) > 1:
                raise ShapeError("float colors must lie in [0, 1]; pass integers for 0-255")
            C = np.rint(C * 255)
        elif not (np.issubdtype(C.dtype, np.integer) or C.dtype == bool):
            raise ShapeError(f"colors must be integers 0-255 or floats 0-1, got dtype {C.dtype}")
        if C.size and (C.min() < 0 or C.max() > 255):
            raise ShapeError("integer colors must lie in 0..255")
        C = C.astype(np.uint8)
    extra = {}
    for name, vals in (properties or {}).items():
        a = np.asarray(vals)
        if a.shape != (len(P),) or not str(name).isidentifier():
            raise ShapeError(f"property {name!r} must be a valid name with one value per point ({len(P)},), got {a.shape}")
        extra[str(name)] = a
    good = np.isfinite(P).all(axis=1)
    if not good.all():
        if not skip_nonfinite:
            raise ShapeError(f"{int((~good).sum())} of {len(P)} points are not finite; drop them or pass "
                             f"skip_nonfinite=True")
        P = P[good]
        C = None if C is None else C[good]
        extra = {k: v[good] for k, v in extra.items()}
    p = provenance()
    header = ["ply", "format ascii 1.0", f"comment {p['software']} {p['time']}".replace("\n", " ")]
    if comment:
        header += [f"comment {line}" for line in str(comment).splitlines()]
    header += [f"element vertex {len(P)}", "property double x", "property double y", "property double z"]
    if C is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    for k, v in extra.items():
        header.append(f"property {'int' if np.issubdtype(v.dtype, np.integer) else 'double'} {k}")
    header.append("end_header")
    buf = _io.StringIO()
    if len(P):
        cols, fmts = [P], ["%.17g"] * 3
        if C is not None:
            cols.append(C.astype(float))
            fmts += ["%d"] * 3
        for v in extra.values():
            cols.append(v.astype(float)[:, None])
            fmts.append("%d" if np.issubdtype(v.dtype, np.integer) else "%.9g")
        np.savetxt(buf, np.column_stack(cols), fmt=fmts)
    return atomic_write_text(path, "\n".join(header) + "\n" + buf.getvalue())


def read_ply(path):
    """Read the vertices (and RGB colors) of an ASCII PLY file such as :func:`write_ply` writes.

    Parameters
    ----------
    path : str or os.PathLike
        The file.

    Returns
    -------
    points : (N, 3) ndarray
    colors : (N, 3) uint8 ndarray or None

    Raises
    ------
    FileFormatError
        Missing file, binary PLY, or no x/y/z vertex properties.
    """
    path = Path(path)
    lines = read_text(path, "PLY file").splitlines()
    if not lines or lines[0].strip() != "ply":
        raise FileFormatError(f"{path} is not a PLY file (no 'ply' on the first line)")
    n, props, element, end = None, [], None, None
    for i, line in enumerate(lines[1:], start=1):
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format" and tok[1:2] != ["ascii"]:
            raise FileFormatError(f"{path}: only ASCII PLY is read, this is {' '.join(tok[1:2])}")
        if tok[0] == "element":
            element = tok[1]
            if element == "vertex":
                n = int(tok[2])
        elif tok[0] == "property" and element == "vertex":
            props.append(tok[-1])
        elif tok[0] == "end_header":
            end = i
            break
    if end is None or n is None or not {"x", "y", "z"} <= set(props):
        raise FileFormatError(f"{path}: PLY header lacks a vertex element with x, y, z")
    try:
        data = np.array([lines[end + 1 + k].split()[:len(props)] for k in range(n)], dtype=float).reshape(n, len(props))
    except (IndexError, ValueError):
        raise FileFormatError(f"{path}: expected {n} vertex lines of {len(props)} numbers") from None
    pts = data[:, [props.index(a) for a in "xyz"]]
    colors = None
    if {"red", "green", "blue"} <= set(props):
        colors = data[:, [props.index(a) for a in ("red", "green", "blue")]].astype(np.uint8)
    return pts, colors
