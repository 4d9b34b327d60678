import doctest
from pathlib import Path

from conftest import SAMPLE
from drogue import api

ROOT = Path(__file__).resolve().parents[1]


def test_front_door_names_resolve_and_work_together():
    assert all(hasattr(api, name) for name in api.__all__)
    camera = api.load_camera()
    pitch, yaw = api.pixels_to_angles(camera, api.angles_to_pixels(camera, 24.0, -12.0))
    assert abs(pitch - 24.0) < 1e-8 and abs(yaw + 12.0) < 1e-8


def test_the_front_doors_example_runs(tmp_path, monkeypatch):
    # the docstring tracks the bundled sample, simulates from its start, compares and reports, from the repository's root;
    # here its relative paths land in a scratch folder, with the sample the other tests track (its first 400 frames) linked
    # in the bundled one's place
    (tmp_path / "videos").mkdir()
    (tmp_path / "videos" / "pa1_sample.mov").symlink_to(SAMPLE)
    monkeypatch.chdir(tmp_path)
    failures, tried = doctest.testmod(api, optionflags=doctest.ELLIPSIS, report=True)
    assert tried >= 15 and failures == 0
    assert (tmp_path / "out" / "api_report" / "report.html").is_file()
