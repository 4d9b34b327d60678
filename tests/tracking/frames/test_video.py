"""The video stage: frame-accurate decoding."""

from __future__ import annotations

import cv2
import numpy as np

from drogue import synth
from drogue.tracking.frames.video import FilmReader


def test_the_reader_gives_every_frame_in_order_as_opencv_decodes_it(tmp_path, camera, vehicle):
    path = tmp_path / "clean.mov"
    synth.write_film(synth.plan_film(synth.SynthSpec(preset="clean", frames=12, seed=3), camera, vehicle), path)
    capture = cv2.VideoCapture(str(path))
    reference = [capture.read()[1] for _ in range(12)]
    assert not capture.read()[0]
    reader = FilmReader(path)
    frames = list(reader)
    assert [f.index for f in frames] == list(range(12)) and reader.report.complete and reader.report.frames_read == 12
    for frame, expected in zip(frames, reference):
        np.testing.assert_array_equal(frame.image, expected)  # the same pixels, frame for frame
    assert reader.report.duplicated_frames() == [] and reader.report.timestamp_faults == []


def test_frames_read_from_a_seek_are_the_frames_decoded_in_order(tmp_path, camera, vehicle, monkeypatch):
    import pytest

    from drogue.errors import DrogueError
    from drogue.tracking.frames import video

    path = tmp_path / "clean.mov"
    synth.write_film(synth.plan_film(synth.SynthSpec(preset="clean", frames=12, seed=3), camera, vehicle), path)
    capture = cv2.VideoCapture(str(path))
    reference = [capture.read()[1] for _ in range(12)]
    frames = video.read_film_frames(path, 5, 8)
    assert [(f.index, f.video_index) for f in frames] == [(5, 5), (6, 6), (7, 7), (8, 8)]
    for frame, expected in zip(frames, reference[5:9]):
        np.testing.assert_array_equal(frame.image, expected)
    # film frames with a pulldown's repeated video frame 2 left out: film frame 3 is video frame 4
    assert [(f.index, f.video_index) for f in video.read_film_frames(path, 1, 3, skip=[2])] == [(1, 1), (2, 3), (3, 4)]
    # a container whose seek lands elsewhere (its timestamp says so) is decoded from its start: the same frames
    real = video._decoded
    monkeypatch.setattr(video, "_decoded", lambda *a, check_seek, **k: None if check_seek else real(*a, check_seek=False, **k))
    for frame, expected in zip(video.read_film_frames(path, 5, 8), reference[5:9]):
        np.testing.assert_array_equal(frame.image, expected)
    with pytest.raises(DrogueError, match=r"clean.mov: video frame 12 could not be decoded \(film frames 10..13 asked for\)"):
        video.read_film_frames(path, 10, 13)


def test_an_h264_films_repeated_exposures_are_found_and_its_quiet_frames_are_not(tmp_path, camera, vehicle):
    """H.264's rate control smooths the grain harder on some frames (the bundled sample's quietest change by a fifth of
    its median): those are not repeats; the exposures scanned twice (0.7 % of it) are. The sample and a film whose
    exposures 15 and 33 were scanned twice, both in H.264."""
    from conftest import SAMPLE

    spec = synth.SynthSpec(preset="pa1", frames=48, seed=1, perturbations=synth.Perturbations(duplicated_exposures=(15, 33)))
    path = tmp_path / "twice.mov"
    synth.write_film(synth.plan_film(spec, camera, vehicle), path, workers=2, codec="h264", crf=23)
    for film, repeated in ((path, [16, 35]), (SAMPLE, [])):
        reader = FilmReader(film)
        for _ in reader:
            pass
        assert reader.report.duplicated_frames() == repeated, film
