"""The video stage: frame-accurate decoding."""

from __future__ import annotations

import cv2
import numpy as np

from drogue import synth
from drogue.video import FilmReader


def test_the_reader_decodes_every_frame_as_opencv_does_on_any_thread_count(tmp_path, camera, vehicle):
    path = tmp_path / "clean.mov"
    synth.write_film(synth.plan_film(synth.SynthSpec(preset="clean", frames=12, seed=3), camera, vehicle), path)
    capture = cv2.VideoCapture(str(path))
    reference = [capture.read()[1] for _ in range(12)]
    assert not capture.read()[0]
    for threads in (None, 1, 4):
        frames = list(FilmReader(path, decoder_threads=threads))
        assert [f.index for f in frames] == list(range(12))
        for frame, expected in zip(frames, reference):
            np.testing.assert_array_equal(frame.image, expected)  # the same pixels, frame for frame
