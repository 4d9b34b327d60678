"""The start: confirmed over the next frames by the canopies' centres of symmetry, against the sample's truth."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest

from conftest import SAMPLE
from drogue.tracking.finding.detect import find_drogues
from drogue.tracking.finding.start import CONFIRM_FRAMES, CONFIRM_PX, StartConfirmation
from drogue.tracking.vent.geometry import vent_geometry
from drogue.tracking.vent.structure import FilmNoise


@pytest.fixture(scope="module")
def sample_frames() -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(SAMPLE))
    frames = [capture.read()[1] for _ in range(CONFIRM_FRAMES + 1)]
    capture.release()
    return frames


def test_a_true_start_is_found_again_on_the_next_frames_where_the_vents_are(sample_frames, camera, vehicle):
    truth = pd.read_csv(SAMPLE.with_name("pa1_sample.truth.csv"))
    noise = FilmNoise(sample_frames[0])
    detections = find_drogues(sample_frames[0], camera, vehicle, 0, noise)
    start = StartConfirmation([[(d.u_px, d.v_px) for d in detections]], [d.score for d in detections])
    geometry = [vent_geometry(camera, vehicle, c) for c in range(len(vehicle.chutes))]
    for f in range(1, CONFIRM_FRAMES):
        assert not start.confirmed
        assert start.found_again(sample_frames[f], geometry, noise)
    assert start.confirmed and len(start.positions) == CONFIRM_FRAMES
    for f, positions in enumerate(start.positions):
        for c, chute in enumerate(vehicle.chutes):
            error = np.hypot(positions[c][0] - truth[f"{chute.name}_u_px"][f], positions[c][1] - truth[f"{chute.name}_v_px"][f])
            assert error < 1.0, (f, chute.name, error)  # each centre of symmetry on its vent (0.2-0.7 px here)


def test_a_start_on_the_sky_is_not_found_again_and_a_wrong_motion_fails_it(sample_frames, camera, vehicle):
    noise = FilmNoise(sample_frames[0])
    geometry = [vent_geometry(camera, vehicle, c) for c in range(len(vehicle.chutes))]
    detections = find_drogues(sample_frames[0], camera, vehicle, 0, noise)
    vents, scores = [(d.u_px, d.v_px) for d in detections], [d.score for d in detections]
    on_the_sky = StartConfirmation([[vents[0], (900.0, 300.0)]], scores)  # chute 2 "started" on open sky
    assert not on_the_sky.found_again(sample_frames[1], geometry, noise)
    # a start whose motion says the vents go where they do not: found on frame 1, not where frame 2 is predicted
    moving = StartConfirmation([vents], scores)
    assert moving.found_again(sample_frames[1], geometry, noise)
    moving.positions[-2] = [(u - 3 * CONFIRM_PX, v) for u, v in moving.positions[-2]]  # as if they came from 36 px left
    assert not moving.found_again(sample_frames[2], geometry, noise)
    # both chutes on one canopy: the other chute's canopy is not this one's
    same = StartConfirmation([[vents[0], (vents[0][0] + 3.0, vents[0][1])]], scores)
    assert not same.found_again(sample_frames[1], geometry, noise)


def _first_frame_of_look(seed: int, camera, vehicle):
    """Frame 0 of a random-look film (its canopies scaled by the look) and its truth row."""
    from drogue import synth

    spec = synth.SynthSpec(preset="pa1", frames=1, seed=seed, clock=synth.FilmClock(200.0, synth.PA1_FILM_START_S, 40854.89), look="random")
    film = synth.plan_film(spec, camera, vehicle, look=synth.film_look("pa1", "random", seed))
    return next(iter(synth.render_frames(film, 1))), film.truth.iloc[0], film.look_family


@pytest.mark.parametrize(("seed", "said"), [(1, ""), (11, "at least"), (14, "about")])
def test_canopies_not_the_vehicle_files_size_are_said_at_the_start(camera, vehicle, seed, said):
    """Seed 1's look has canopies 0.86 of the file's (within what is not said), seed 11's about twice them (1.99x),
    seed 14's half (0.49x): the two are said in one line, with the size found and the size expected; the first is not."""
    from drogue.tracking.finding.start import canopy_sizes, size_mismatch

    image, truth, _ = _first_frame_of_look(seed, camera, vehicle)
    vents = [(truth[f"{c.name}_u_px"], truth[f"{c.name}_v_px"]) for c in vehicle.chutes]
    sizes = canopy_sizes(image, camera, vehicle, vents)
    for c, size in zip(vehicle.chutes, sizes):  # the outermost clean ring is the rim here, to 2 %
        assert size.measured_px == pytest.approx(truth[f"{c.name}_diameter_px"], rel=0.02)
        assert size.expected_px == pytest.approx(123.65, abs=0.01)
    note = size_mismatch(sizes, vehicle)
    if not said:
        assert note == ""
    else:
        assert note.startswith(f"the canopies on the first frame measure {said} ") and "px across, the vehicle file's" in note
        assert note.endswith("give the film's own with --vehicle") and "124 px" in note
