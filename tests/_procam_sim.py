"""A simulated camera + projector unit looking at a board in several poses (the test oracle of calibrate-procam).

Per pose: the board's reflectance seen by the camera (anti-aliased, sightline.synth.render_coverage), the
projector pixel each camera pixel's ray meets on the board plane, and the opencv-graycode frames the camera
records (ambient + gain × reflectance × projector pixel lit, blurred white frame, Gaussian noise).
"""

from __future__ import annotations

import numpy as np

from sightline.detect.graycode import decode_graycode, graycode_bits
from sightline.geometry import Pose, matrix_from_rotvec
from sightline.models import CameraModel
from sightline.synth.render import render_coverage
from sightline.targets import Checkerboard

CAM = CameraModel.create("opencv5", (800, 600), fx=1000.0, fy=1002.0, cx=405.0, cy=296.0, k1=-0.12, k2=0.1,
                         p1=4e-4, p2=-3e-4)
PROJ_SIZE = (512, 384)
PROJ = CameraModel.create("opencv5", PROJ_SIZE, fx=700.0, fy=703.0, cx=250.0, cy=300.0, k1=-0.05, k2=0.04,
                          p1=6e-4, p2=-2e-4)
PROJ_FROM_CAM = Pose.from_rvec([0.12, -0.27, 0.01], [160.0, -10.0, 15.0])
BOARD = Checkerboard(9, 7, 20.0)


def _rays(model):
    w, h = model.image_size
    yy, xx = np.mgrid[0:h, 0:w]
    return model.unproject(np.stack([xx, yy], -1).astype(float))


def simulate_unit(seed, n_poses=6, noise=1.0, blur=0.7):
    """(name, GrayCodeMaps) per pose and the true board poses."""
    import cv2

    rng = np.random.default_rng(seed)
    rays = _rays(CAM)
    P = BOARD.points()
    centre = P.mean(0)
    nc, nr = graycode_bits(PROJ_SIZE)
    out, poses = [], []
    while len(out) < n_poses:
        rv = np.r_[rng.uniform(-0.45, 0.45, 2), rng.uniform(-0.3, 0.3)]
        d = rng.uniform(420, 560)
        c = np.array([rng.uniform(-0.06, 0.06) * d, rng.uniform(-0.05, 0.05) * d, d])
        R = matrix_from_rotvec(rv)
        t = c - R @ centre
        uv_c = CAM.project(P, rv, t)
        uv_p = PROJ.project(PROJ_FROM_CAM.apply(P @ R.T + t))
        if not (np.all(np.isfinite(uv_c)) and np.all((uv_c > 30) & (uv_c < np.array(CAM.image_size) - 30))
                and np.all(np.isfinite(uv_p)) and np.all((uv_p > 20) & (uv_p < np.array(PROJ_SIZE) - 20))):
            continue
        albedo = render_coverage(CAM, rv, t, BOARD, supersample=3, background=0.0)
        # projector pixel of each camera pixel: its ray on the board plane (camera frame: n·X = n·t)
        n = R[:, 2]
        lam = (n @ t) / (rays @ n)
        X = rays * lam[..., None]
        uvp = PROJ.project(PROJ_FROM_CAM.apply(X.reshape(-1, 3))).reshape(X.shape[:2] + (2,))
        ok = np.all(np.isfinite(uvp), -1) & (lam > 0)
        col = np.where(ok, np.floor(uvp[..., 0] + 0.5), -1).astype(int)
        row = np.where(ok, np.floor(uvp[..., 1] + 0.5), -1).astype(int)
        inside = (col >= 0) & (col < PROJ_SIZE[0]) & (row >= 0) & (row < PROJ_SIZE[1])
        gc, gr = col ^ (col >> 1), row ^ (row >> 1)
        refl = 0.08 + 0.84 * albedo
        amb, gain = 8.0, 220.0
        frames = []

        def shot(lit, b=0.0):
            img = amb + gain * refl * (lit & inside)
            if b:
                img = cv2.GaussianBlur(img, (0, 0), b)
            return np.clip(np.round(img + noise * rng.standard_normal(img.shape)), 0, 255).astype(np.uint8)

        for j in range(nc):
            bit = ((gc >> (nc - 1 - j)) & 1).astype(bool)
            frames += [shot(bit, blur), shot(~bit, blur)]
        for j in range(nr):
            bit = ((gr >> (nr - 1 - j)) & 1).astype(bool)
            frames += [shot(bit, blur), shot(~bit, blur)]
        frames += [shot(np.ones_like(inside), blur), shot(np.zeros_like(inside))]
        name = f"pose_{len(out)}"
        out.append((name, decode_graycode(frames, PROJ_SIZE, source=name)))
        poses.append(Pose(R, t))
    return out, poses


def z_scores(res):
    """Errors / std of every free intrinsic of both devices and of the projector's pose."""
    z = []
    for d, truth in zip(res.stereo.devices, (CAM, PROJ)):
        z += [(d.model.get(k) - truth.get(k)) / d.std[k] for k in truth.param_names if d.std[k] > 0]
    p = res.stereo.poses[1]
    return np.array(z + list((p.pose.vector - PROJ_FROM_CAM.vector) / p.std))


def study(seeds=range(10)):
    """calibrate-procam on simulated units: per seed rms, σ̂ and max |z|; all z-scores."""
    from sightline.calibrate.procam import calibrate_procam

    rows, zs = [], []
    for s in seeds:
        caps, _ = simulate_unit(s)
        res = calibrate_procam(caps, BOARD, PROJ_SIZE)
        z = z_scores(res)
        zs.append(z)
        rows.append({"seed": s, "rms_px": res.rms, "sigma": res.stereo.sigma, "max_abs_z": float(np.abs(z).max()),
                     "board_decoded": float(np.mean([p.board_decoded_fraction for p in res.observations.poses]))})
    return rows, np.concatenate(zs)


if __name__ == "__main__":                  # PYTHONPATH=src python tests/_procam_sim.py [N]
    import sys

    rows, z = study(range(int(sys.argv[1]) if len(sys.argv) > 1 else 10))
    for r in rows:
        print(r)
    print(f"{z.size} z-scores: max |z| {np.abs(z).max():.2f}, std {z.std():.2f}, within 3 sigma {np.mean(np.abs(z) <= 3):.3f}")
