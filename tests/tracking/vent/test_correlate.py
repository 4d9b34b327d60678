"""The correlation tracker's drift control and uncertainty, against the synthetic renderer's truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from drogue import synth
from drogue.tracking.finding.detect import expected_sizes_px
from drogue.tracking.status import Status
from drogue.tracking.vent.correlate import CanopyAnchor, TrackerSettings, VentTracker
from drogue.tracking.vent.geometry import vent_geometry


def _track_off_the_vent(
    camera, vehicle, settings: TrackerSettings, frames: int = 40, offset_px: tuple[float, float] = (3.0, -2.6)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chute 1 tracked on harsh frames from a start ``offset_px`` off its vent (4 px by default), with
    the vent-edge fit never accepted (as when grain hides the hole): per frame after the first, the
    error and the reported sigma, pixels, and the status."""
    film = synth.plan_film(synth.SynthSpec(preset="harsh", frames=frames, seed=7), camera, vehicle)
    renderer = synth.SceneRenderer(film.camera_true, vehicle, film.look, 7)
    truth = film.truth
    name = vehicle.chutes[0].name

    def vent(f):
        return truth[f"{name}_u_px"][f] + truth.weave_dx_px[f], truth[f"{name}_v_px"][f] + truth.weave_dy_px[f]

    tracker = VentTracker(name, settings, geometry=vent_geometry(camera, vehicle, 0))
    u, v = vent(0)
    tracker.start(renderer.render(film.plan, 0), 0, u + offset_px[0], v + offset_px[1])
    errors, sigmas, statuses = [], [], []
    for f in range(1, frames):
        sample = tracker.step(renderer.render(film.plan, f), f)
        errors.append(np.hypot(sample.u_px - vent(f)[0], sample.v_px - vent(f)[1]))
        sigmas.append(sample.sigma_px)
        statuses.append(sample.status)
    return np.array(errors), np.array(sigmas), np.array(statuses)


@pytest.fixture
def no_fit(camera, vehicle) -> TrackerSettings:
    """Tracker settings under which the vent-edge fit is never accepted (as when grain hides the hole)."""
    _, vent_px = expected_sizes_px(camera, vehicle)
    return replace(TrackerSettings(), vent_diameter_px=vent_px, refine_max_shift_px=0.0)


def test_the_canopys_centre_of_symmetry_pulls_a_creeping_track_back_onto_the_vent(camera, vehicle, no_fit):
    anchored, anchored_sigma, _ = _track_off_the_vent(camera, vehicle, no_fit)
    adrift, adrift_sigma, _ = _track_off_the_vent(camera, vehicle, replace(no_fit, canopy_anchor=CanopyAnchor(after_frames=10**6)))
    assert np.median(adrift[5:20]) > 3.0  # the keyframe cut off the vent stays off it (and is lost later)
    assert np.median(anchored[-15:]) < 2.0 and np.isfinite(anchored_sigma).all()  # the anchor brings it back and keeps it
    # without a fit the uncertainty grows with the frames matched since; the anchor bounds it
    assert adrift_sigma[15] > 2 * adrift_sigma[2] and anchored_sigma[-1] < adrift_sigma[15]


def test_the_centre_of_symmetry_pulls_back_a_start_nearly_a_vent_diameter_off(camera, vehicle, no_fit):
    # a start decided on one bad frame can be 13 px off (harsh seed 3's first frame); the canopy's
    # centre of symmetry near such a track lies about that far from it, within CanopyAnchor.reach_px
    anchored, _, status = _track_off_the_vent(camera, vehicle, no_fit, offset_px=(10.0, -8.0))
    adrift, _, _ = _track_off_the_vent(camera, vehicle, replace(no_fit, canopy_anchor=CanopyAnchor(after_frames=10**6)), offset_px=(10.0, -8.0))
    assert np.median(anchored[:5]) > 10.0
    back = np.argmax(anchored < 2.0)  # pulled back in one step, and held from then on: never lost, never far
    assert 0 < back < 15 and (status[back:] == Status.TRACKED).all() and anchored[back:].max() < 1.8  # reaches 1.2 px
    assert np.median(adrift[-15:]) > 5.0
