"""The realistic fringe renderer and the error-budget experiment (issue 14), on tiny units."""

import numpy as np
import pytest

from sightline.detect.fringe import PatternSet, decode
from sightline.errors import SightlineError
from sightline.synth import fringe as sf
from sightline.synth import fringe_realism as fr


@pytest.fixture(scope="module")
def small():
    return sf.demo_unit((120, 96), (480, 320)), PatternSet(480, 320, 4, 16.0), sf.step_scene(5.0)


def test_no_source_is_the_ideal_renderer(small):
    unit, ps, scene = small
    a = sf.render_fringe(unit, scene, ps, noise=0, blur=0.8, dtype=np.float32, cameras=[0])
    b = fr.render_realistic(unit, scene, ps, fr.ErrorSources(noise_grey=0), dtype=np.float32, cameras=[0])
    assert max(np.abs(a.images[0][n] - b.images[0][n]).max() for n in ps.frame_names) < 1e-3


def test_sources_change_the_phase_as_physics_says(small):
    unit, ps, scene = small
    base = fr.ErrorSources(noise_grey=0)

    def err(src):
        r = fr.render_realistic(unit, scene, ps, src, dtype=np.float32, cameras=[0])
        d = decode(r.images[0], ps)
        ok = d.mask & np.isfinite(r.truth[0].u)
        return np.sqrt(np.mean((d.u - r.truth[0].u)[ok] ** 2))

    e0 = err(base)
    assert err(fr.one_source("projector_gamma", base)) > 1.2 * e0       # γ: a periodic phase error
    assert abs(err(fr.one_source("vignetting", base)) - e0) < 0.02 * e0  # a gain: the phase ignores it
    with pytest.raises(SightlineError):
        fr.one_source("thermal")
    with pytest.raises(SightlineError):
        fr.ErrorSources(scatter_um=-1)


def test_tiny_error_budget_experiment(capsys):
    from sightline.cli import main
    from sightline.experiments import fringe_realistic as F
    from sightline.synth.fringe_rig import Optics

    r = F.reproduce(optics=Optics(image_size=(200, 150), pixel_pitch_mm=0.0256), budget=False, compensation=False)
    d = r.to_dict()
    assert {"before", "after"} <= set(d["residual_um"]) and {"none", "all"} <= set(d["error_budget_um"])
    b = d["error_budget_um"]
    assert b["all"]["before"] > b["none"]["before"] > 0 and b["all"]["excess_before"] > 0
    assert "realistic fringe unit" in F.format_table(r)
    assert main(["reproduce", "echigo", "--realistic"]) == 2
