"""The video stage: frame-accurate decoding."""

from __future__ import annotations

import cv2
import numpy as np

from drogue import synth
from drogue.tracking.video import FilmReader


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
