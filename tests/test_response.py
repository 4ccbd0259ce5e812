"""Projector response (issue 14): the model, the phase-error table, calibration from frames, the CLI."""

import json

import numpy as np
import pytest

from sightline.detect.fringe import PatternSet, decode
from sightline.detect.fringe_response import (compensate_decoding, flat_level, linearity_check,
                                              response_from_flat_frames, response_from_gamma_frame)
from sightline.errors import FileFormatError, SightlineError
from sightline.models.response import ProjectorResponse
from sightline.synth import fringe as sf


def _decoded_with_gamma(c, gamma, steps, period):
    th = 2 * np.pi * (c + 0.5) / period
    d = 2 * np.pi * np.arange(steps) / steps
    I = (0.5 + 0.5 * np.cos(th[:, None] - d)) ** gamma
    phi = np.arctan2(I @ np.sin(d), I @ np.cos(d))
    return c + period / (2 * np.pi) * np.angle(np.exp(1j * (phi - th)))


@pytest.mark.parametrize("steps", [3, 4, 5])
def test_lookup_table_removes_the_gamma_phase_error(steps):
    c = np.linspace(0, 80, 2001)
    cm = _decoded_with_gamma(c, 2.2, steps, 16.0)
    r = ProjectorResponse.from_gamma(2.2)
    assert np.abs(cm - c).max() > 2e-3
    assert np.abs(r.correct_coordinate(cm, 16.0, steps) - c).max() < 1e-4
    lin = ProjectorResponse.from_gamma(1.0)
    assert lin.max_phase_error(steps) < 1e-9
    np.testing.assert_allclose(lin.correct_coordinate(cm, 16.0, steps), cm, atol=1e-9)


def test_inverse_round_trip_file_and_bad_input():
    r = ProjectorResponse(np.linspace(0, 1, 12), np.linspace(0, 1, 12) ** 1.8, "x")
    y = np.linspace(0, 1, 50)
    np.testing.assert_allclose(r(r.inverse(y)), y, atol=1e-3)
    assert abs(r.gamma - 1.8) < 1e-6
    r2 = ProjectorResponse.from_dict(json.loads(json.dumps(r.to_dict())))
    np.testing.assert_allclose(r2.response, r.response)
    with pytest.raises(FileFormatError):
        ProjectorResponse.from_dict({"schema": "nope"})
    with pytest.raises(SightlineError):
        ProjectorResponse([0.0, 2.0], [0.0, 1.0])
    assert flat_level("flat_0.25") == 0.25 and abs(flat_level("flat_064") - 64 / 255) < 1e-12
    assert flat_level("phase_x_00") is None


def test_calibration_from_gamma_and_flat_frames_and_compensation():
    unit = sf.demo_unit((160, 160), (1280, 800), field_mm=6.4)
    ps = PatternSet(1280, 800, 4, 16.0)
    scene = sf.plane_scene()
    r = sf.render_fringe(unit, scene, ps, gamma=2.2, cameras=[0], dtype=np.float32)
    frames, truth = r.images[0], r.truth[0]
    dec = decode(frames, ps)
    resp = response_from_gamma_frame(frames, ps, dec)
    assert abs(resp.gamma - 2.2) < 0.02
    assert linearity_check(resp, ps)["needs_compensation"]
    ok = dec.mask & np.isfinite(truth.u)
    before = np.sqrt(np.mean((dec.u - truth.u)[ok] ** 2))
    comp = compensate_decoding(dec, resp, ps)
    after = np.sqrt(np.mean((comp.u - truth.u)[ok] ** 2))
    assert before > 0.01 and after < before / 5
    flats = {}
    for lvl in (0.0, 0.25, 0.5, 0.75, 1.0):
        flats[f"flat_{lvl:.2f}"] = sf.render_fringe(unit, scene, ps, gamma=2.2, cameras=[0], frames=["white"],
                                                    dtype=np.float32,
                                                    drive=lambda p, lvl=lvl: np.full_like(p, lvl)).images[0]["white"]
    rf = response_from_flat_frames(flats)
    assert abs(float(rf(0.5)) - 0.5 ** 2.2) < 0.01
    lin = ProjectorResponse.from_gamma(1.0)
    assert not linearity_check(lin, ps)["needs_compensation"]


def test_cli_calibrate_response_and_scan_with_it(tmp_path, capsys):
    from sightline.cli import main

    out = tmp_path / "sf"
    assert main(["synth", "fringe", "--out", str(out), "--camera-size", "160x128", "--projector", "400x256",
                 "--scene", "plane", "--gamma", "2.2", "--noise", "0"]) == 0
    capsys.readouterr()
    rfile = tmp_path / "resp.json"
    assert main(["calibrate-response", str(out / "capture"), "-o", str(rfile), "--json"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert abs(j["response"]["gamma"] - 2.2) < 0.05 and j["check"]["needs_compensation"] is True
    assert set(j["cameras"]) == {"cam0", "cam1", "cam2", "cam3"}
    assert main(["scan", str(out / "rig.json"), str(out / "capture"), "-o", str(tmp_path / "c.ply"),
                 "--response", str(rfile)]) == 0
    assert main(["patterns", "--projector", "64x40", "--out", str(tmp_path / "pat"), "--response", str(rfile)]) == 0
    man = json.loads((tmp_path / "pat" / "patterns.json").read_text())
    assert man["predistorted"]["response"]["schema"] == "sightline.response/1"
    capsys.readouterr()
    # read as if a camera saw the drive images: their response is g^-1, gamma ≈ 1/2.2
    assert main(["calibrate-response", str(tmp_path / "pat"), "--json"]) == 0
    assert abs(json.loads(capsys.readouterr().out)["response"]["gamma"] - 1 / 2.2) < 0.05
    (tmp_path / "empty").mkdir()
    assert main(["calibrate-response", str(tmp_path / "empty")]) == 2
    assert "error:" in capsys.readouterr().err
