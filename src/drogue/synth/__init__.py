"""Synthetic PA-1 films with exact ground truth: the project's test bench.

The stages, one module each: :mod:`~drogue.synth.world` (motion, clock, perturbations),
:mod:`~drogue.synth.looks` (how the film looks), :mod:`~drogue.synth.truth` (what the
frames show, from the geometry), :mod:`~drogue.synth.render` (the frames), and
:mod:`~drogue.synth.film` (a whole film, planned and written, with its truth files).

What a frame is made of, in the order it is composed (the ideal view, the lens, the film), is
:mod:`~drogue.synth.render`'s docstring.

The truth (:func:`compute_truth`) is computed from the same geometry with the
camera model, never measured from the image. Everything random comes from one
seed, planned per frame up front, so a film is the same bit for bit whatever the
number of worker processes.

The geometry comes from the calibration and vehicle files the tracker reads. The
"reality" perturbations (:class:`Perturbations`) change the camera, the clock or
the frame sequence *of the rendered world only*; the files stay as they are, so a
later stage can be tested on data whose effect it was not told about.
"""

from drogue.synth.film import SynthFilm, SynthSpec, plan_film, render_frames, truth_angle_table, write_film, write_truth
from drogue.synth.looks import LOOK_FAMILIES, PRESETS, FilmLook, LookFamily, Preset, family_for, film_look, film_vehicle
from drogue.synth.render import FramePlan, SceneRenderer, plan_frames
from drogue.synth.truth import CanopyPose, canopy_diameter_m, canopy_poses, compute_truth
from drogue.synth.world import (
    PA1_BET_MINUS_FILM_S,
    PA1_FILM_START_S,
    PA1_FPS,
    CanopyMotion,
    ConingMotion,
    FilmClock,
    FlownCanopy,
    FrameTiming,
    Perturbations,
    perturbed_camera,
    plan_timing,
    splayed,
)

__all__ = [
    "LOOK_FAMILIES",
    "PA1_BET_MINUS_FILM_S",
    "PA1_FILM_START_S",
    "PA1_FPS",
    "PRESETS",
    "CanopyMotion",
    "CanopyPose",
    "ConingMotion",
    "FlownCanopy",
    "FilmClock",
    "FilmLook",
    "FramePlan",
    "FrameTiming",
    "LookFamily",
    "Perturbations",
    "Preset",
    "SceneRenderer",
    "SynthFilm",
    "SynthSpec",
    "canopy_diameter_m",
    "canopy_poses",
    "compute_truth",
    "family_for",
    "film_look",
    "film_vehicle",
    "perturbed_camera",
    "plan_film",
    "plan_frames",
    "plan_timing",
    "render_frames",
    "splayed",
    "truth_angle_table",
    "write_film",
    "write_truth",
]
