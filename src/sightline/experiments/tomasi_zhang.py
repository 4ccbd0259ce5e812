"""Tomasi & Zhang, "How to rotate a camera": Fig. 2, the centering procedure, Tables 2–3.

Everything in the simulator (:mod:`sightline.synth.stage_rig`), from rendered, noisy images through
our own detection and calibration:

1. **Fig. 2**: the misalignment model (paper's law-of-cosines form, D → ∞, and the exact two-ray
   angle with D = 4500 mm) for r = 0.01, 0.03, 0.1, 0.3, 1 mm, d = 175 mm, φ0 = 0.
2. **Calibration** of the paper's camera (:func:`sightline.synth.stage_rig.paper_camera`) from
   rendered checkerboard views (Heikkilä–Silvén, ``radial2``): the model used to turn the
   centering images' edge pixels into rays.
3. **Centering** from an eccentricity of a few mm, by the paper's binary search and by the
   least-squares fit, each on a fresh rig (same start), near card at 175 mm, far wall at 4500 mm.
4. **Validation** (Tables 2–3): a 10 × 7 checkerboard of 30 mm squares at 290 mm, pans 0, +5, +15,
   −5, −15° about the stage axis with the center of projection where the least-squares centering
   left it; Heikkilä–Silvén calibration from those five images; centers ``C_k`` and pans.
5. **Eccentric mount** (5 mm fore–aft): the same validation; the eccentricity from the axis fit to
   the calibrated poses (:func:`sightline.stage.axis_from_poses`).

The choices the paper leaves open are in :data:`CHOICES`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.calibrate.heikkila import calibrate_heikkila, rotation_validation
from sightline.detect.corners_tz import detect_chessboard_tz
from sightline.observations import Observations, View
from sightline.stage import (MisalignmentMeter, axis_from_poses, center_binary, center_least_squares,
                             paper_misalignment)
from sightline.synth.stage_rig import PAPER_PIXEL_PITCH_MM, StageRig, board_facing_camera, paper_camera
from sightline.targets import Checkerboard

FIG2_R_MM = (0.01, 0.03, 0.1, 0.3, 1.0)
FIG2_D_MM, FIG2_DFAR_MM = 175.0, 4500.0
PANS_DEG = (0.0, 5.0, 15.0, -5.0, -15.0)
BOARD = (10, 7, 30.0)
BOARD_DISTANCE_MM = 290.0
INITIAL_ECCENTRICITY_MM = (2.5, -3.0)          # (lateral, fore–aft) at translation-stage zero
ECCENTRIC_MOUNT_MM = 5.0
#: board poses (rotation vectors, rad) and distances for the intrinsic calibration before centering
CAL_TILTS = ((0.5, 0, 0), (-0.5, 0, 0), (0, 0.5, 0), (0, -0.5, 0), (0.35, 0.35, 0.3), (-0.35, 0.35, -0.3),
             (0.35, -0.35, 0.2), (-0.35, -0.35, -0.2))
PAPER = {"fig2_alpha_deg_at_120_r0.1": 0.05, "center_spread_mm": 0.12, "pan_error_deg": 0.04,
         "table2_pans_deg": [0.0, 4.9877, 15.0096, -5.0368, -15.038]}

CHOICES = {
    "pixel_pitch": f"{PAPER_PIXEL_PITCH_MM * 1000:.2f} µm square cells (the paper's 8.8 × 6.6 mm sensor read as "
                   "640 × 480): fy = f/pitch = 394.71 px, fx = su·fy = 400.44 px (su scales u, the paper's Eq. 12)",
    "distortion": "radial2, k1 = −0.0067 mm⁻² · f², k2 = 0.0001 mm⁻⁴ · f⁴ (the paper's calibrated values in "
                  "normalized units: −0.197, 0.087; about −11 % radial displacement in the corners)",
    "photometry": "supersample 4, Gaussian blur σ = 0.7 px, noise σ = 1 gray level, black 0.1 / white 0.9",
    "board": f"{BOARD[0]} × {BOARD[1]} inner corners, {BOARD[2]:g} mm squares (70 corners; the paper's ≈ 235 do "
             "not fit in the ±15° views whole, and our finder needs whole boards), centered on the optical axis "
             f"at {BOARD_DISTANCE_MM:g} mm, parallel to the sensor at pan 0",
    "pans": "about the stage axis (world Y, down), positive = optical axis turning toward the camera's +x",
    "validation_calibration": "Heikkilä–Silvén radial2 from the five pan images alone (Zhang start, engine); the "
                              "same with 8 extra tilted-board views is reported beside it",
    "corners": "our chessboard finder; refined by the paper's 5×5 filter + 24×4 fit ('tz') or by our X-junction "
               "fit ('sightline', default)",
    "centering_scene": "near card edge 175 mm from the axis, below the camera; far wall edge 4500 mm; the card is "
                       "aligned with the far edge at the start and never moved again",
    "binary": "rounds of three images at −35°, 0, +35°; per axis a move of ±step by the response's sign; first "
              "step 4 mm, halved per round; stop when the step is below 0.03 mm",
    "least_squares": "five images at −35, −17.5, 0, 17.5, 35°; exact model fitted by the engine; move by −ê; "
                     "stop when |ê| < 0.05 mm or no component is significant (2σ)",
}


@dataclass(frozen=True)
class TomasiZhangResult:
    """The reproduction's figures (:func:`reproduce`).

    Parameters
    ----------
    fig2 : dict
        Fig. 2's curves (:func:`fig2_curves`).
    calibration : dict
        The intrinsic calibration from tilted views (views, rms, camera, std, true camera).
    centering : dict
        Per procedure (``binary``, ``least_squares``) the centering run and final eccentricity.
    validation : dict
        Tables 2–3 at the centered position (:class:`RotationValidation` plus the axis fit).
    eccentric : dict
        The eccentric-mount case (empty with ``fast``).
    corners : dict
        Spread, pan error and rms per corner refinement.
    choices, paper : dict
        The choices the paper leaves open, and its figures.
    """

    fig2: dict = field(default_factory=dict)
    calibration: dict = field(default_factory=dict)
    centering: dict = field(default_factory=dict)
    validation: dict = field(default_factory=dict)
    eccentric: dict = field(default_factory=dict)
    corners: dict = field(default_factory=dict)
    choices: dict = field(default_factory=lambda: dict(CHOICES))
    paper: dict = field(default_factory=lambda: dict(PAPER))

    def to_dict(self) -> dict:
        """The JSON form (``sightline reproduce tomasi-zhang --json``).

        Returns
        -------
        dict
            One key per field, the values as they are (plain dicts already).
        """
        return {"fig2": self.fig2, "calibration": self.calibration, "centering": self.centering,
                "validation": self.validation, "eccentric": self.eccentric, "corners": self.corners,
                "choices": self.choices, "paper": self.paper}


def fig2_curves(step_deg: float = 1.0) -> dict:
    """Fig. 2 (a) and (b): α(φ) for each r (law of cosines and exact), α(r) at φ = 180°."""
    phi = np.arange(0.0, 360.0 + step_deg / 2, step_deg)
    curves, exact = {}, {}
    for r in FIG2_R_MM:
        curves[f"{r:g}"] = np.degrees(paper_misalignment(r, np.radians(phi), FIG2_D_MM)).tolist()
        exact[f"{r:g}"] = np.degrees(paper_misalignment(r, np.radians(phi), FIG2_D_MM, FIG2_DFAR_MM)).tolist()
    rr = np.linspace(0.0, 1.0, 101)
    return {"d_mm": FIG2_D_MM, "D_mm": FIG2_DFAR_MM, "phi0_deg": 0.0, "phi_deg": phi.tolist(), "curves": curves,
            "curves_exact": exact,
            "alpha_deg_at_120_r0.1": float(np.degrees(paper_misalignment(0.1, np.radians(120), FIG2_D_MM))),
            "alpha_deg_at_120_r0.1_exact": float(np.degrees(paper_misalignment(0.1, np.radians(120), FIG2_D_MM,
                                                                                 FIG2_DFAR_MM))),
            "vs_r_at_180": {"r_mm": rr.tolist(),
                            "alpha_deg": np.degrees(paper_misalignment(rr, np.pi, FIG2_D_MM)).tolist()}}


def plot_fig2(fig2: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for r, ys in fig2["curves"].items():
        a.plot(fig2["phi_deg"], ys, label=f"r = {r} mm")
        a.plot(fig2["phi_deg"], fig2["curves_exact"][r], "k:", lw=0.8)
    a.set_xlabel("φ (degrees)"); a.set_ylabel("α (degrees)"); a.set_xlim(0, 360); a.set_ylim(0, 0.7)
    a.set_title("(a) misalignment vs stage angle (dotted: exact, D = 4500 mm)"); a.legend(fontsize=8)
    b.plot(fig2["vs_r_at_180"]["r_mm"], fig2["vs_r_at_180"]["alpha_deg"])
    b.set_xlabel("r (mm)"); b.set_ylabel("α (degrees)"); b.set_title("(b) misalignment vs r at φ = 180°")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _detect(img, target, name, refine):
    ids, px, _ = detect_chessboard_tz(img, target, refine=refine)
    return View(name, ids, px)


def _validate(rig, target, refine, extra_views=(), model="radial2"):
    board = board_facing_camera(target, BOARD_DISTANCE_MM)
    views = [_detect(rig.render_board(target, board, angle=np.radians(p)), target, f"pan{p:+g}", refine)
             for p in PANS_DEG]
    obs = Observations(target, rig.camera.image_size, tuple(views) + tuple(extra_views))
    cal = calibrate_heikkila(obs, model)
    n = len(PANS_DEG)
    val = rotation_validation(cal.poses[:n], PANS_DEG)
    ax = axis_from_poses(cal.poses[:n])
    truth = rig.eccentricity
    out = val.to_dict()
    out.update({"rms_px": cal.rms, "camera": cal.model.as_dict(), "views": len(obs.views),
                "corners_per_view": [len(v) for v in views],
                "su": cal.model.get("fx") / cal.model.get("fy"),
                "f_mm": cal.model.get("fy") * PAPER_PIXEL_PITCH_MM,
                "axis_fit": ax.to_dict(), "true_eccentricity_mm": float(np.hypot(*truth)),
                "true_eccentricity_vector_mm": truth.tolist()})
    return out, cal


def reproduce(trials: int = 1, seed: int = 0, progress=None, refine: str = "sightline", fast: bool = False,
              fig2_png=None) -> TomasiZhangResult:
    """Run the whole reproduction (about a minute). ``fast`` skips the eccentric-mount case and the
    extra-views variant (for tests)."""
    steps = 5 if fast else 7
    centering, eccentric = {}, {}

    def tick(i, label):
        if progress is not None:
            progress(i, steps, label)

    fig2 = fig2_curves()
    if fig2_png is not None:
        plot_fig2(fig2, fig2_png)
    target = Checkerboard(*BOARD)
    tick(0, "calibration")
    # 1. intrinsic calibration from tilted-board views (camera on the stage at angle 0)
    rig0 = StageRig(paper_camera(), mount_offset=(INITIAL_ECCENTRICITY_MM[0], 0.0, INITIAL_ECCENTRICITY_MM[1]),
                    seed=seed)
    cal_views = []
    for i, tl in enumerate(CAL_TILTS):
        board2 = board_facing_camera(target, 330.0, tilt=tl)
        try:
            cal_views.append(_detect(rig0.render_board(target, board2, angle=0.0), target, f"tilt{i}", refine))
        except Exception:          # a board the finder misses is skipped, as in any calibration set
            continue
    cal = calibrate_heikkila(Observations(target, rig0.camera.image_size, tuple(cal_views)), "radial2")
    true = paper_camera()
    calibration = {"views": len(cal_views), "rms_px": cal.rms, "camera": cal.model.as_dict(),
                       "std": cal.std, "true_camera": true.as_dict()}
    meter = MisalignmentMeter(cal.model)
    # 2. centering, both procedures from the same start
    for i, (name, fn) in enumerate((("binary", center_binary), ("least_squares", center_least_squares))):
        tick(1 + i, f"centering ({name})")
        rig = StageRig(paper_camera(), mount_offset=(INITIAL_ECCENTRICITY_MM[0], 0.0, INITIAL_ECCENTRICITY_MM[1]),
                       seed=seed + 1 + i)
        e0 = float(np.hypot(*rig.eccentricity))
        run = fn(rig, meter, rig.near_distance, rig.far_distance)
        d = run.to_dict()
        d.update({"initial_eccentricity_mm": e0, "final_eccentricity_mm": float(np.hypot(*rig.eccentricity)),
                  "final_eccentricity_vector_mm": rig.eccentricity.tolist()})
        centering[name] = d
        if name == "least_squares":
            centered = rig
    # 3. validation at the centered position
    tick(3, "validation")
    val, _ = _validate(centered, target, refine)
    validation = val
    tick(4, "validation (tz corners)")
    val_tz, _ = _validate(centered, target, "tz")
    corners = {"tz": {k: val_tz[k] for k in ("center_spread_mm", "pan_error_deg", "rms_px", "pans_deg")},
                   refine: {k: val[k] for k in ("center_spread_mm", "pan_error_deg", "rms_px", "pans_deg")}}
    if not fast:
        tick(5, "validation (+ tilted views)")
        val_x, _ = _validate(centered, target, refine, extra_views=cal_views)
        validation["with_extra_views"] = {k: val_x[k] for k in ("center_spread_mm", "pan_error_deg", "rms_px",
                                                                     "pans_deg", "views")}
        tick(6, "eccentric mount")
        rig_e = StageRig(paper_camera(), mount_offset=(0.0, 0.0, ECCENTRIC_MOUNT_MM), seed=seed + 7)
        ve, _ = _validate(rig_e, target, refine)
        est = ve["axis_fit"]["magnitude_mm"]
        eccentric = {"true_eccentricity_mm": ECCENTRIC_MOUNT_MM, "estimated_eccentricity_mm": est,
                         "relative_error": abs(est - ECCENTRIC_MOUNT_MM) / ECCENTRIC_MOUNT_MM,
                         "center_spread_mm": ve["center_spread_mm"], "pan_error_deg": ve["pan_error_deg"],
                         "axis_fit": ve["axis_fit"], "centers_mm": ve["centers_mm"], "pans_deg": ve["pans_deg"]}
    tick(steps, "done")
    return TomasiZhangResult(fig2=fig2, calibration=calibration, centering=centering, validation=validation,
                             eccentric=eccentric, corners=corners)


def format_table(res: TomasiZhangResult) -> str:
    f = res.fig2
    lines = ["Tomasi & Zhang, How to rotate a camera — reproduced in the simulator", "",
             f"Fig. 2: alpha at phi = 120 deg, r = 0.1 mm: {f['alpha_deg_at_120_r0.1']:.4f} deg (law of cosines, "
             f"D -> inf), {f['alpha_deg_at_120_r0.1_exact']:.4f} deg (exact, D = 4500 mm); paper ~0.05", ""]
    c = res.calibration
    lines.append(f"Calibration (radial2, {c['views']} tilted views): rms {c['rms_px']:.3f} px; "
                 + ", ".join(f"{k} {v:.4g} (true {c['true_camera'][k]:.4g})" for k, v in c["camera"].items()
                             if k != "skew"))
    lines += ["", "Centering          initial |e| (mm)  final |e| (mm)  moves  images"]
    for name, d in res.centering.items():
        lines.append(f"  {name:<16} {d['initial_eccentricity_mm']:>14.3f}  {d['final_eccentricity_mm']:>14.4f}"
                     f"  {d['moves']:>5d}  {d['images']:>6d}")
    v = res.validation
    lines += ["", "Validation (Tables 2-3), five pan images, Heikkila-Silven radial2:",
              "  cam  pan cmd   pan (deg)   error (deg)   C_k - centroid (mm)"]
    for i, p in enumerate(PANS_DEG):
        dd = v["displacements_mm"][i]
        lines.append(f"  {i + 1:>3}  {p:>+7.1f}  {v['pans_deg'][i]:>+10.4f}  {v['pan_errors_deg'][i]:>+11.4f}   "
                     f"({dd[0]:+.4f}, {dd[1]:+.4f}, {dd[2]:+.4f})")
    lines.append(f"  center spread {v['center_spread_mm']:.4f} mm (paper <= 0.12), pan error {v['pan_error_deg']:.4f} "
                 f"deg (paper <= 0.04); true |e| {v['true_eccentricity_mm']:.4f} mm; f = {v['f_mm']:.4f} mm, "
                 f"su = {v['su']:.4f}")
    if "with_extra_views" in v:
        x = v["with_extra_views"]
        lines.append(f"  with 8 extra tilted views: spread {x['center_spread_mm']:.4f} mm, pan error "
                     f"{x['pan_error_deg']:.4f} deg")
    for k, d in res.corners.items():
        lines.append(f"  corners '{k}': spread {d['center_spread_mm']:.4f} mm, pan error {d['pan_error_deg']:.4f} deg, "
                     f"rms {d['rms_px']:.3f} px")
    if res.eccentric:
        e = res.eccentric
        lines += ["", f"Eccentric mount {e['true_eccentricity_mm']:g} mm: estimated {e['estimated_eccentricity_mm']:.3f} "
                  f"mm (error {100 * e['relative_error']:.1f} %), center spread {e['center_spread_mm']:.3f} mm, "
                  f"pan error {e['pan_error_deg']:.4f} deg"]
    lines += ["", "choices the paper leaves open:"] + [f"  {k}: {v}" for k, v in res.choices.items()]
    return "\n".join(lines)
