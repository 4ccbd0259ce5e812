"""Point files of Reg Willson's Tsai code, and sightline's lines file for ``calibrate-lines``.

Willson's point file (``cc_cd.dat``, ``ncc_cd.dat``): one point per line, five numbers
``xw yw zw Xf Yf`` (world mm, pixels), whitespace separated; blank lines and ``#`` comments are
skipped. Willson's parameter file (``*cpcc.dat``): 19 numbers, one per line, ``Ncx Nfx dx dy dpx dpy
Cx Cy sx f kappa1 Tx Ty Tz Rx Ry Rz p1 p2`` (ecal's output has a leading text line).

Lines file (``"schema": "sightline.lines/1"``, JSON) — image lines grouped into families of lines
parallel in the world, plus known point correspondences::

    {"schema": "sightline.lines/1",
     "image_size": [512, 480],                    optional
     "center": [u0, v0], "aspect": 0.975757,      optional (the CLI's --center/--aspect win)
     "families": [
       {"name": "x", "direction": [1, 0, 0],      world direction of the family
        "lines": [
          {"name": "x0", "line": [a, b, c]},                   a u + b v + c = 0 (pixels), or
          {"name": "x1", "segment": [[u1, v1], [u2, v2]]},     two pixels on the line, or
          {"name": "x2", "points": [[u, v], ...]},             support points (fitted, total least squares)
          ... each optionally with "world": [[X, Y, Z], [X, Y, Z]]  two world points of the line
        ]},
       ...],
     "points": [{"name": "p0", "world": [X, Y, Z], "pixel": [u, v]}, ...]}

Pixels follow CLI.md ((0, 0) the center of the top-left pixel). ``world`` segments are only used by
the joint refinement; a line's midpoint (for the rejection score) is the mean of its segment or
support points, else the foot of the perpendicular from the image center.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import FileFormatError
from sightline.geometry import fit_line, line_through, normalize_line
from sightline.io._jsonfile import load_json, read_text
from sightline.io.atomic import atomic_write_json, provenance

LINES_SCHEMA = "sightline.lines/1"
TSAI_PARAMETER_NAMES = ("Ncx", "Nfx", "dx", "dy", "dpx", "dpy", "Cx", "Cy", "sx", "f", "kappa1", "Tx", "Ty", "Tz",
                        "Rx", "Ry", "Rz", "p1", "p2")


def read_tsai_points(path):
    """Read Willson's ``xw yw zw Xf Yf`` file; returns (world (N, 3), pixels (N, 2)).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    (ndarray, ndarray)
        World points (N, 3) and pixels (N, 2).
    """
    rows = []
    for k, line in enumerate(read_text(path, "point file").splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        parts = s.split()
        if len(parts) != 5:
            raise FileFormatError(f"{path}:{k}: expected 5 numbers 'xw yw zw Xf Yf', got {len(parts)}: {line.strip()!r}")
        try:
            vals = [float(x) for x in parts]
        except ValueError:
            raise FileFormatError(f"{path}:{k}: not a number in {line.strip()!r}") from None
        if not np.all(np.isfinite(vals)):
            raise FileFormatError(f"{path}:{k}: non-finite value in {line.strip()!r}")
        rows.append(vals)
    if not rows:
        raise FileFormatError(f"{path}: no points (expected lines 'xw yw zw Xf Yf')")
    a = np.array(rows)
    return a[:, :3], a[:, 3:]


def read_tsai_parameters(path) -> dict:
    """Read Willson's 19-number camera parameter file (a leading text line is skipped).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    dict
        Willson's names -> values.
    """
    nums = []
    for line in read_text(path, "parameter file").splitlines():
        s = line.strip()
        if not s:
            continue
        try:
            nums.append(float(s))
        except ValueError:
            if nums:
                raise FileFormatError(f"{path}: unexpected text {s!r} among the parameters") from None
    if len(nums) != len(TSAI_PARAMETER_NAMES):
        raise FileFormatError(f"{path}: expected {len(TSAI_PARAMETER_NAMES)} numbers "
                              f"({' '.join(TSAI_PARAMETER_NAMES)}), got {len(nums)}")
    return dict(zip(TSAI_PARAMETER_NAMES, nums))


@dataclass(frozen=True)
class LinesFamilyData:
    """One family of a ``sightline.lines/1`` file.

    Parameters
    ----------
    name : str
    direction : (3,) world direction.
    lines : (n, 3) pixel lines.
    names : tuple of str
    midpoints : (n, 2) or None
    world : tuple or None
        Per line a world segment ``(p0, p1)`` or None.
    """
    name: str
    direction: np.ndarray
    lines: np.ndarray            #: (n, 3) normalised pixel lines
    names: tuple
    midpoints: np.ndarray | None
    world: tuple | None          #: per line ((2, 3) array or None), or None if no line has one


@dataclass(frozen=True)
class LinesFile:
    """What :func:`read_lines_file` returns.

    Parameters
    ----------
    families : tuple of LinesFamilyData
    points_world : (N, 3) mm.
    pixels : (N, 2) px.
    point_names : tuple of str
    center : (u0, v0) or None
    aspect : float or None
    image_size : (W, H) or None
    """
    families: tuple
    points_world: np.ndarray     #: (N, 3)
    pixels: np.ndarray           #: (N, 2)
    point_names: tuple
    center: tuple | None
    aspect: float | None
    image_size: tuple | None


def _is_numbers(x) -> bool:
    if isinstance(x, (list, tuple)):
        return all(_is_numbers(v) for v in x)
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _array(x, shape, where, path, what):
    """``x`` as a finite float array of ``shape`` (-1: any length >= 1); FileFormatError naming ``where`` otherwise."""
    if not isinstance(x, (list, tuple)) or not _is_numbers(x):
        raise FileFormatError(f"{path}: {where} must be {what}, got {x!r:.80}")
    try:
        a = np.asarray(x, float).reshape(shape)
    except ValueError:
        raise FileFormatError(f"{path}: {where} must be {what}, got {x!r:.80}") from None
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise FileFormatError(f"{path}: {where} must be {what} (finite), got {x!r:.80}")
    return a


def _vec(x, n, where, path):
    return _array(x, (n,), where, path, f"{n} numbers")


def read_lines_file(path) -> LinesFile:
    """Read a ``sightline.lines/1`` file (see the module docstring).

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    LinesFile

    Raises
    ------
    FileFormatError
        Not a lines file, or an entry of the wrong type or shape (the message names the key).
    """
    d = load_json(path, "lines file")
    if d.get("schema") != LINES_SCHEMA:
        raise FileFormatError(f"{path}: not a lines file (schema {d.get('schema')!r}, expected {LINES_SCHEMA!r})")
    fams = []
    families = d.get("families") or []
    if not isinstance(families, list):
        raise FileFormatError(f"{path}: families must be a list, got {type(families).__name__}")
    for i, fam in enumerate(families):
        where = f"families[{i}]"
        if not isinstance(fam, dict) or "direction" not in fam or "lines" not in fam:
            raise FileFormatError(f"{path}: {where} needs 'direction' and 'lines'")
        if not isinstance(fam["lines"], list):
            raise FileFormatError(f"{path}: {where}.lines must be a list of lines, got {fam['lines']!r:.60}")
        G = _vec(fam["direction"], 3, f"{where}.direction", path)
        if not np.linalg.norm(G) > 0:
            raise FileFormatError(f"{path}: {where}.direction is zero")
        lines, names, mids, world = [], [], [], []
        for j, ln in enumerate(fam["lines"]):
            w = f"{where}.lines[{j}]"
            if not isinstance(ln, dict):
                raise FileFormatError(f"{path}: {w} must be an object")
            try:
                if "line" in ln:
                    l = normalize_line(_vec(ln["line"], 3, f"{w}.line", path))
                    m = None
                elif "segment" in ln:
                    s = _array(ln["segment"], (2, 2), f"{w}.segment", path, "two points [[u, v], [u, v]]")
                    l = line_through(s[0], s[1])
                    m = s.mean(0)
                elif "points" in ln:
                    p = _array(ln["points"], (-1, 2), f"{w}.points", path, "a list of points [u, v]")
                    l = fit_line(p)
                    m = p.mean(0)
                else:
                    raise FileFormatError(f"{path}: {w} needs 'line', 'segment' or 'points'")
            except (ValueError, TypeError) as exc:
                if isinstance(exc, FileFormatError):
                    raise
                raise FileFormatError(f"{path}: {w}: {exc}") from None
            if not np.all(np.isfinite(l)):
                raise FileFormatError(f"{path}: {w} does not define a line (coincident points?)")
            lines.append(l)
            names.append(str(ln.get("name", f"{fam.get('name', i)}{j}")))
            mids.append(m)
            world.append(None if "world" not in ln else
                         _array(ln["world"], (2, 3), f"{w}.world", path, "two points [[X, Y, Z], [X, Y, Z]]"))
        have_mid = all(m is not None for m in mids)
        fams.append(LinesFamilyData(str(fam.get("name", f"family{i}")), G, np.array(lines).reshape(-1, 3),
                                    tuple(names), np.array(mids) if have_mid and mids else None,
                                    tuple(world) if any(w is not None for w in world) else None))
    pts = d.get("points") or []
    if not isinstance(pts, list) or not all(isinstance(p, dict) and "world" in p and "pixel" in p for p in pts):
        raise FileFormatError(f"{path}: every entry of 'points' needs 'world' [X, Y, Z] and 'pixel' [u, v]")
    Pw = np.array([_vec(p["world"], 3, f"points[{k}].world", path) for k, p in enumerate(pts)]).reshape(-1, 3)
    px = np.array([_vec(p["pixel"], 2, f"points[{k}].pixel", path) for k, p in enumerate(pts)]).reshape(-1, 2)
    center = tuple(_vec(d["center"], 2, "center", path)) if d.get("center") is not None else None
    aspect = d.get("aspect")
    if aspect is not None:
        if not _is_numbers(aspect) or isinstance(aspect, (list, tuple)) or not 0 < float(aspect) < np.inf:
            raise FileFormatError(f"{path}: aspect must be a finite number > 0 (fx/fy), got {aspect!r:.60}")
        aspect = float(aspect)
    size = d.get("image_size")
    if size is not None:
        ok = (isinstance(size, list) and len(size) == 2 and _is_numbers(size)
              and all(not isinstance(v, (list, tuple)) and float(v).is_integer() and 1 <= v <= 1e6 for v in size))
        if not ok:
            raise FileFormatError(f"{path}: image_size must be [width, height], two integers >= 1, got {size!r:.60}")
        size = tuple(int(v) for v in size)
    return LinesFile(tuple(fams), Pw, px, tuple(str(p.get("name", f"p{k}")) for k, p in enumerate(pts)),
                     center, aspect, size)


def write_lines_file(path, families, points_world, pixels, *, center=None, aspect=None, image_size=None,
                     point_names=None, extra=None):
    """Write a ``sightline.lines/1`` file. ``families``: dicts with name, direction, lines [(3,)],
    optional names, midpoints (n, 2), world [((3,), (3,)) or None].

    Parameters
    ----------
    path : str or os.PathLike
    families : sequence of dict
    points_world : (N, 3) mm; pixels : (N, 2) px
    pixels : (N, 2) array_like
        Image position of each world point, px (same order as ``points_world``).
    center, aspect, image_size : optional
    point_names : sequence of str, optional
    extra : dict, optional
        More top-level keys.

    Returns
    -------
    Path
        The path written.
    """
    fam_out = []
    for fam in families:
        lines = []
        L = np.asarray(fam["lines"], float).reshape(-1, 3)
        for j, l in enumerate(L):
            e = {"name": (fam.get("names") or [f"{fam['name']}{k}" for k in range(len(L))])[j]}
            mids = fam.get("midpoints")
            if mids is not None:
                # a segment through the midpoint, along the line (keeps the midpoint for the rejection score)
                m = np.asarray(mids[j], float)
                dvec = np.array([-l[1], l[0]]) / np.hypot(l[0], l[1])
                m = m - (l[:2] @ m + l[2]) / (l[:2] @ l[:2]) * l[:2]
                e["segment"] = [(m - 50 * dvec).tolist(), (m + 50 * dvec).tolist()]
            else:
                e["line"] = l.tolist()
            w = (fam.get("world") or [None] * len(L))[j]
            if w is not None:
                e["world"] = np.asarray(w, float).reshape(2, 3).tolist()
            lines.append(e)
        fam_out.append({"name": fam["name"], "direction": np.asarray(fam["direction"], float).tolist(),
                        "lines": lines})
    Pw = np.asarray(points_world, float).reshape(-1, 3)
    px = np.asarray(pixels, float).reshape(-1, 2)
    names = point_names or [f"p{k}" for k in range(len(Pw))]
    doc = {"schema": LINES_SCHEMA, "families": fam_out,
           "points": [{"name": n, "world": a.tolist(), "pixel": b.tolist()} for n, a, b in zip(names, Pw, px)]}
    if center is not None:
        doc["center"] = [float(c) for c in center]
    if aspect is not None:
        doc["aspect"] = float(aspect)
    if image_size is not None:
        doc["image_size"] = [int(s) for s in image_size]
    if extra:
        doc.update(extra)
    doc["provenance"] = provenance()
    return atomic_write_json(path, doc)
