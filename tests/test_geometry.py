"""Geometry: Euler conventions, rotations with Jacobians, poses, homogeneous 2D geometry, rays."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sightline.errors import DegenerateGeometryError, ShapeError, SightlineError
from sightline.geometry import (EULER_CONVENTIONS, camera_center, closest_point_to_rays, compose, cross_ratio,
                                euler_from_matrix, fit_line, from_homogeneous, harmonic_conjugate, intersect_lines,
                                invert, line_through, matrix_from_euler, matrix_from_rotvec, normalize_line,
                                point_line_distance, ray_plane_intersection, rotate_with_jacobian,
                                rotvec_from_matrix, skew, so3_left_jacobian, to_homogeneous, vanishing_point)

FAST = settings(max_examples=50, deadline=None)
seeds = st.integers(0, 2**32 - 1)


def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


angle = st.floats(-np.pi + 1e-3, np.pi - 1e-3)


def cross2(a, b):
    return a[0] * b[1] - a[1] * b[0]


def random_rotation(rng):
    v = rng.normal(size=3)
    return matrix_from_rotvec(v / np.linalg.norm(v) * rng.uniform(0, np.pi))


# ------------------------------------------------------------------------------------------- Euler
@FAST
@given(phi=angle, theta=st.floats(1e-3, np.pi - 1e-3), psi=angle)
def test_echigo_is_zyz_from_elementary_matrices(phi, theta, psi):
    R = Rz(phi) @ Ry(theta) @ Rz(psi)
    np.testing.assert_allclose(matrix_from_euler([phi, theta, psi], "echigo"), R, atol=1e-12)
    np.testing.assert_allclose(euler_from_matrix(R, "echigo"), [phi, theta, psi], atol=1e-8)


def test_echigo_first_experiment_looks_at_the_origin():
    """Echigo's experiment 1: θ = 61.44°, φ = −35.42°, ψ = 18.55°, lens center T; the matrix's third column
    (the optical axis in world coordinates) points from T roughly at the world origin."""
    R = matrix_from_euler([-35.42, 61.44, 18.55], "echigo", degrees=True)
    T = np.array([-600.80, 469.74, -389.93])
    assert np.linalg.norm(T) == pytest.approx(856.5, abs=0.1)
    to_origin = -T / np.linalg.norm(T)
    assert np.degrees(np.arccos(R[:, 2] @ to_origin)) < 5.0


@FAST
@given(a=angle, b=st.floats(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3), c=angle)
def test_tomasi_zhang_angles_follow_the_papers_formula(a, b, c):
    R = Rx(a) @ Ry(b) @ Rz(c)
    np.testing.assert_allclose(matrix_from_euler([a, b, c], "tomasi-zhang"), R, atol=1e-12)
    # the paper's recovery, 1-based indices R23, R33, R13, R12, R11
    paper = [-np.arctan2(R[1, 2], R[2, 2]), np.arcsin(np.clip(R[0, 2], -1, 1)), -np.arctan2(R[0, 1], R[0, 0])]
    np.testing.assert_allclose(paper, [a, b, c], atol=1e-7)
    np.testing.assert_allclose(euler_from_matrix(R, "tomasi-zhang"), paper, atol=1e-7)


@FAST
@given(ra=angle, rb=st.floats(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3), rg=angle)
def test_tsai_matrix_matches_reference_formulas(ra, rb, rg):
    """r1..r9 of the Tsai/Willson reference (data/tsai-willson/REFERENCE.json "model"), a=Rx, b=Ry, g=Rz."""
    sa, ca, sb, cb, sg, cg = np.sin(ra), np.cos(ra), np.sin(rb), np.cos(rb), np.sin(rg), np.cos(rg)
    ref = np.array([
        [cb * cg, cg * sa * sb - ca * sg, sa * sg + ca * cg * sb],
        [cb * sg, sa * sb * sg + ca * cg, ca * sb * sg - cg * sa],
        [-sb, cb * sa, ca * cb],
    ])
    np.testing.assert_allclose(matrix_from_euler([ra, rb, rg], "tsai"), ref, atol=1e-12)
    np.testing.assert_allclose(ref, Rz(rg) @ Ry(rb) @ Rx(ra), atol=1e-12)
    np.testing.assert_allclose(euler_from_matrix(ref, "tsai"), [ra, rb, rg], atol=1e-7)


def test_euler_degrees_batches_and_unknown_convention():
    ang = np.array([[10.0, 20.0, 30.0], [-5.0, 45.0, 170.0]])
    for conv in EULER_CONVENTIONS:
        R = matrix_from_euler(ang, conv, degrees=True)
        assert R.shape == (2, 3, 3)
        np.testing.assert_allclose(R, matrix_from_euler(np.radians(ang), conv), atol=1e-14)
        np.testing.assert_allclose(euler_from_matrix(R, conv, degrees=True), ang, atol=1e-9)
    with pytest.raises(SightlineError, match="unknown Euler convention 'zxz'; known: .*echigo"):
        matrix_from_euler([0, 0, 0], "zxz")
    with pytest.raises(SightlineError, match="unknown Euler convention"):
        euler_from_matrix(np.eye(3), "bogus")


# ------------------------------------------------------------------------------------------- rotations
@FAST
@given(seed=seeds, scale=st.sampled_from([0.0, 1e-12, 1e-8, 0.99e-5, 1.01e-5, 1e-3, 0.5, 2.0, 3.1]))
def test_rotate_with_jacobian_matches_finite_differences(seed, scale):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=3)
    r = d / np.linalg.norm(d) * scale
    p = rng.normal(size=(5, 3)) * 100
    q, J, R = rotate_with_jacobian(r, p)
    np.testing.assert_allclose(R, matrix_from_rotvec(r), atol=1e-15)
    np.testing.assert_allclose(q, p @ R.T, atol=1e-12)
    h = 1e-6
    fd = np.stack([(rotate_with_jacobian(r + h * e, p)[0] - rotate_with_jacobian(r - h * e, p)[0]) / (2 * h)
                   for e in np.eye(3)], -1)
    np.testing.assert_allclose(J, fd, atol=1e-7 * np.abs(p).max())


def test_rotate_with_jacobian_broadcasts_per_point_rotations():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(6, 3))
    p = rng.normal(size=(6, 3))
    q, J, R = rotate_with_jacobian(r, p)
    assert q.shape == (6, 3) and J.shape == (6, 3, 3) and R.shape == (6, 3, 3)
    for i in range(6):
        qi, Ji, _ = rotate_with_jacobian(r[i], p[i])
        np.testing.assert_allclose(q[i], qi, atol=1e-14)
        np.testing.assert_allclose(J[i], Ji, atol=1e-14)


def test_so3_left_jacobian_and_skew():
    assert np.allclose(so3_left_jacobian(np.zeros(3)), np.eye(3))
    v, w = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.1, -4.0])
    np.testing.assert_allclose(skew(v) @ w, np.cross(v, w))
    # J_l(r) r = r, and continuity across the small-angle switch
    r = np.array([0.3, -0.2, 0.9])
    np.testing.assert_allclose(so3_left_jacobian(r) @ r, r, atol=1e-14)
    u = r / np.linalg.norm(r)
    for th in (0.999e-5, 1.001e-5):          # either side of the series switch (θ² = 1e-10)
        K = skew(u * th)
        np.testing.assert_allclose(so3_left_jacobian(u * th), np.eye(3) + K / 2 + K @ K / 6, rtol=0, atol=1e-15)


def test_rotvec_conversions_equal_scipys_rotation():
    # the numpy conversions replace scipy's Rotation on the calibration path: equal to it to rounding,
    # near 0 (the series switch at 1e-3), near and at pi, beyond 2 pi, and for matrices off SO(3)
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    ang = np.concatenate([rng.uniform(0, np.pi, 500), rng.uniform(0, 20, 50),
                          [0, 1e-300, 1e-20, 1e-12, 1e-8, 9.99e-4, 1e-3, 1.001e-3, 0.5],
                          np.pi - np.array([0, 1e-15, 1e-12, 1e-9, 1e-6, 1e-3]), np.pi + np.array([1e-12, 1e-6, 0.3])])
    ax = rng.normal(size=(len(ang), 3))
    r = np.concatenate([ax / np.linalg.norm(ax, axis=1, keepdims=True) * ang[:, None], np.eye(3) * np.pi,
                        -np.eye(3) * np.pi, np.diag([1e-9, -1e-9, 0.0])])
    M = Rotation.from_rotvec(r).as_matrix()
    np.testing.assert_allclose(matrix_from_rotvec(r), M, rtol=0, atol=1e-15)
    np.testing.assert_allclose(matrix_from_rotvec(r[7]), M[7], rtol=0, atol=1e-15)
    for R in (M, M + rng.normal(size=M.shape) * 1e-13, M + rng.normal(size=M.shape) * 1e-3):
        np.testing.assert_allclose(rotvec_from_matrix(R), Rotation.from_matrix(R).as_rotvec(), rtol=0, atol=2e-15)
    assert rotvec_from_matrix(np.zeros((0, 3, 3))).shape == (0, 3)
    with pytest.raises(SightlineError, match="determinant"):
        rotvec_from_matrix(np.diag([1.0, 1.0, -1.0]))


@FAST
@given(seed=seeds)
def test_rotvec_round_trip(seed):
    rng = np.random.default_rng(seed)
    R = random_rotation(rng)
    r = rotvec_from_matrix(R)
    assert np.linalg.norm(r) <= np.pi + 1e-12
    np.testing.assert_allclose(matrix_from_rotvec(r), R, atol=1e-12)


@FAST
@given(seed=seeds)
def test_compose_invert_camera_center(seed):
    rng = np.random.default_rng(seed)
    R_ab, t_ab = random_rotation(rng), rng.normal(size=3) * 100
    R_bc, t_bc = random_rotation(rng), rng.normal(size=3) * 100
    X_c = rng.normal(size=(4, 3)) * 50
    R_ac, t_ac = compose(R_ab, t_ab, R_bc, t_bc)
    np.testing.assert_allclose(X_c @ R_ac.T + t_ac, (X_c @ R_bc.T + t_bc) @ R_ab.T + t_ab, atol=1e-10)
    R_ba, t_ba = invert(R_ab, t_ab)
    Ri, ti = compose(R_ab, t_ab, R_ba, t_ba)
    np.testing.assert_allclose(Ri, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(ti, 0, atol=1e-10)
    # the camera center maps to the camera origin, and it is the inverse pose's translation
    C = camera_center(R_ab, t_ab)
    np.testing.assert_allclose(R_ab @ C + t_ab, 0, atol=1e-10)
    np.testing.assert_allclose(C, t_ba, atol=1e-12)


def test_pose_functions_batch():
    rng = np.random.default_rng(1)
    R = matrix_from_rotvec(rng.normal(size=(5, 3)))
    t = rng.normal(size=(5, 3))
    C = camera_center(R, t)
    assert C.shape == (5, 3)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", R, C) + t, 0, atol=1e-12)
    Rb, tb = invert(R, t)
    Rc, tc = compose(R, t, Rb, tb)
    np.testing.assert_allclose(Rc, np.broadcast_to(np.eye(3), (5, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(tc, 0, atol=1e-12)


# ------------------------------------------------------------------------------------------- lines
@FAST
@given(seed=seeds)
def test_fit_line_noisy_points(seed):
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0, np.pi)
    d = np.array([np.cos(theta), np.sin(theta)])
    n = np.array([-d[1], d[0]])
    p0 = rng.uniform(0, 1000, 2)
    s = rng.uniform(-500, 500, 200)
    pts = p0 + s[:, None] * d + rng.normal(scale=0.5, size=(200, 1)) * n
    l = fit_line(pts)
    assert np.hypot(l[0], l[1]) == pytest.approx(1.0, abs=1e-12)
    # normal direction within a milliradian, the true line's points within a fraction of a pixel
    assert abs(l[:2] @ d) < 1e-3
    assert np.abs(point_line_distance(p0 + np.array([-300, 0, 300])[:, None] * d, l)).max() < 0.5
    # total least squares: residual distances are (almost) orthogonal to the fitted line's direction
    dist = point_line_distance(pts, l)
    assert abs(dist.mean()) < 1e-9


def test_fit_line_vertical_horizontal_and_weights():
    y = np.linspace(-100, 400, 11)
    l = fit_line(np.c_[np.full(11, 37.5), y])
    np.testing.assert_allclose(l * np.sign(l[0]), [1.0, 0.0, -37.5], atol=1e-12)
    l = fit_line(np.c_[y, np.full(11, -2.0)])
    np.testing.assert_allclose(l * np.sign(l[1]), [0.0, 1.0, 2.0], atol=1e-12)
    # a zero-weight outlier does not move the line
    pts = np.c_[np.full(11, 10.0), y]
    pts_out = np.vstack([pts, [500.0, 0.0]])
    l = fit_line(pts_out, weights=np.r_[np.ones(11), 0.0])
    np.testing.assert_allclose(l * np.sign(l[0]), [1.0, 0.0, -10.0], atol=1e-12)


def test_fit_line_bad_input():
    with pytest.raises(ShapeError, match=r"fit_line expects \(n, 2\) points, got \(4, 3\)"):
        fit_line(np.ones((4, 3)))
    with pytest.raises(DegenerateGeometryError, match="at least 2 points, got 1"):
        fit_line([[1.0, 2.0]])
    with pytest.raises(DegenerateGeometryError, match="all points coincide"):
        fit_line([[3.0, 4.0]] * 5)


def test_homogeneous_helpers():
    p = np.array([[1.0, 2.0], [3.0, -4.0]])
    np.testing.assert_allclose(from_homogeneous(to_homogeneous(p)), p)
    assert np.all(np.isinf(from_homogeneous([1.0, 2.0, 0.0])))
    l = line_through([0.0, 0.0], [10.0, 10.0])
    assert np.hypot(l[0], l[1]) == pytest.approx(1.0)
    assert point_line_distance(np.array([10.0, 0.0]), l) == pytest.approx(np.sqrt(50), rel=1e-12) or \
        point_line_distance(np.array([10.0, 0.0]), l) == pytest.approx(-np.sqrt(50), rel=1e-12)
    x = intersect_lines(line_through([0, 0], [1, 1]), line_through([0, 2], [2, 0]))
    np.testing.assert_allclose(from_homogeneous(x), [1.0, 1.0], atol=1e-12)
    with pytest.raises(DegenerateGeometryError, match="line at infinity"):
        normalize_line([0.0, 0.0, 1.0])


def lines_through(V, rng, n=6):
    """Lines through the point V (pixels), with random directions."""
    out = []
    for _ in range(n):
        a = rng.uniform(0, np.pi)
        out.append(line_through(V, V + 100 * np.array([np.cos(a), np.sin(a)])))
    return np.array(out)


@FAST
@given(seed=seeds, far=st.sampled_from([1.0, 10.0, 1e3, 1e5]))
def test_vanishing_point_finite(seed, far):
    rng = np.random.default_rng(seed)
    V0 = rng.uniform(-1000, 1000, 2) * far
    # segments of the family inside a 1000 px image, all pointing at V0
    starts = rng.uniform(0, 1000, (6, 2))
    L = np.array([line_through(s, s + 0.1 * (V0 - s)) for s in starts])
    V = vanishing_point(L)
    assert np.linalg.norm(V) == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(V, np.r_[V0, 1.0] / np.linalg.norm(np.r_[V0, 1.0])), 0, atol=1e-9)
    np.testing.assert_allclose(from_homogeneous(V), V0, rtol=1e-6 * far)


def test_vanishing_point_at_infinity_and_degenerate():
    d = np.array([3.0, 1.0]) / np.sqrt(10)
    starts = np.array([[0, 0], [100, 500], [-20, 30], [700, 10.0]])
    L = np.array([line_through(s, s + 50 * d) for s in starts])
    V = vanishing_point(L)
    assert abs(V[2]) < 1e-12
    assert abs(cross2(V[:2], d)) < 1e-12
    with pytest.raises(DegenerateGeometryError, match="at least 2 lines, got 1"):
        vanishing_point(L[:1])


def random_homography(rng):
    H = np.eye(3) + rng.normal(scale=0.2, size=(3, 3))
    H[2, :2] = rng.normal(scale=2e-4, size=2)
    H[:2, 2] = rng.uniform(-100, 100, 2)
    return H


def apply_h(H, p):
    return from_homogeneous(to_homogeneous(p) @ H.T)


@FAST
@given(seed=seeds)
def test_cross_ratio_known_value_and_projective_invariance(seed):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(-300, 300, 4))
    rng.shuffle(t)
    o, d = rng.uniform(0, 500, 2), rng.normal(size=2)
    d /= np.linalg.norm(d)
    P = o + t[:, None] * d
    expected = ((t[2] - t[0]) * (t[3] - t[1])) / ((t[2] - t[1]) * (t[3] - t[0]))
    cr = cross_ratio(*P)
    assert cr == pytest.approx(expected, rel=1e-9)
    H = random_homography(rng)
    w = to_homogeneous(P) @ H.T
    assume(np.all(w[:, 2] > 0.05))   # else the image would split the points across infinity
    assert cross_ratio(*apply_h(H, P)) == pytest.approx(expected, rel=1e-7)


def test_harmonic_conjugate_known_values():
    a, b = np.array([0.0, 0.0]), np.array([4.0, 0.0])
    D = harmonic_conjugate(a, b, np.array([1.0, 0.0]))
    np.testing.assert_allclose(from_homogeneous(D), [-2.0, 0.0], atol=1e-12)
    assert cross_ratio(a, b, np.array([1.0, 0.0]), from_homogeneous(D)) == pytest.approx(-1.0)
    # the midpoint's conjugate is the point at infinity in the line's direction
    a, b = np.array([10.0, 20.0]), np.array([40.0, 60.0])
    D = harmonic_conjugate(a, b, (a + b) / 2)
    assert abs(D[2]) < 1e-12 * np.abs(D).max()
    assert abs(cross2(D[:2], b - a)) < 1e-9 * np.linalg.norm(D[:2]) * np.linalg.norm(b - a)


@FAST
@given(seed=seeds)
def test_harmonic_conjugate_is_projective(seed):
    rng = np.random.default_rng(seed)
    o, d = rng.uniform(0, 500, 2), rng.normal(size=2)
    d /= np.linalg.norm(d)
    ta, tb, tc = rng.uniform(-200, 200, 3)
    assume(min(abs(ta - tb), abs(tc - (ta + tb) / 2), abs(tc - ta), abs(tc - tb)) >= 5)
    A, B, C = (o + t * d for t in (ta, tb, tc))
    D = from_homogeneous(harmonic_conjugate(A, B, C))
    assert cross_ratio(A, B, C, D) == pytest.approx(-1.0, rel=1e-8)
    H = random_homography(rng)
    pts = np.stack([A, B, C, D])
    assume(np.all(to_homogeneous(pts) @ H.T[:, 2] > 0.05))
    A2, B2, C2, D2 = apply_h(H, pts)
    D2h = harmonic_conjugate(A2, B2, C2)
    np.testing.assert_allclose(from_homogeneous(D2h), D2, rtol=1e-6, atol=1e-6 * np.abs(D2).max())


# ------------------------------------------------------------------------------------------- rays
@FAST
@given(seed=seeds)
def test_ray_plane_intersection(seed):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    offset = rng.uniform(-100, 100)
    o = rng.normal(size=(10, 3)) * 50
    d = rng.normal(size=(10, 3))
    d = np.where((np.abs(d @ n) < 0.05)[:, None], d + n, d)
    X, s = ray_plane_intersection(o, d, n, offset)
    np.testing.assert_allclose(X @ n + offset, 0, atol=1e-9)
    np.testing.assert_allclose(X, o + s[:, None] * d, atol=1e-9)


def test_ray_plane_parallel_and_behind():
    n, offset = np.array([0.0, 0.0, 1.0]), -10.0           # the plane z = 10
    X, s = ray_plane_intersection(np.zeros((3, 3)), [[0, 0, 1.0], [1.0, 0, 0], [0, 0, -2.0]], n, offset)
    np.testing.assert_allclose(X[0], [0, 0, 10.0])
    assert s[0] == pytest.approx(10.0)
    assert np.isnan(s[1]) and np.all(np.isnan(X[1]))
    assert s[2] == pytest.approx(-5.0)                       # behind the origin: negative parameter


@FAST
@given(seed=seeds)
def test_closest_point_to_intersecting_rays_is_exact(seed):
    rng = np.random.default_rng(seed)
    X0 = rng.normal(size=3) * 100
    C = rng.normal(size=(5, 3)) * 300
    d = (X0 - C) * rng.uniform(0.1, 3, (5, 1))
    X, dist = closest_point_to_rays(C, d)
    np.testing.assert_allclose(X, X0, atol=1e-8)
    assert dist.max() < 1e-8


def test_closest_point_minimises_squared_distances():
    rng = np.random.default_rng(4)
    C = rng.normal(size=(6, 3)) * 300
    d = rng.normal(size=3) * 50 - C + rng.normal(size=(6, 3)) * 20
    w = rng.uniform(0.5, 2, 6)
    X, dist = closest_point_to_rays(C, d, weights=w)

    def cost(Y):
        r = Y - C
        dn = d / np.linalg.norm(d, axis=1, keepdims=True)
        return float(np.sum(w * np.sum((r - (r * dn).sum(1, keepdims=True) * dn) ** 2, 1)))

    c0 = cost(X)
    assert c0 == pytest.approx(float(np.sum(w * dist**2)), rel=1e-10)
    for e in np.r_[np.eye(3), -np.eye(3)]:
        assert cost(X + 1e-3 * e) > c0


def test_closest_point_degenerate():
    with pytest.raises(DegenerateGeometryError, match="parallel"):
        closest_point_to_rays([[0, 0, 0], [10, 0, 0], [0, 5, 0]], [[0, 0, 1], [0, 0, 1], [0, 0, -2]])
    with pytest.raises(DegenerateGeometryError, match="at least 2 rays, got 1"):
        closest_point_to_rays([[0, 0, 0]], [[0, 0, 1]])


def test_pose_from_vectors_equals_from_vector_row_by_row():
    from sightline.geometry import Pose

    rng = np.random.default_rng(4)
    v = np.c_[rng.normal(size=(7, 3)), rng.normal(size=(7, 3)) * 100]
    v[0, :3] = 0.0
    batch = Pose.from_vectors(v)
    assert len(batch) == 7 and Pose.from_vectors(np.zeros((0, 6))) == ()
    for p, row in zip(batch, v):
        q = Pose.from_vector(row)
        np.testing.assert_array_equal(p.R, q.R)
        np.testing.assert_array_equal(p.t, q.t)
        np.testing.assert_array_equal(p.rvec, q.rvec)
        np.testing.assert_array_equal(p.vector, row)
        assert not p.R.flags.writeable and not p.t.flags.writeable
    v[1, 0] = 5.0                                  # the poses do not follow their input
    assert batch[1].rvec[0] != 5.0
    with pytest.raises(ShapeError):
        Pose.from_vectors(np.zeros((3, 5)))
    with pytest.raises(SightlineError, match="finite"):
        Pose.from_vectors(np.full((1, 6), np.nan))
