"""Pulldown transfers: the top field, the 2:3 cadence, repeated frames, on small exact films and arrays."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from drogue.tracking.frames.telecine import field_cadence, scan_pulldown
from drogue.tracking.frames.video import top_field


def test_the_top_field_keeps_the_even_lines_and_interpolates_the_odd_ones():
    image = np.arange(6 * 3, dtype=np.uint8).reshape(6, 3) * 10
    out = top_field(image)
    np.testing.assert_array_equal(out[0::2], image[0::2])
    np.testing.assert_array_equal(out[1], (image[0].astype(int) + image[2] + 1) // 2)
    np.testing.assert_array_equal(out[5], image[4])  # the last odd line copies the line above
    colour = np.stack([image] * 3, axis=-1)
    np.testing.assert_array_equal(top_field(colour)[..., 1], out)


@pytest.mark.parametrize("first, top_phase, shape", [("top", 2, "tff"), ("bottom", 4, "bff")])
def test_the_cadence_is_found_from_the_fields_changes_within_each_frame(first, top_phase, shape):
    rng = np.random.default_rng(1)
    n = 50
    top, bottom = rng.uniform(2, 8, n), None
    bottom = top * rng.uniform(0.9, 1.1, n)
    k = np.arange(n)
    repeat_top, repeat_bottom = (k % 5 == 2), (k % 5 == 4)
    if first == "bottom":
        repeat_top, repeat_bottom = repeat_bottom, repeat_top
    top[repeat_top] *= 0.15
    bottom[repeat_bottom] *= 0.15
    assert field_cadence(top, bottom) == (2, top_phase)
    assert field_cadence(top * rng.uniform(0.9, 1.1, n), top) is None  # progressive: the fields change alike
    assert field_cadence(top[:12], bottom[:12]) is None  # fewer than three cycles


def _film(path, frames: list[np.ndarray], fps: float = 30000 / 1001) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, frames[0].shape[1::-1])
    for image in frames:
        writer.write(image)
    writer.release()


def _mix(top: np.ndarray, bottom: np.ndarray) -> np.ndarray:
    out = top.copy()
    out[1::2] = bottom[1::2]
    return out


@pytest.fixture(scope="module")
def film_frames() -> list[np.ndarray]:
    """40 film frames: grain, and a bright square moving 3 px a frame."""
    rng = np.random.default_rng(7)
    frames = []
    for f in range(40):
        image = np.clip(rng.normal(110, 12, (96, 128, 3)), 0, 255).astype(np.uint8)
        image[30:50, 10 + 3 * f : 30 + 3 * f] = 230
        frames.append(image)
    return frames


def test_a_progressive_pulldown_loses_no_film_frame_and_repeats_none(tmp_path, film_frames):
    video = []
    for g in range(0, 40, 4):
        a, b, c, d = film_frames[g : g + 4]
        video += [a, b, b, c, d]  # 4 film frames in 5 video frames
    _film(tmp_path / "p.avi", video)
    found = scan_pulldown(tmp_path / "p.avi")
    assert found.repeated_frames == tuple(range(2, 50, 5)) and found.combed_frames == () and found.film_frames == 40
    assert found.warnings() == []


@pytest.mark.parametrize("order", ["top", "bottom"])
def test_a_field_pulldown_is_found_and_deinterlaced_to_each_film_frame_once(tmp_path, film_frames, order):
    video = []
    for g in range(0, 40, 4):
        a, b, c, d = film_frames[g : g + 4]
        video += [a, b, _mix(b, c), _mix(c, d), d] if order == "top" else [a, b, _mix(c, b), _mix(d, c), d]
    path = tmp_path / f"{order}.avi"
    _film(path, video)
    left = scan_pulldown(path)
    assert left.repeated_frames == () and left.combed_frames == tuple(sorted([*range(2, 50, 5), *range(3, 50, 5)]))
    assert "20 of 50 frames are interlaced (combed: a field pulldown" in left.warnings()[0] and "--deinterlace" in left.warnings()[0]
    done = scan_pulldown(path, deinterlace=True)
    # top field first: B/C's top is B again; bottom first: D/D's top is D again
    assert done.repeated_frames == tuple(range(2 if order == "top" else 4, 50, 5)) and done.film_frames == 40
    assert done.warnings() == []


def test_a_progressive_pulldowns_repeats_keep_to_its_cadence_and_a_quiet_frame_is_not_one():
    from drogue.tracking.frames.telecine import progressive_repeats

    change = np.ones(40)
    change[2::5] = 0.22  # a repeat every fifth frame, re-encoded from an H.264 scan: a fifth of the median change
    change[13] = 0.2  # an H.264 scan's quiet frame, off the cadence
    assert progressive_repeats(change).tolist() == list(range(2, 40, 5))
    plain = np.ones(40)
    plain[[13, 14]] = 0.2  # a plain transfer of that scan: its quiet frames are no repeats
    plain[30] = 0.05  # a frame scanned twice is
    assert progressive_repeats(plain).tolist() == [30]
