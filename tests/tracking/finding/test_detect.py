"""The vent-edge fit and the drogue finder, against the synthetic renderer's truth."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from drogue import synth
from drogue.tracking.finding.detect import expected_sizes_px, find_drogues
from drogue.tracking.vent.edge import fit_vent_edge
from drogue.tracking.vent.geometry import vent_geometry


def _frames(camera, vehicle, look, frames=range(0, 120, 12)):
    film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=120, seed=3), camera, vehicle, look=look)
    renderer = synth.SceneRenderer(film.camera_true, vehicle, film.look, 3)
    for f in frames:
        gray = cv2.cvtColor(renderer.render(film.plan, f), cv2.COLOR_BGR2GRAY)
        yield f, gray, film.truth


def _fit_errors(camera, vehicle, look, correct_offset=True):
    _, vent_px = expected_sizes_px(camera, vehicle)
    geometries = [vent_geometry(camera, vehicle, c) for c in range(len(vehicle.chutes))]
    errors = []
    for f, gray, truth in _frames(camera, vehicle, look):
        for c, chute in enumerate(vehicle.chutes):
            u = truth.loc[f, f"{chute.name}_u_px"] + truth.loc[f, "weave_dx_px"]
            v = truth.loc[f, f"{chute.name}_v_px"] + truth.loc[f, "weave_dy_px"]
            g = geometries[c](u + 0.4, v - 0.3)
            fit = fit_vent_edge(gray, u + 0.4, v - 0.3, vent_px, iterations=2, shape=g.shape, exclude_toward=g.confluence_px)
            assert fit is not None, f"frame {f} {chute.name}: no fit"
            offset = g.outline_offset_px if correct_offset else (0.0, 0.0)
            errors.append((c, fit.u_px - offset[0] - u, fit.v_px - offset[1] - v))
    return np.array(errors)


def test_vent_edge_fit_is_within_0_12_px_rms_despite_the_suspension_lines(camera, vehicle):
    errors = _fit_errors(camera, vehicle, synth.PRESETS["pa1"].look)
    for c in range(len(vehicle.chutes)):
        e = errors[errors[:, 0] == c]
        distance = np.hypot(e[:, 1], e[:, 2])
        assert np.sqrt(np.mean(distance**2)) < 0.12 and distance.max() < 0.3  # measured: 0.104 px RMS
        assert np.hypot(e[:, 1].mean(), e[:, 2].mean()) < 0.08  # no pull toward or away from the confluence


def test_outline_offset_removes_the_perspective_bias(camera, vehicle):
    look = replace(synth.PRESETS["pa1"].look, suspension_lines=False)
    corrected = _fit_errors(camera, vehicle, look)
    raw = _fit_errors(camera, vehicle, look, correct_offset=False)
    # off the axis the outline's centre is ~0.1 px from the vent centre's image; corrected, the mean error vanishes
    for c in range(len(vehicle.chutes)):
        bias = np.hypot(*corrected[corrected[:, 0] == c, 1:].mean(axis=0))
        bias_raw = np.hypot(*raw[raw[:, 0] == c, 1:].mean(axis=0))
        assert bias < 0.04 and bias < bias_raw


def test_outline_offset_matches_an_independent_projection(camera, vehicle):
    """The geometry's outline offset against cv2.projectPoints of the same rim circle."""
    from drogue.angles import ray_to_riser_direction
    from drogue.camera import camera_to_body, pixels_to_camera_rays

    u, v = 1634.0, 454.0
    g = vent_geometry(camera, vehicle, 0)(u, v)
    chute, mounting = vehicle.chutes[0], camera.require_mounting()
    ray_b = camera_to_body(camera, pixels_to_camera_rays(camera, np.array([u, v])))
    d = ray_to_riser_direction(mounting.position_m, ray_b / np.linalg.norm(ray_b), chute.attach_point_m, chute.trailing_distance_m)
    vent_b = chute.attach_point_m + chute.trailing_distance_m * d
    a = np.cross(d, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(d, a)
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    rim_b = vent_b + chute.vent_diameter_m / 2 * (np.cos(t)[:, None] * a + np.sin(t)[:, None] * b)
    R = mounting.rotation  # camera -> body
    rvec, _ = cv2.Rodrigues(R.T)
    tvec = -R.T @ mounting.position_m
    rim_px, _ = cv2.projectPoints(rim_b.reshape(-1, 1, 3), rvec, tvec, camera.K, camera.D)
    centre_px, _ = cv2.projectPoints(vent_b.reshape(1, 1, 3), rvec, tvec, camera.K, camera.D)
    (ex, ey), _, _ = cv2.fitEllipse(rim_px.reshape(-1, 2).astype(np.float32))
    expected = (ex - centre_px[0, 0, 0], ey - centre_px[0, 0, 1])
    np.testing.assert_allclose(centre_px.ravel(), [u, v], atol=1e-3)
    np.testing.assert_allclose(g.outline_offset_px, expected, atol=0.01)
    assert np.hypot(*expected) > 0.05  # off the axis it matters at the 0.1 px level


def test_find_drogues_finds_both_vents_near_the_truth(camera, vehicle):
    f, gray, truth = next(_frames(camera, vehicle, synth.PRESETS["pa1"].look, frames=[0]))
    found = find_drogues(gray, camera, vehicle, frame=f)
    assert [d.chute for d in found] == [c.name for c in vehicle.chutes]
    for d in found:
        u = truth.loc[f, f"{d.chute}_u_px"] + truth.loc[f, "weave_dx_px"]
        v = truth.loc[f, f"{d.chute}_v_px"] + truth.loc[f, "weave_dy_px"]
        assert np.hypot(d.u_px - u, d.v_px - v) < 1.0


def _harsh_frames(camera, vehicle, frames, seed=7):
    """Colour frames of the harsh preset (grain 9 levels: the vent hole is buried) with the truth."""
    film = synth.plan_film(synth.SynthSpec(preset="harsh", frames=max(frames) + 1, seed=seed), camera, vehicle)
    renderer = synth.SceneRenderer(film.camera_true, vehicle, film.look, seed)
    for f in frames:
        yield f, renderer.render(film.plan, f), film.truth


def _vents(truth, f, vehicle):
    return [
        (truth.loc[f, f"{c.name}_u_px"] + truth.loc[f, "weave_dx_px"], truth.loc[f, f"{c.name}_v_px"] + truth.loc[f, "weave_dy_px"])
        for c in vehicle.chutes
    ]


@pytest.mark.parametrize("look", ["grey-white", "one-colour"])
def test_find_drogues_starts_by_itself_on_monochrome_film(camera, vehicle, look):
    """The film #17 was filed on: grey and white gores, no dark vent band, no colour (and one of a single tone)."""
    for seed in (1, 2):
        film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=1, seed=seed, look=look), camera, vehicle)
        image = synth.SceneRenderer(film.camera_true, film.vehicle, film.look, seed).render(film.plan, 0)
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        found = find_drogues(gray, camera, film.vehicle)
        assert [d.chute for d in found] == [c.name for c in film.vehicle.chutes]
        for d, (u, v) in zip(found, _vents(film.truth, 0, film.vehicle)):
            assert np.hypot(d.u_px - u, d.v_px - v) < 0.37, f"{look} seed {seed} {d.chute}"  # reaches 0.25


def test_the_riser_tells_which_chute_a_vent_is(camera, vehicle):
    from drogue.tracking.vent.structure import riser_darkness

    canopy_px, _ = expected_sizes_px(camera, vehicle)
    geometries = [vent_geometry(camera, vehicle, c) for c in range(len(vehicle.chutes))]
    right = total = 0
    for f, image, truth in _harsh_frames(camera, vehicle, range(0, 60, 6)):
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        for c, (u, v) in enumerate(_vents(truth, f, vehicle)):
            directions = []
            for g in (geometry(u, v) for geometry in geometries):
                directions.append(np.degrees(np.arctan2(g.confluence_px[1] - v, g.confluence_px[0] - u)))
            darkness = riser_darkness(gray, u, v, canopy_px, directions)
            right += darkness[c] > 20 and darkness[1 - c] < 0.4 * darkness[c]
            total += 1
    assert right >= 0.8 * total


def test_find_drogues_finds_both_centres_of_symmetry_where_grain_hides_the_texture(camera, vehicle):
    # on this render grain hides the vent holes: both canopies are found by their centres of symmetry
    ((f, image, truth),) = _harsh_frames(camera, vehicle, [0], seed=11)
    found = find_drogues(image, camera, vehicle, frame=f)
    for detection, (u, v) in zip(found, _vents(truth, f, vehicle)):
        assert np.hypot(detection.u_px - u, detection.v_px - v) < 2.0  # each on its own vent
