"""Point clouds as PLY files (vertices only, optional colors and scalar properties).

:func:`write_ply` writes ``binary_little_endian`` by default (a third of the ASCII size, fast to
read) or ASCII (``binary=False``; coordinates with 17 significant digits, exact). The header
declares ``double`` coordinates and ``uchar`` colors; MeshLab, CloudCompare, Open3D and PCL read
both. :func:`read_ply` and :func:`read_ply_vertices` read ASCII and binary (little- and
big-endian) PLY from other tools too, as long as the vertex properties are scalars.
"""

from __future__ import annotations

import io as _io
from pathlib import Path

import numpy as np

from sightline._docs import fill
from sightline.errors import FileFormatError, ShapeError
from sightline.io._jsonfile import reading
from sightline.io.atomic import atomic_write_bytes, atomic_write_text, provenance
from sightline.geometry.arrays import checked


@checked(path="path", points="array")
@fill
def write_ply(path, points, colors=None, *, comment: str | None = None, skip_nonfinite: bool = False,
              properties: dict | None = None, binary: bool = True) -> Path:
    """Write points (and colors) as a PLY file, atomically.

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
    binary : bool, default True
        ``binary_little_endian`` (else ASCII).

    %(returns_path_written)s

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
    fmt = "binary_little_endian" if binary else "ascii"
    header = ["ply", f"format {fmt} 1.0", f"comment {p['software']} {p['time']}".replace("\n", " ")]
    if comment:
        header += [f"comment {line}" for line in str(comment).splitlines()]
    header += [f"element vertex {len(P)}", "property double x", "property double y", "property double z"]
    if C is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    for k, v in extra.items():
        header.append(f"property {'int' if np.issubdtype(v.dtype, np.integer) else 'double'} {k}")
    header.append("end_header")
    head = "\n".join(header) + "\n"
    if binary:
        fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
        if C is not None:
            fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        fields += [(k, "<i4" if np.issubdtype(v.dtype, np.integer) else "<f8") for k, v in extra.items()]
        rec = np.empty(len(P), dtype=fields)
        rec["x"], rec["y"], rec["z"] = P[:, 0], P[:, 1], P[:, 2]
        if C is not None:
            rec["red"], rec["green"], rec["blue"] = C[:, 0], C[:, 1], C[:, 2]
        for k, v in extra.items():
            rec[k] = v
        return atomic_write_bytes(path, head.encode("ascii", "replace") + rec.tobytes())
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
    return atomic_write_text(path, head + buf.getvalue())


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


@fill
def read_ply_vertices(path) -> dict:
    """Every scalar vertex property of an ASCII or binary PLY file.

    %(path_in)s

    Returns
    -------
    dict of str -> (N,) ndarray
        ``{"x": ..., "y": ..., "z": ..., ...}`` in the file's order.

    Raises
    ------
    FileFormatError
        Missing or unreadable file, not PLY, a malformed header, a list property in the vertex
        element, an element before the vertices (binary), or fewer data than the header says.
    """
    path = Path(path)
    with reading(path, "PLY file"):
        raw = path.read_bytes()
    if not raw.startswith(b"ply"):
        raise FileFormatError(f"{path} is not a PLY file (no 'ply' on the first line)")
    k = raw.find(b"end_header")
    if k < 0:
        raise FileFormatError(f"{path}: PLY header has no end_header line")
    nl = raw.find(b"\n", k)
    body = raw[nl + 1:] if nl >= 0 else b""
    try:
        header = raw[:k].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise FileFormatError(f"{path}: PLY header is not ASCII text") from None
    fmt, n, props, element, before = None, None, [], None, []
    for line in header[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            fmt = tok[1] if len(tok) > 1 else None
        elif tok[0] == "element":
            if len(tok) != 3:
                raise FileFormatError(f"{path}: malformed PLY header line {line!r}")
            element = tok[1]
            if element == "vertex":
                try:
                    n = int(tok[2])
                except ValueError:
                    raise FileFormatError(f"{path}: the vertex count must be an integer, got {tok[2]!r}") from None
                if n < 0:
                    raise FileFormatError(f"{path}: the vertex count must be >= 0, got {n}")
            elif n is None:
                before.append(element)
        elif tok[0] == "property" and element == "vertex":
            if len(tok) != 3 or tok[1] == "list":
                raise FileFormatError(f"{path}: vertex property {' '.join(tok[1:])!r} is not a scalar "
                                      "(only scalar vertex properties are read)")
            if tok[1] not in _PLY_TYPES:
                raise FileFormatError(f"{path}: unknown PLY property type {tok[1]!r}")
            props.append((tok[2], _PLY_TYPES[tok[1]]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise FileFormatError(f"{path}: unknown PLY format {fmt!r} (ascii, binary_little_endian, "
                              "binary_big_endian)")
    names = [p for p, _ in props]
    if n is None or not {"x", "y", "z"} <= set(names) or len(set(names)) != len(names):
        raise FileFormatError(f"{path}: PLY header lacks a vertex element with x, y, z")
    if fmt == "ascii":
        lines = body.decode("ascii", "replace").splitlines()
        try:
            data = np.array([lines[j].split()[:len(props)] for j in range(n)], dtype=float).reshape(n, len(props))
        except (IndexError, ValueError):
            raise FileFormatError(f"{path}: expected {n} vertex lines of {len(props)} numbers") from None
        if before:
            raise FileFormatError(f"{path}: elements before the vertices ({', '.join(before)}) are not read")
        return {p: data[:, j] for j, p in enumerate(names)}
    if before:
        raise FileFormatError(f"{path}: elements before the vertices ({', '.join(before)}) are not read")
    end = "<" if fmt == "binary_little_endian" else ">"
    dt = np.dtype([(p, end + t) for p, t in props])
    if len(body) < n * dt.itemsize:
        raise FileFormatError(f"{path}: expected {n} vertices of {dt.itemsize} bytes, the file has "
                              f"{len(body)} bytes of data")
    rec = np.frombuffer(body, dtype=dt, count=n)
    return {p: rec[p].astype(float if rec[p].dtype.kind == "f" else np.int64) for p in names}


@checked(path="path")
@fill
def read_ply(path):
    """Read the vertices (and RGB colors) of an ASCII or binary PLY file.

    %(path_in)s

    Returns
    -------
    points : (N, 3) ndarray
    colors : (N, 3) uint8 ndarray or None

    Raises
    ------
    FileFormatError
        See :func:`read_ply_vertices`.
    """
    v = read_ply_vertices(path)
    pts = np.column_stack([np.asarray(v[a], float) for a in "xyz"]).reshape(-1, 3)
    colors = None
    if {"red", "green", "blue"} <= set(v):
        colors = np.column_stack([v[a] for a in ("red", "green", "blue")]).astype(np.uint8).reshape(-1, 3)
    return pts, colors
