"""Appearance families: drawn from the seed, split into development and held-out, rendered as they say."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from drogue import synth
from drogue.cli import cli
from drogue.errors import DrogueError
from drogue.runfile import read_run
from drogue.vehicle import load_vehicle


def test_the_split_keeps_families_on_both_sides_and_pa1_among_the_development_ones():
    families = synth.LOOK_FAMILIES.values()
    held_out = [f.name for f in families if f.held_out]
    dev = [f.name for f in families if not f.held_out]
    assert len(held_out) >= 4 and len(dev) >= 4 and "pa1" in dev
    # the families studied to fix #17's failures count as development; the held-out ones are new
    assert {"banded", "dark-vent", "wide-gaps", "overcast"} <= set(dev)
    assert {"uneven-exposure", "dust-scratches", "shadowed", "low-sun"} <= set(dev)  # scored and studied in #26
    assert {"soft-focus", "faded-colour", "underexposed", "chromatic"} <= set(dev)  # scored twice, studied in #46
    assert set(held_out) == {"worn-print", "contrasty-dupe", "far-drogues", "overexposed"}  # made before #46's change
    assert synth.film_look("pa1", "pa1", 7) == synth.PRESETS["pa1"].look  # the pa1 family is the preset's own look


def test_a_look_is_the_same_for_the_same_seed_and_varies_with_it():
    family = synth.LOOK_FAMILIES["grey-white"]
    assert family.draw(4) == family.draw(4) and family.draw(4) != family.draw(5)
    assert synth.family_for("random", 9) == synth.family_for("random", 9)
    assert len({synth.family_for("random", seed).name for seed in range(60)}) >= 6
    with pytest.raises(DrogueError, match="--look 'fabric': unknown .*grey-white"):
        synth.family_for("fabric", 1)


def test_canopies_span_60_to_250_px_and_the_film_vehicle_says_so(camera, vehicle):
    sizes = []
    for seed in range(40):
        look = synth.film_look("pa1", "orange-white", seed)
        shown = synth.film_vehicle(vehicle, look)
        chute = shown.chutes[0]
        sizes.append(camera.fx_px * chute.inflated_diameter_m / chute.trailing_distance_m)
        nominal = vehicle.chutes[0]
        assert chute.vent_diameter_m / chute.inflated_diameter_m == pytest.approx(nominal.vent_diameter_m / nominal.inflated_diameter_m)
    assert 59 < min(sizes) < 80 and 200 < max(sizes) < 251


def test_a_monochrome_family_renders_grey_frames_with_the_canopies_the_truth_sizes(camera, vehicle):
    spec = synth.SynthSpec(preset="pa1", frames=2, seed=4, look="grey-white")
    film = synth.plan_film(spec, camera, vehicle)
    assert not film.look.colour and film.look_family == "grey-white"
    image = next(synth.render_frames(film))
    assert np.array_equal(image[..., 0], image[..., 1]) and np.array_equal(image[..., 1], image[..., 2])
    shown = film.vehicle.chutes[0]
    expected = camera.fx_px * shown.inflated_diameter_m / film.truth.chute1_range_m[0]
    assert film.truth.chute1_diameter_px[0] == pytest.approx(expected, rel=0.06)  # breathing: a few per cent
    # the canopy is there: across its rim the image is textured, on the sky beyond it smooth
    u, v, r = film.truth.chute1_u_px[0], film.truth.chute1_v_px[0], film.truth.chute1_diameter_px[0] / 2
    grey = image[..., 0].astype(float)
    canopy = grey[int(v - r / 2) : int(v + r / 2), int(u - r / 2) : int(u + r / 2)]
    assert canopy.std() > 15


def test_colour_families_differ_in_colour_where_a_monochrome_one_does_not(camera, vehicle):
    colour = synth.plan_film(synth.SynthSpec(preset="clean", frames=1, seed=2, look="orange-white"), camera, vehicle)
    image = next(synth.render_frames(colour)).astype(int)
    t = colour.truth
    u, v, r = int(t.chute1_u_px[0]), int(t.chute1_v_px[0]), int(t.chute1_diameter_px[0] / 3)
    patch = image[v - r : v + r, u - r : u + r]
    assert np.abs(patch[..., 2] - patch[..., 0]).max() > 60  # the bright gores against the white ones
    grey = synth.plan_film(synth.SynthSpec(preset="clean", frames=1, seed=2, look="grey-white"), camera, vehicle)
    image = next(synth.render_frames(grey)).astype(int)
    t = grey.truth
    u, v, r = int(t.chute1_u_px[0]), int(t.chute1_v_px[0]), int(t.chute1_diameter_px[0] / 3)
    patch = image[v - r : v + r, u - r : u + r]
    assert patch[..., 0].std() > 10 and np.abs(patch[..., 2] - patch[..., 0]).max() == 0  # gores that differ in grey only


def test_synth_look_writes_the_film_vehicle_and_records_the_family(tmp_path):
    out = tmp_path / "look.mov"
    result = CliRunner().invoke(cli, ["synth", str(out), "--look", "random", "--seed", "11", "--frames", "3", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    family = synth.family_for("random", 11).name
    assert summary["look"] == family
    run = read_run(summary["truth_mcap"])
    assert run.metadata["synth"]["look_family"] == family
    look = synth.film_look("pa1", family, 11)
    if look.canopy_scale != 1.0:
        shown = load_vehicle(summary["vehicle_file"])
        assert shown.chutes[0].inflated_diameter_m == pytest.approx(4.7 * look.canopy_scale)
        assert "look.vehicle.yaml" in run.attachments
    bad = CliRunner().invoke(cli, ["synth", str(tmp_path / "b.mov"), "--look", "fabric", "--frames", "2"])
    assert bad.exit_code != 0 and "--look 'fabric': unknown" in bad.output


def _frames(look_name: str | None, seed: int, camera, vehicle, frames: int = 3, plan: dict | None = None, **changes):
    """A film of the family and its frames; ``changes`` to its look and ``plan`` to its frame plan, for the same film
    without an effect."""
    from dataclasses import replace

    spec = synth.SynthSpec(preset="pa1", frames=frames, seed=seed, look=look_name)
    film = synth.plan_film(spec, camera, vehicle)
    if changes or plan:
        film = replace(film, look=replace(film.look, **changes), plan=replace(film.plan, **(plan or {})))
    return film, list(synth.render_frames(film))


def test_the_film_effects_families_render_what_they_say(camera, vehicle):
    """Uneven exposure, dust and scratches, a shadowed canopy, a low sun: each measured on the frames against the
    same film without it (the effects are drawn from their own generator: without them a film renders as before)."""
    film, shown = _frames("uneven-exposure", 1, camera, vehicle)
    _, flat = _frames("uneven-exposure", 1, camera, vehicle, plan={"tilt": None}, exposure_gradient=0.0, flicker_tilt=0.0)
    ratio = shown[0].astype(float).mean(axis=2) / np.maximum(flat[0].astype(float).mean(axis=2), 1)
    a = np.radians(film.look.exposure_gradient_deg)
    h, w = ratio.shape
    v, u = np.mgrid[0:h, 0:w]
    along = ((u - w / 2) * np.cos(a) + (v - h / 2) * np.sin(a)) / (abs(w * np.cos(a)) + abs(h * np.sin(a)))
    slope = np.polyfit(along[::8, ::8].ravel(), ratio[::8, ::8].ravel(), 1)[0]
    assert slope == pytest.approx(film.look.exposure_gradient, rel=0.35)  # the gain runs 1 -+ g/2 along the direction
    film, shown = _frames("dust-scratches", 2, camera, vehicle)
    _, clean = _frames("dust-scratches", 2, camera, vehicle, plan={"scratches": []}, scratches=0)
    columns = np.abs(shown[0].astype(float) - clean[0].astype(float)).mean(axis=(0, 2))
    assert (columns > 20).sum() >= 1 and (columns > 20).sum() <= 3 * film.look.scratches  # whole-height lines, a px or two wide
    film, shown = _frames("shadowed", 3, camera, vehicle)
    _, lit = _frames("shadowed", 3, camera, vehicle, canopy_shadow=0.0)
    u, v, r = film.truth.chute1_u_px[0], film.truth.chute1_v_px[0], film.truth.chute1_diameter_px[0] / 2
    a = np.radians(film.look.canopy_shadow_deg)
    dark_side = (int(v + 0.6 * r * np.sin(a)), int(u + 0.6 * r * np.cos(a)))
    lit_side = (int(v - 0.6 * r * np.sin(a)), int(u - 0.6 * r * np.cos(a)))
    patch = lambda image, at: image[at[0] - 3 : at[0] + 4, at[1] - 3 : at[1] + 4].astype(float).mean()  # noqa: E731
    assert patch(shown[0], dark_side) < 0.8 * patch(lit[0], dark_side)  # the far side darkened
    assert patch(shown[0], lit_side) == pytest.approx(patch(lit[0], lit_side), abs=3)  # the near side as it was
    film, shown = _frames("low-sun", 4, camera, vehicle)
    x, y = film.look.sun_position
    grey = shown[0].astype(float).mean(axis=2)
    near_sun = grey[int(y * grey.shape[0]) - 5 : int(y * grey.shape[0]) + 5, int(x * grey.shape[1]) - 5 : int(x * grey.shape[1]) + 5]
    assert near_sun.mean() > 235 and near_sun.mean() > np.percentile(grey, 90)  # the sun inside the frame, washing it out


def test_the_lens_and_stock_families_render_what_they_say(camera, vehicle):
    """Soft focus, lateral colour, faded stock, underexposure: each against the same film without it."""
    film, shown = _frames("soft-focus", 1, camera, vehicle, grain_sigma=0.0)  # no grain, to see the edges
    _, sharp = _frames("soft-focus", 1, camera, vehicle, grain_sigma=0.0, defocus_px=0.0, defocus_edge_px=0.0)
    energy = lambda image, box: (np.diff(image.astype(float).mean(axis=2), axis=1) ** 2)[box].mean()  # noqa: E731
    h, w = shown[0].shape[:2]
    centre, corner = (slice(h // 3, 2 * h // 3), slice(w // 3, 2 * w // 3)), (slice(3 * h // 4, h), slice(0, w // 4))
    soft_centre, soft_corner = (energy(shown[0], box) / energy(sharp[0], box) for box in (centre, corner))
    assert soft_corner < 0.45 and soft_corner < 0.5 * soft_centre  # the structure's edge in the corner: softest there
    linear = {"halation": 0.0, "jpeg_quality": 0, "grain_sigma": 0.0}  # nothing that mixes the channels
    film, shown = _frames("chromatic", 2, camera, vehicle, **linear)
    _, plain = _frames("chromatic", 2, camera, vehicle, chromatic_aberration=0.0, **linear)
    k = film.look.chromatic_aberration
    assert np.abs(shown[0][..., 1].astype(int) - plain[0][..., 1]).max() <= 1  # green is the reference image
    # the red image magnified by 1 + k: the best match of red against the plain red is at that scale
    red, plain_red = shown[0][..., 2].astype(np.float32), plain[0][..., 2].astype(np.float32)
    errors = {}
    for trial in (-k, 0.0, k):
        m = np.float32([[1 + trial, 0, -trial * camera.cx_px], [0, 1 + trial, -trial * camera.cy_px]])
        errors[trial] = np.abs(cv2.warpAffine(plain_red, m, (w, h)) - red)[50:-50, 50:-50].mean()
    assert min(errors, key=errors.get) == k
    clean = {"plan": {"dust": [np.zeros((0, 4))] * 3}, "grain_sigma": 0.0, "jpeg_quality": 0}  # nothing after the fading
    film, shown = _frames("faded-colour", 3, camera, vehicle, **clean)
    _, fresh = _frames("faded-colour", 3, camera, vehicle, colour_cast_bgr=(1.0, 1.0, 1.0), saturation=1.0, black_level=0.0, **clean)
    spread = lambda image: (image.astype(float).max(axis=2) - image.astype(float).min(axis=2)).mean()  # noqa: E731
    assert spread(shown[0]) < spread(fresh[0])  # the colour faded
    assert shown[0].min() >= film.look.black_level - 2  # the blacks lifted by the fog
    film, shown = _frames("underexposed", 4, camera, vehicle, gamma=1.0, contrast=1.0)  # a linear tone, to read the gain
    _, right = _frames("underexposed", 4, camera, vehicle, gamma=1.0, contrast=1.0, exposure_gain=1.0, black_level=0.0)
    ratio = shown[0].astype(float).mean() / right[0].astype(float).mean()
    expected = film.look.exposure_gain * (255 - film.look.black_level) / 255 + film.look.black_level / right[0].astype(float).mean()
    assert ratio == pytest.approx(expected, rel=0.15)


def test_the_held_out_families_render_what_they_say(camera, vehicle):
    """A worn print, a contrasty dupe, far drogues, an overexposed film: each against the same film without it."""
    film, shown = _frames("far-drogues", 5, camera, vehicle)
    size = camera.fx_px * film.vehicle.chutes[0].inflated_diameter_m / film.vehicle.chutes[0].trailing_distance_m
    assert 34 < size < 61 and film.truth.chute1_diameter_px[0] < 70
    film, shown = _frames("overexposed", 6, camera, vehicle, gamma=1.0, contrast=1.0)
    _, right = _frames("overexposed", 6, camera, vehicle, gamma=1.0, contrast=1.0, exposure_gain=1.0, defocus_px=0.0)
    assert (shown[0] >= 254).mean() > (right[0] >= 254).mean() + 0.05  # fabric and sky clipping together
    film, shown = _frames("contrasty-dupe", 7, camera, vehicle, jpeg_quality=0, grain_sigma=0.0)
    _, soft = _frames("contrasty-dupe", 7, camera, vehicle, jpeg_quality=0, grain_sigma=0.0, contrast=1.0)
    assert shown[0].astype(float).std() > 1.2 * soft[0].astype(float).std()  # the tone curve steepened
    film, shown = _frames("worn-print", 8, camera, vehicle)
    assert film.look.scratches >= 1 and film.look.dust_per_frame > 1 and shown[0].min() >= film.look.black_level - 3
