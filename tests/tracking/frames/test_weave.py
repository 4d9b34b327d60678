"""The gate weave registered against what the frame shows fixed to the camera, scored against the synthetic
film's truth (its weave is drawn per frame and kept)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from drogue import sync as sync_stage
from drogue import synth
from drogue.runfile import read_run
from drogue.tracking.frames.weave import WeaveRegistration, find_fixed_pixels
from drogue.tracking.options import TrackOptions
from drogue.tracking.pipeline import track_film
from drogue.tracking.writer import StoredWeave


@pytest.fixture(scope="module")
def woven(camera, vehicle):
    """A 120-frame `pa1` film (weave 0.15 px, grain 3 levels) rendered in memory, and its frames."""
    film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=120, seed=3), camera, vehicle)
    return film, list(synth.render_frames(film))


def _registered(frames) -> WeaveRegistration:
    weave = WeaveRegistration()
    for image in frames:
        weave.feed(image)
    weave.end_of_film()
    return weave


def test_the_weave_is_registered_against_the_capsules_structure_to_hundredths_of_a_pixel(woven):
    film, frames = woven
    weave = _registered(frames)
    assert weave.registered, weave.reason
    y0, y1, x0, x1 = weave.fixed.box  # the structure in the lower-left corner, nothing of the sky or the drogues
    assert y0 > 0.6 * 1080 and x1 < 0.35 * 1920 and weave.fixed.pixels > 2000
    truth = film.truth[["weave_dx_px", "weave_dy_px"]].to_numpy()
    measured = weave.weave_px(0, len(frames))
    error = np.sqrt(np.mean((measured - (truth - truth.mean(axis=0))) ** 2, axis=0))
    assert truth.std(axis=0).min() > 0.1 and error.max() < 0.02, error  # 0.010-0.013 px measured
    record = weave.record()
    assert record["registered"] and record["fixed_pixels"] == weave.fixed.pixels and record["halves_disagree_px"] < 0.03


def test_nothing_fixed_in_view_registers_nothing_and_says_why(camera, vehicle):
    film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=40, seed=4), camera, vehicle)
    film = replace(film, look=replace(film.look, capsule_structure=False))
    weave = _registered(synth.render_frames(film))
    assert not weave.registered and weave.reason.startswith("no fixed feature in view")
    assert np.array_equal(weave.weave_px(0, 40), np.zeros((40, 2))) and weave.known(40) == 40
    assert weave.record() == {"registered": False, "reason": weave.reason}


def test_the_gate_edge_alone_is_enough(camera, vehicle):
    """A film whose only camera-fixed feature is the gate's edge (an overscanned transfer)."""
    film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=60, seed=5), camera, vehicle)
    film = replace(film, look=replace(film.look, capsule_structure=False, gate_edge_px=24.0))
    frames = list(synth.render_frames(film))
    fixed, reason = find_fixed_pixels([np.asarray(f[..., 1]) for f in frames[:32]])
    assert fixed is not None, reason
    weave = _registered(frames)
    truth = film.truth[["weave_dx_px", "weave_dy_px"]].to_numpy()
    error = np.sqrt(np.mean((weave.weave_px(0, 60) - (truth - truth.mean(axis=0))) ** 2, axis=0))
    assert error.max() < 0.03, error


def test_the_angles_are_made_without_the_weave_and_the_run_file_keeps_it(woven, camera, tmp_path):
    film, _ = woven
    path = tmp_path / "woven.mov"
    synth.write_film(film, path)
    sync = sync_stage.resolve([sync_stage.parse_offset("BET=film+11:20:54.890")], 200.0)
    truth = film.truth
    errors = {}
    for register in (False, True):
        out = tmp_path / f"run_{register}.mcap"
        options = TrackOptions(film_start_s=float(truth.film_time_s[0]), image_every=0, register_weave=register)
        track_film(path, out, camera, film.vehicle, sync, options)
        run = read_run(out)
        angles = run.frame("/drogue/angles")
        d = np.column_stack([angles.pitch_deg - truth.pitch_deg, angles.yaw_deg - truth.yaw_deg])
        errors[register] = float(np.sqrt(np.nanmean(d**2)))
        assert ("/track/weave" in run.topics) == register
    assert errors[True] < 0.5 * errors[False], errors  # the weave was nearly all of the angles' error
    stored = read_run(tmp_path / "run_True.mcap")
    assert stored.metadata["tracking"]["weave"].startswith('{"registered": true')
    table = stored.frame("/track/weave")[["weave_dx_px", "weave_dy_px"]].to_numpy()
    assert len(table) == len(truth) and np.array_equal(StoredWeave(table).weave_px(5, 9), table[5:9])


def test_a_short_film_waits_for_its_end_and_a_long_one_for_its_reference(woven):
    _, frames = woven
    weave = WeaveRegistration(reference_frames=100)
    for k, image in enumerate(frames[:99]):
        weave.feed(image)
        assert weave.known(k + 1) == 0  # the weave's zero not known yet: nothing written
    weave.feed(frames[99])
    assert weave.known(100) == 100 and weave.known(100, ended=True) == 100
    shorter = WeaveRegistration()
    for image in frames[:20]:
        shorter.feed(image)
    assert shorter.known(20) == 0 and shorter.known(20, ended=True) == 0  # not decided until the film's end says so
    shorter.end_of_film()
    assert shorter.known(20, ended=True) == 20
