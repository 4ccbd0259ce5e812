"""Where is a corner point-symmetric? A model-free check of X-junctions on real images.

An X-junction seen through any point-symmetric blur (Gaussian or not, isotropic or not, with any
tone curve applied afterwards) is point-symmetric about its corner: ``I(c + p) = I(c − p)``.
Every symmetric corner model — ours, ``cv2.cornerSubPix`` — relies on that. When the camera's
spread is not point-symmetric, the centre of symmetry depends on how far from the corner one
looks, and so does every estimate: the window dependence of issue 12.

:func:`junction_symmetry` measures it without a model. For each corner and each radius ``R`` it
finds the offset ``δ`` of the point about which the image is most nearly point-symmetric within
``|p|∞ ≤ R``: to first order the odd part ``(I(c + p) − I(c − p)) / 2`` is ``−δ · ∇E(p)`` of the
even part ``E``, solved by least squares and iterated at the moved centre. The offset between a
small radius (the junction's middle) and a large one (its four arms) is then the check:

* zero, to the noise, on renders with a point-symmetric blur and on the shared real sets;
* 0.15–0.18 px (mostly vertical) on the issue-12 set, whose corners move with the fit window
  (docs/benchmarks.md §7, ``python benchmarks/bench_real_detect.py --symmetry``).

Pixel convention: (0, 0) is the centre of the top-left pixel, x right, y down.
"""

from __future__ import annotations

import numpy as np

from sightline.errors import ImageReadError, SightlineError
from sightline.geometry.arrays import checked

#: sampling step (px) of the symmetry grid
STEP = 0.5


@checked(image="gray", corners="points2")
def junction_symmetry(image, corners, radii=(2.0, 5.0), iterations: int = 3) -> np.ndarray:
    """Offsets from each corner of the centre about which the image is point-symmetric.

    Parameters
    ----------
    image : ndarray (H, W)
        Grey image, any numeric dtype (in linear light for a camera with a tone curve, if the
        tone curve is known: a symmetric image stays symmetric under it, an asymmetric one
        changes).
    corners : ndarray (n, 2)
        Corners (x, y) in pixels, e.g. a detection's; within about 1 px of the junction.
    radii : sequence of float
        Half-widths (px) of the square regions, each > 0; every region must lie ``radius + 2`` px
        inside the image (corners nearer the border get NaN).
    iterations : int
        Gauss–Newton steps per region (≥ 1).

    Returns
    -------
    ndarray (n, len(radii), 2)
        ``δ`` (x, y) px per corner and radius: the image is most nearly point-symmetric about
        ``corner + δ`` within that region. ``δ[:, 0] − δ[:, -1]``: where the junction's middle
        sits against its arms.

    Raises
    ------
    SightlineError
        A radius that is not a finite number > 0, or fewer than 1 iteration.
    """
    from scipy.ndimage import map_coordinates, spline_filter

    radii = np.atleast_1d(np.asarray(radii, dtype=float))
    if radii.ndim != 1 or len(radii) == 0 or not (np.isfinite(radii).all() and (radii > 0).all()):
        raise SightlineError(f"radii must be finite numbers > 0 px, got {radii.tolist()!r}")
    if int(iterations) < 1:
        raise SightlineError(f"iterations must be at least 1, got {iterations!r}")
    img = np.asarray(image)
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    h, w = img.shape
    out = np.full((len(c), len(radii), 2), np.nan)
    # the spline coefficients once, over the part of the image the regions can reach
    pad = int(np.ceil(radii.max())) + 8
    fin = c[np.isfinite(c).all(axis=1)]
    if len(fin) == 0:
        return out
    x0, y0 = np.clip(np.floor(fin.min(axis=0)).astype(int) - pad, 0, None)
    x1, y1 = np.minimum(np.ceil(fin.max(axis=0)).astype(int) + pad + 1, [w, h])
    coeffs = spline_filter(np.asarray(img[y0:y1, x0:x1], dtype=np.float64), order=3, mode="nearest")
    origin = np.array([x0, y0], dtype=float)
    for j, R in enumerate(radii):
        s = np.arange(-R, R + 1e-9, STEP)
        n_side = len(s)
        py, px = (a.ravel() for a in np.meshgrid(s, s, indexing="ij"))
        margin = R + 2.0
        inside = ((c[:, 0] >= margin) & (c[:, 0] <= w - 1 - margin) & (c[:, 1] >= margin)
                  & (c[:, 1] <= h - 1 - margin))
        if not inside.any():
            continue
        centre = c[inside].copy()
        for _ in range(int(iterations)):
            x_plus, y_plus = centre[:, :1] + px, centre[:, 1:] + py
            x_minus, y_minus = centre[:, :1] - px, centre[:, 1:] - py
            a, b = (map_coordinates(coeffs, [(yy - origin[1]).ravel(), (xx - origin[0]).ravel()], order=3,
                                    mode="nearest", prefilter=False).reshape(x_plus.shape)
                    for xx, yy in ((x_plus, y_plus), (x_minus, y_minus)))
            odd, even = (a - b) / 2, (a + b) / 2
            gy, gx = np.gradient(even.reshape(-1, n_side, n_side), STEP, axis=(1, 2))
            gx, gy = gx.reshape(len(centre), -1), gy.reshape(len(centre), -1)
            # normal equations of odd ≈ −δ · ∇even, corner by corner (2 × 2 each)
            sxx, sxy, syy = (gx * gx).sum(1), (gx * gy).sum(1), (gy * gy).sum(1)
            bx, by = (gx * odd).sum(1), (gy * odd).sum(1)
            det = sxx * syy - sxy * sxy
            with np.errstate(divide="ignore", invalid="ignore"):
                dx = -(syy * bx - sxy * by) / det
                dy = -(sxx * by - sxy * bx) / det
            step = np.stack([dx, dy], axis=1)
            step[~np.isfinite(step).all(axis=1)] = np.nan
            centre = centre + np.clip(step, -1.0, 1.0)
        out[inside, j] = centre - c[inside]
    return out


#: a set's junctions count as asymmetric when their middles sit this far (px) from their arms' centre:
#: the shared real sets measure ≤ 0.02 px, the issue-12 set 0.18 px (docs/benchmarks.md §7)
ASYMMETRY_NOTE_PX = 0.05


def junction_symmetry_of_views(paths, observations, views: int = 5, corners: int = 40,
                               radii=(2.0, 5.0)) -> dict:
    """The middle-against-arms offset of a detected set's junctions (:func:`junction_symmetry`).

    Up to ``views`` views spread evenly over the set, in each the ``corners`` nearest the image centre
    (where a lens's coma is least): the mean offset of the point of symmetry within ``radii[0]`` from
    that within ``radii[-1]``.

    Parameters
    ----------
    paths : list of path-like
        The image files the observations came from (views matched by name, as
        :func:`sightline.detect.detect_images` names them).
    observations : Observations
        The detection (its corners are the reference points; any sub-pixel method's will do).
    views, corners : int
        How many views, and corners per view (≥ 1 each).
    radii : (float, float)
        The middle's and the arms' half-widths (px).

    Returns
    -------
    dict
        ``middle_minus_arms_px`` (x, y), ``size_px`` (its length), ``sem_px`` (x, y standard errors),
        ``corners`` (how many entered), ``views`` (their names), ``asymmetric`` (``size_px`` above
        :data:`ASYMMETRY_NOTE_PX` by more than 3 standard errors). Without a usable corner the offsets
        are None; a view whose image cannot be read again is left out.
    """
    from sightline.detect.each import pick_views, read_gray

    if int(views) < 1 or int(corners) < 1:
        raise SightlineError(f"views and corners must be at least 1, got {views!r} and {corners!r}")
    w, h = observations.image_size
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    diffs, used = [], []
    for view, path in pick_views(paths, observations, views):
        px = np.asarray(view.pixels, dtype=float)
        near = px[np.argsort(np.linalg.norm(px - centre, axis=1))[:int(corners)]]
        try:
            img = read_gray(path)
        except ImageReadError:
            continue
        d = junction_symmetry(img, near, radii=radii)
        d = d[:, 0] - d[:, -1]
        d = d[np.isfinite(d).all(axis=1)]
        if len(d):
            diffs.append(d)
            used.append(view.name)
    d = np.concatenate(diffs) if diffs else np.zeros((0, 2))
    if len(d) < 2:
        return {"middle_minus_arms_px": None, "size_px": None, "sem_px": None, "corners": int(len(d)), "views": used,
                "asymmetric": False}
    mean, sem = d.mean(axis=0), d.std(axis=0) / np.sqrt(len(d))
    size = float(np.hypot(*mean))
    return {"middle_minus_arms_px": mean.tolist(), "size_px": size, "sem_px": sem.tolist(), "corners": int(len(d)),
            "views": used, "asymmetric": bool(size - 3 * float(np.hypot(*sem)) > ASYMMETRY_NOTE_PX)}


def describe_junction_symmetry(result: dict) -> str:
    """The measured part of :func:`junction_symmetry_of_views`' ``result`` in words (the CLI's note and
    the report's verdict line share it).

    Parameters
    ----------
    result : dict
        :func:`junction_symmetry_of_views`' result, with figures (``size_px`` not None).

    Returns
    -------
    str
        "the junctions' middles sit … px from their arms' centre (x …, y … px; n corners of m views)".
    """
    x, y = result["middle_minus_arms_px"]
    return (f"the junctions' middles sit {result['size_px']:.2f} px from their arms' centre (x {x:+.2f}, y {y:+.2f} "
            f"px; {result['corners']} corners of {len(result['views'])} views)")
