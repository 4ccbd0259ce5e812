"""Targets: spec parsing (with units), helpful errors, feature points and ids."""

from __future__ import annotations

import numpy as np
import pytest

from sightline.errors import TargetSpecError
from sightline.targets import Checkerboard, DotGrid, parse_length, parse_target, target_from_dict


@pytest.mark.parametrize("text", ["30", "30mm", "0.03m", "3cm", "30 mm", "30000um", "30000µm", "3e1", "3.0e1mm"])
def test_lengths_in_millimetres(text):
    assert parse_length(text, "square size") == pytest.approx(30.0, rel=1e-12)


@pytest.mark.parametrize("spec", ["checkerboard:9x6:30", "checkerboard:9x6:30mm", "checkerboard:9x6:0.03m",
                                  "checkerboard:9x6:3cm", "chessboard:9X6:30", "Checkerboard:9×6:30",
                                  " checkerboard: 9 x 6 :30mm "])
def test_checkerboard_specs(spec):
    t = parse_target(spec)
    assert isinstance(t, Checkerboard)
    assert (t.cols, t.rows, t.unit) == (9, 6, "mm")
    assert t.square == pytest.approx(30.0)


def test_dot_grid_specs():
    t = parse_target("dots:5x4:5:2.5")
    assert isinstance(t, DotGrid) and (t.cols, t.rows) == (5, 4)
    assert t.pitch == 5.0 and t.dot_diameter == 2.5
    t = parse_target("dots:7x7:1cm")
    assert t.pitch == 10.0 and t.diameter is None and t.dot_diameter == 5.0
    assert parse_target("dots:3x3:2mm:1000um").dot_diameter == pytest.approx(1.0)


@pytest.mark.parametrize("spec, message", [
    ("checkerboard", "not of the form KIND:..., e.g. checkerboard:9x6:30"),
    ("", "not of the form KIND"),
    ("checkerboard:9x6", "checkerboard spec is checkerboard:COLSxROWS:SQUARE, got 'checkerboard:9x6'"),
    ("checkerboard:9x6:30:2", "checkerboard:COLSxROWS:SQUARE"),
    ("checkerboard:9by6:30", "expected COLSxROWS like 9x6 .* got '9by6'"),
    ("checkerboard:9x:30", "expected COLSxROWS"),
    ("checkerboard:1x6:30", "at least 2x2 features, got 1x6"),
    ("checkerboard:9x6:-30", "square size must be a positive length like 30, 30mm or 0.03m, got '-30'"),
    ("checkerboard:9x6:0", "square size must be positive, got '0'"),
    ("checkerboard:9x6:30in", "square size must be a positive length"),
    ("checkerboard:9x6:thirty", "square size must be a positive length"),
    ("dots:5x5", "dot grid spec is dots:COLSxROWS:PITCH\\[:DIAMETER\\]"),
    ("dots:5x5:5:6", "dot diameter 6 must be smaller than the pitch 5"),
    ("dots:5x5:5:0mm", "diameter must be positive"),
    ("hexgrid:9x6:30", "unknown target kind 'hexgrid' in 'hexgrid:9x6:30'; known: checkerboard, dots"),
])
def test_bad_specs_say_what_is_wrong(spec, message):
    with pytest.raises(TargetSpecError, match=message):
        parse_target(spec)


def test_non_string_spec():
    with pytest.raises(TargetSpecError, match="not of the form"):
        parse_target(42)
    assert issubclass(TargetSpecError, ValueError)


@pytest.mark.parametrize("target", [Checkerboard(9, 6, 30.0), DotGrid(5, 4, 7.5, 3.0)])
def test_points_and_ids_layout(target):
    n = target.cols * target.rows
    assert target.n_features == n
    np.testing.assert_array_equal(target.ids, np.arange(n))
    P = target.points()
    assert P.shape == (n, 3) and P.dtype == float
    pitch = getattr(target, "square", None) or target.pitch
    np.testing.assert_array_equal(P[0], [0, 0, 0])
    np.testing.assert_array_equal(P[1], [pitch, 0, 0])                    # x along the columns
    np.testing.assert_array_equal(P[target.cols], [0, pitch, 0])          # y along the rows
    np.testing.assert_array_equal(P[-1], [(target.cols - 1) * pitch, (target.rows - 1) * pitch, 0])
    assert np.all(P[:, 2] == 0)
    # row-major ids: id = row * cols + col
    ids = np.array([7, 0, 13])
    r, c = np.divmod(ids, target.cols)
    np.testing.assert_array_equal(target.points(ids), np.c_[c * pitch, r * pitch, np.zeros(3)])


@pytest.mark.parametrize("target", [Checkerboard(9, 6, 30.0), DotGrid(5, 4, 7.5, 3.0), DotGrid(3, 3, 4.0)])
def test_dict_and_spec_round_trips(target):
    d = target.to_dict()
    back = target_from_dict(d)
    assert back.to_dict() == d
    assert parse_target(target.spec()).to_dict() == d


def test_target_from_bad_dict():
    with pytest.raises(TargetSpecError, match="unknown target kind 'ring'"):
        target_from_dict({"kind": "ring"})
    with pytest.raises(TargetSpecError, match="malformed target description"):
        target_from_dict({"kind": "checkerboard", "cols": 9})
    with pytest.raises(TargetSpecError, match="malformed target description"):
        target_from_dict({"cols": 9})


def test_checkerboard_colours():
    t = Checkerboard(4, 3, 10.0)
    s = t.square
    assert t.color(np.array(-s / 2), np.array(-s / 2)) == 0.0      # the corner square next to (-s, -s) is black
    assert t.color(np.array(s / 2), np.array(-s / 2)) == 1.0
    assert t.color(np.array(s / 2), np.array(s / 2)) == 0.0
    assert t.color(np.array(-1.5 * s), np.array(0.0)) == 1.0        # outside the pattern: white
    # every inner corner has the four colours around it alternating
    e = 1e-3
    for x, y in t.points()[:, :2]:
        q = t.color(np.array([x - e, x + e, x + e, x - e]), np.array([y - e, y - e, y + e, y + e]))
        assert list(q) in ([0, 1, 0, 1], [1, 0, 1, 0])
    assert t.extent == (-s, 4 * s, -s, 3 * s)


def test_dot_colours():
    t = DotGrid(3, 3, 10.0, 4.0)
    P = t.points()
    assert np.all(t.color(P[:, 0], P[:, 1]) == 0.0)
    assert np.all(t.color(P[:, 0] + 1.9, P[:, 1]) == 0.0)
    assert np.all(t.color(P[:, 0] + 2.1, P[:, 1]) == 1.0)
    assert t.color(np.array(5.0), np.array(5.0)) == 1.0
