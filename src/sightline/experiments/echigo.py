"""Echigo 1990, Section 6.2 / Table 1: simulation of the line method against Tsai's point method.

Set-up given by the paper: the camera of its first real experiment (θ = 61.44°, φ = −35.42°,
ψ = 18.55°, lens center T = (−600.80, 469.74, −389.93) mm, f = 4154.09 px, aspect x:y =
0.975757:1); five lines parallel to X and five parallel to Y in the X–Y plane, five parallel to Y
and five parallel to Z in the Y–Z plane; points projected along each line with independent uniform
noise in [−n, n] px on each coordinate; each image line fitted by least squares; evaluation by the
distance between the projections of the 10 mm grid intersections on the X–Y and Y–Z planes through
the recovered and the true camera (max and mean); Tsai's single-plane method on the intersections of
the same lines.

Every choice the paper leaves open is in :data:`CHOICES` (and printed by ``sightline reproduce
echigo``). Nothing here is tuned to the paper's figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.calibrate.echigo import LineFamily, calibrate_echigo, pinhole_model
from sightline.calibrate.tsai import TsaiSensor, calibrate_tsai
from sightline.errors import SightlineError
from sightline.geometry import fit_line, intersect_lines, matrix_from_euler
from sightline.targets import parse_target

#: the paper's camera (first real experiment)
PAPER_CAMERA = {"theta_deg": 61.44, "phi_deg": -35.42, "psi_deg": 18.55, "T_mm": [-600.80, 469.74, -389.93],
                "f_px": 4154.09, "aspect": 0.975757}
#: the paper's Table 1 (px)
PAPER_TABLE = {1: {"echigo": {"max": 0.569, "mean": 0.246}, "tsai": {"max": 1.415, "mean": 0.369}},
               2: {"echigo": {"max": 1.817, "mean": 0.510}, "tsai": {"max": 2.868, "mean": 0.847}},
               3: {"echigo": {"max": 1.549, "mean": 0.618}, "tsai": {"max": 4.113, "mean": 1.073}}}
TARGET_SPEC = "linegrid:xy=10x5,yz=10x5"
IMAGE_SIZE = (512, 480)
CENTER = ((IMAGE_SIZE[0] - 1) / 2, (IMAGE_SIZE[1] - 1) / 2)
POINT_STEP_MM = 1.0

CHOICES = {
    "aspect": "aspect ratio a = fx/fy = 0.975757 (the paper's x:y), fx = a·f, fy = f = 4154.09 px",
    "image": f"{IMAGE_SIZE[0]}x{IMAGE_SIZE[1]} px, image center (u0, v0) = ({CENTER[0]}, {CENTER[1]}) (exact, known "
             "to both methods); the grid projects inside it",
    "object": f"{TARGET_SPEC}: lines at 10, 20, 30, 40, 50 mm on 60 mm plates; each line spans its plate 0…60 mm",
    "points_per_line": f"every {POINT_STEP_MM:g} mm along the line, 61 points, none dropped at the image border",
    "noise": "independent uniform noise in [-n, n] px on u and v of every projected point (numpy default_rng(seed + "
             "trial))",
    "line_fit": "total least squares (orthogonal distances) per line",
    "echigo_known_points": "the 50 grid intersections (X-line ∩ Y-line on X–Y, Y-line ∩ Z-line on Y–Z) computed from "
                           "the fitted image lines",
    "echigo_rejection": "threshold 0.5° on the angle between a line and the direction to its family's vanishing "
                        "point, at most 9 rounds (the paper's count), never below 2 lines per family",
    "echigo_reported": "the paper's closed form (no refinement); echigo_refined = the same plus the joint refinement "
                       "(engine) of the point and line-endpoint reprojection errors",
    "tsai": "Tsai's single-plane (coplanar) method as the paper states: the 25 intersections on the X–Y plane "
            "(Z = 0), each projected with its own uniform noise in [-n, n] (same noise model as the line points); "
            "known image center, sx = aspect, dpx = dpy = 1 (so f in px); Willson's stages with the basic "
            "nonlinear step (f, Tz, kappa1 free); evaluated with its kappa1",
    "tsai_full": "Tsai's single-plane method as 'tsai' followed by Willson's full nonlinear optimisation (Rx Ry Rz "
                 "Tx Ty Tz kappa1 f free) with the image center held at its known value and sx fixed (freeing "
                 "Cx, Cy on one plane is ill-conditioned: tens of px); the paper's text describes the two-stage "
                 "method (5-unknown linear stage, then f, Tz by 2-unknown linear + nonlinear), i.e. 'tsai'",
    "tsai_noncoplanar": "for reference: Tsai's non-coplanar method on all 50 noisy intersections (basic step; sx "
                        "from its linear stage)",
    "evaluation": "the 50 intersections of the 10 mm grid at 10…50 mm on the X–Y and Y–Z planes (the noise-free "
                  "line intersections), projected through the recovered and the true model; max and mean distance",
    "statistics": "per noise level: the mean over trials of each trial's max and mean error, and trial 0 alone",
}


def paper_pose():
    """(R_cam_world, t_cam_world, f, aspect) of the paper's camera."""
    c = PAPER_CAMERA
    R_world_cam = matrix_from_euler(np.radians([c["phi_deg"], c["theta_deg"], c["psi_deg"]]), "echigo")
    R = R_world_cam.T
    t = -R @ np.array(c["T_mm"])
    return R, t, c["f_px"], c["aspect"]


def _project(R, t, f, a, center, P):
    q = np.asarray(P, float) @ R.T + t
    return np.stack([a * f * q[:, 0] / q[:, 2] + center[0], f * q[:, 1] / q[:, 2] + center[1]], -1)


@dataclass
class _Acc:
    maxs: list = field(default_factory=list)
    means: list = field(default_factory=list)

    def add(self, e):
        self.maxs.append(float(np.max(e)))
        self.means.append(float(np.mean(e)))

    def stats(self) -> "ErrorStats":
        return ErrorStats(max=float(np.mean(self.maxs)), mean=float(np.mean(self.means)), trial0_max=self.maxs[0],
                          trial0_mean=self.means[0], max_std=float(np.std(self.maxs)),
                          mean_std=float(np.std(self.means)), median_max=float(np.median(self.maxs)),
                          median_mean=float(np.median(self.means)))


@dataclass(frozen=True)
class ErrorStats:
    """One method's errors at one noise level, px.

    Parameters
    ----------
    max, mean : float
        Mean over trials of each trial's max and mean error.
    trial0_max, trial0_mean : float
        Trial 0 alone.
    max_std, mean_std : float
        Standard deviation over trials of the max and of the mean error.
    median_max, median_mean : float
        Median over trials of each trial's max and mean error (robust to the few diverging trials).
    """

    max: float
    mean: float
    trial0_max: float
    trial0_mean: float
    max_std: float
    mean_std: float
    median_max: float = float("nan")
    median_mean: float = float("nan")

    def to_dict(self) -> dict:
        """The JSON form.

        Returns
        -------
        dict
            ``{"max", "mean", "median_max", "median_mean", "trial0": {"max", "mean"}, "max_std", "mean_std"}``.
        """
        return {"max": self.max, "mean": self.mean, "median_max": self.median_max, "median_mean": self.median_mean,
                "trial0": {"max": self.trial0_max, "mean": self.trial0_mean},
                "max_std": self.max_std, "mean_std": self.mean_std}


#: the methods of a Table 1 row, in order
METHODS = ("echigo", "echigo_refined", "tsai", "tsai_full", "tsai_noncoplanar")


@dataclass(frozen=True)
class EchigoRow:
    """One noise level of Table 1.

    Parameters
    ----------
    noise : float
        Half-width of the uniform pixel noise, px.
    trials : int
        Trials that ran to the end.
    echigo, echigo_refined, tsai, tsai_full, tsai_noncoplanar : ErrorStats
        Each method's errors (``tsai_full``: Willson's full optimisation with the image center known).
    paper : dict
        The paper's figures for this noise level (empty if none).
    echigo_lines_rejected_per_trial : float
    """

    noise: float
    trials: int
    echigo: ErrorStats
    echigo_refined: ErrorStats
    tsai: ErrorStats
    tsai_full: ErrorStats
    tsai_noncoplanar: ErrorStats
    paper: dict
    echigo_lines_rejected_per_trial: float

    def to_dict(self) -> dict:
        """The JSON form (the keys of ``sightline reproduce echigo --json``'s rows).

        Returns
        -------
        dict
        """
        d = {"noise": self.noise, "trials": self.trials}
        d.update({m: getattr(self, m).to_dict() for m in METHODS})
        d["paper"] = self.paper
        d["echigo_lines_rejected_per_trial"] = self.echigo_lines_rejected_per_trial
        return d


@dataclass(frozen=True)
class EchigoReproduction:
    """The Table 1 simulation (:func:`reproduce`).

    Parameters
    ----------
    rows : tuple of EchigoRow
        One per noise level.
    setup : dict
        The camera, pose, image size, center, target, trials, seed and choices.
    failures : dict
        Noise level -> messages of the trials that failed.
    """

    rows: tuple
    setup: dict
    failures: dict

    def to_dict(self) -> dict:
        """The JSON form (``sightline reproduce echigo --json``).

        Returns
        -------
        dict
        """
        return {"rows": [r.to_dict() for r in self.rows], "setup": self.setup, "failures": self.failures}


def simulate_trial(noise: float, rng, target=None, pose=None, center=CENTER, *, refine=True):
    """One trial: noisy line points → fitted lines → Echigo; noisy intersections → Tsai. Returns errors."""
    target = target or parse_target(TARGET_SPEC)
    R, t, f, a = pose or paper_pose()
    fams = {k: [] for k in target.families}
    fitted = {}
    for ln in target.lines():
        n = int(round(np.linalg.norm(ln.p1 - ln.p0) / POINT_STEP_MM)) + 1
        s = np.linspace(0.0, 1.0, n)[:, None]
        uv = _project(R, t, f, a, center, ln.p0 + (ln.p1 - ln.p0) * s) + rng.uniform(-noise, noise, (n, 2))
        l = fit_line(uv)
        fitted[ln.id] = l
        fams[ln.family].append((ln.id, l, uv.mean(0), (ln.p0, ln.p1)))
    families = [LineFamily(np.eye(3)["xyz".index(k)], [x[1] for x in v], tuple(f"{k}{x[0]}" for x in v),
                           np.array([x[2] for x in v]), tuple(x[3] for x in v), k) for k, v in fams.items()]
    Pw, pairs, faces = target.intersections()
    h = np.array([intersect_lines(fitted[i], fitted[j]) for i, j in pairs])
    px_lines = h[:, :2] / h[:, 2:3]
    ech = calibrate_echigo(families, Pw, px_lines, center, a, refine=refine, image_size=IMAGE_SIZE)
    true_eval = _project(R, t, f, a, center, Pw)
    out = {"echigo": np.hypot(*(ech.camera_model(IMAGE_SIZE).project(ech.cam_from_world.apply(Pw))
                               - true_eval).T)}
    if refine:
        m = pinhole_model(ech.refined.f, a, center, IMAGE_SIZE)
        out["echigo_refined"] = np.hypot(*(m.project(ech.refined.cam_from_world.apply(Pw))
                                          - true_eval).T)
    # Tsai on noisy intersection points
    px_pts = true_eval + rng.uniform(-noise, noise, true_eval.shape)
    sensor = TsaiSensor(1.0, 1.0, 1.0, 1.0)
    xy = np.array([fc == "xy" for fc in faces])
    Pt = Pw[xy].copy()
    Pt[:, 2] = 0.0
    ts = calibrate_tsai(Pt, px_pts[xy], sensor, center, a, optimize="basic")
    out["tsai"] = np.hypot(*(ts.camera.project(Pw) - true_eval).T)
    tf = calibrate_tsai(Pt, px_pts[xy], sensor, center, a, optimize="full", fix_center=True)
    out["tsai_full"] = np.hypot(*(tf.camera.project(Pw) - true_eval).T)
    tn = calibrate_tsai(Pw, px_pts, sensor, center, a, optimize="basic")
    out["tsai_noncoplanar"] = np.hypot(*(tn.camera.project(Pw) - true_eval).T)
    out["_echigo_result"] = ech
    return out


def reproduce(trials: int = 100, seed: int = 0, noises=(1, 2, 3), progress=None) -> EchigoReproduction:
    """Run the Table 1 simulation: ``trials`` seeds per noise level (≥ 1; the CLI default is 100)."""
    if trials < 1:
        raise SightlineError(f"trials must be at least 1, got {trials}")
    target = parse_target(TARGET_SPEC)
    pose = paper_pose()
    rows, failures = [], {}
    total = len(noises) * trials
    k = 0
    for n in noises:
        accs = {m: _Acc() for m in METHODS}
        fails = 0
        rej = 0
        for tr in range(trials):
            rng = np.random.default_rng([seed, int(round(n * 1000)), tr])
            if progress:                                # the trial now running, k of total done
                progress(k, total, f"±{n} px trial {tr}")
            try:
                e = simulate_trial(n, rng, target, pose)
            except SightlineError as exc:
                fails += 1
                failures.setdefault(str(n), []).append(f"trial {tr}: {exc}")
                continue
            finally:
                k += 1
            rej += len(e["_echigo_result"].rejected)
            for m, acc in accs.items():
                acc.add(e[m])
        rows.append(EchigoRow(noise=n, trials=trials - fails, **{m: acc.stats() for m, acc in accs.items()},
                              paper=PAPER_TABLE.get(n, {}),
                              echigo_lines_rejected_per_trial=rej / max(trials - fails, 1)))
    R, t, f, a = pose
    setup = {"camera": dict(PAPER_CAMERA), "R_cam_world": R.tolist(), "t_cam_world": t.tolist(),
             "image_size": list(IMAGE_SIZE), "center": list(CENTER), "target": TARGET_SPEC,
             "trials": trials, "seed": seed, "choices": CHOICES}
    return EchigoReproduction(tuple(rows), setup, failures)


def format_table(rep: EchigoReproduction) -> str:
    """A plain-text Table 1: measured (mean over trials; trial 0) beside the paper."""
    lines = [f"Echigo 1990 Table 1 — {rep.setup['trials']} trials per noise level (seed {rep.setup['seed']}); px",
             f"{'noise':>6} {'method':<17} {'max':>7} {'mean':>7}   {'trial0 max':>10} {'mean':>6}   "
             f"{'paper max':>9} {'mean':>6}"]
    for r in rep.rows:
        for m in METHODS:
            s = getattr(r, m)
            p = r.paper.get(m)
            ptxt = f"{p['max']:>9.3f} {p['mean']:>6.3f}" if p else f"{'':>9} {'':>6}"
            lines.append(f"{'±' + str(r.noise):>6} {m:<17} {s.max:>7.3f} {s.mean:>7.3f}   "
                         f"{s.trial0_max:>10.3f} {s.trial0_mean:>6.3f}   {ptxt}")
    return "\n".join(lines)
