"""The canopy's centre of symmetry and the canopy finder, against the synthetic renderer's truth, on several looks."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from drogue import synth
from drogue.tracking.finding.detect import expected_sizes_px
from drogue.tracking.vent.geometry import vent_geometry
from drogue.tracking.vent.structure import FilmNoise
from drogue.tracking.vent.symmetry import CANOPY_MIN_SCORE, CanopyImage, canopy_fit, centre_of_symmetry, explained_shares, find_canopies


def _frame(camera, vehicle, look: str, seed: int, preset: str = "pa1", frame: int = 0):
    """A rendered frame of a film of that look (grey when the look is monochrome), its vehicle and the vents' truth."""
    film = synth.plan_film(synth.SynthSpec(preset=preset, frames=frame + 1, seed=seed, look=look, allow_out_of_frame=True), camera, vehicle)
    image = synth.SceneRenderer(film.camera_true, film.vehicle, film.look, seed).render(film.plan, frame)
    if not film.look.colour:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    t = film.truth
    vents = [
        (t.loc[frame, f"{c.name}_u_px"] + t.loc[frame, "weave_dx_px"], t.loc[frame, f"{c.name}_v_px"] + t.loc[frame, "weave_dy_px"])
        for c in film.vehicle.chutes
    ]
    return image, film.vehicle, vents


def test_rings_plus_gores_explain_all_of_an_additive_pattern_even_with_samples_missing():
    radii, angles = np.meshgrid(np.linspace(0, 1, 28), np.linspace(0, 2 * np.pi, 96, endpoint=False), indexing="ij")
    pattern = (3 * radii**2 + np.sign(np.sin(12 * angles)))[None].astype(np.float32)
    share, _ = explained_shares(pattern)
    assert share[0] == pytest.approx(1.0, abs=1e-6)
    cut = pattern.copy()
    cut[:, 20:, 10:40] = np.nan  # part of the canopy out of the frame
    assert explained_shares(cut)[0][0] == pytest.approx(1.0, abs=1e-3)
    noisy = pattern + np.random.default_rng(1).normal(0, 1, pattern.shape).astype(np.float32)
    assert 0.3 < explained_shares(noisy)[0][0] < 0.8  # the noise is not explained
    mostly_out = pattern.copy()
    mostly_out[:, :, :60] = np.nan
    assert explained_shares(mostly_out)[0][0] == 0.0  # too little in view to judge


def test_centre_of_symmetry_finds_the_vent_from_a_guess_a_vent_off(camera, vehicle):
    image, vehicle, vents = _frame(camera, vehicle, "pa1", 7)
    geometry = vent_geometry(camera, vehicle, 0)
    canopy = CanopyImage(image, FilmNoise(image))
    for u, v in vents:
        for du, dv in [(8, -6), (-10, 3)]:
            centre = centre_of_symmetry(canopy, u + du, v + dv, lambda a, b: geometry(a, b).canopy_grid_px, reach_px=12)
            assert math.hypot(centre.u_px - u, centre.v_px - v) < 0.15  # reaches 0.09
            assert centre.fit.score > 0.8
            assert 0 < centre.sigma_px < 0.15


@pytest.mark.parametrize("look", ["pa1", "orange-white", "grey-white", "one-colour", "faint-vent"])
def test_both_canopies_are_found_whatever_the_look(camera, vehicle, look):
    for seed in (5, 6):
        image, film_vehicle, vents = _frame(camera, vehicle, look, seed)
        geometry = vent_geometry(camera, film_vehicle, 0)
        found = find_canopies(
            image, (0, 0, image.shape[1], image.shape[0]), geometry, expected_sizes_px(camera, film_vehicle)[1], FilmNoise(image), len(vents)
        )
        assert len(found) == len(vents), f"{look} seed {seed}"
        for u, v in vents:
            assert min(math.hypot(c.u_px - u, c.v_px - v) for c in found) < 0.85, f"{look} seed {seed}"  # reaches 0.57


@pytest.mark.parametrize("grey", [False, True])
def test_canopies_are_found_in_heavy_grain_in_colour_and_in_grey(camera, vehicle, grey):
    film = synth.plan_film(synth.SynthSpec(preset="harsh", frames=60, seed=7), camera, vehicle)
    renderer = synth.SceneRenderer(film.camera_true, vehicle, film.look, 7)
    geometry = vent_geometry(camera, vehicle, 0)
    _, vent_px = expected_sizes_px(camera, vehicle)
    errors = []
    for f in range(0, 60, 6):
        image = renderer.render(film.plan, f)
        if grey:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        found = find_canopies(image, (0, 0, image.shape[1], image.shape[0]), geometry, vent_px, FilmNoise(image), 2)
        t = film.truth
        for c in vehicle.chutes:
            u, v = t.loc[f, f"{c.name}_u_px"] + t.loc[f, "weave_dx_px"], t.loc[f, f"{c.name}_v_px"] + t.loc[f, "weave_dy_px"]
            errors.append(min((math.hypot(k.u_px - u, k.v_px - v) for k in found), default=np.inf))
    errors = np.array(errors)
    # 20 vents on 10 frames, from the whole frame: colour 20 within 3 px (median 0.44), grey 17 (median 0.5)
    assert (errors < 3).sum() >= (13 if grey else 18)
    assert np.median(errors) < 0.75


def test_no_canopy_is_found_in_an_empty_sky(camera, vehicle):
    rng = np.random.default_rng(3)
    rows = np.linspace(150, 200, 1080)[:, None, None]
    sky = np.clip(rows + np.array([40.0, 0.0, -60.0]) + rng.normal(0, 3, (1080, 1920, 3)), 0, 255).astype(np.uint8)
    geometry = vent_geometry(camera, vehicle, 0)
    assert find_canopies(sky, (0, 0, 1920, 1080), geometry, expected_sizes_px(camera, vehicle)[1], FilmNoise(sky), 2) == []
    canopy = CanopyImage(sky, FilmNoise(sky))
    assert canopy_fit(canopy.samples(1600, 500, geometry(1600, 500).canopy_grid_px)).score < CANOPY_MIN_SCORE
