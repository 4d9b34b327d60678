"""How a synthetic film looks: the scene, lens and film effects, and the named presets."""

from __future__ import annotations

from dataclasses import dataclass

from drogue.synth.world import ConingMotion


@dataclass(frozen=True)
class FilmLook:
    """How the film looks: scene, lens and film effects.

    Attributes
    ----------
    exposure_s : float
        Shutter open time per frame, s (motion blur).
    blur_subframes : int
        Sub-frame instants averaged over the exposure (1 = no motion blur).
    grain_sigma : float
        Film grain standard deviation, 8-bit levels.
    grain_size_px : float
        Grain correlation length, pixels.
    flicker : float
        Exposure flicker, relative standard deviation per frame.
    canopy_contrast : float
        1 = full contrast of canopy against sky; lower is hazier.
    vignetting : float
        Relative darkening at the frame's corners.
    gate_weave_px : float
        Standard deviation of the whole-image shift, pixels (0 = none).
    dust_per_frame : float
        Mean number of dust specks per frame.
    breathing : float
        Relative amplitude of the inflated diameter's oscillation.
    breathing_hz : float
    spin_deg_s : float
        Canopy rotation about its axis, deg/s.
    cloud_cover : float
        0 (clear) .. 1.
    cloud_drift_px_s : float
    glare : float
        Sun glare strength (8-bit levels at the glare's peak).
    suspension_lines : bool
        Draw the risers and suspension lines.
    capsule_structure : bool
        Draw the static piece of capsule structure in the lower-left corner.
    """

    exposure_s: float = 1 / 400
    blur_subframes: int = 4
    grain_sigma: float = 4.0
    grain_size_px: float = 0.8
    flicker: float = 0.02
    canopy_contrast: float = 1.0
    vignetting: float = 0.18
    gate_weave_px: float = 0.0
    dust_per_frame: float = 0.0
    breathing: float = 0.03
    breathing_hz: float = 1.3
    spin_deg_s: float = 8.0
    cloud_cover: float = 0.35
    cloud_drift_px_s: float = 12.0
    glare: float = 45.0
    suspension_lines: bool = True
    capsule_structure: bool = True


@dataclass(frozen=True)
class Preset:
    """A named look with its coning motion."""

    look: FilmLook
    motion: ConingMotion
    leaves_frame: bool = False  # the preset's motion takes a drogue out of the frame on purpose


PRESETS: dict[str, Preset] = {
    "clean": Preset(
        look=FilmLook(blur_subframes=1, grain_sigma=0.0, flicker=0.0, vignetting=0.0, breathing=0.0, spin_deg_s=0.0,
                      cloud_cover=0.0, glare=0.0),
        motion=ConingMotion(),
    ),
    "pa1": Preset(
        look=FilmLook(grain_sigma=3.0, grain_size_px=0.6, gate_weave_px=0.15, dust_per_frame=0.3),
        motion=ConingMotion(),
    ),
    "harsh": Preset(
        look=FilmLook(exposure_s=1 / 200, blur_subframes=6, grain_sigma=9.0, grain_size_px=1.1, flicker=0.05,
                      canopy_contrast=0.45, vignetting=0.3, gate_weave_px=0.4, dust_per_frame=1.5, breathing=0.05,
                      spin_deg_s=20.0, cloud_cover=0.6, glare=80.0),
        motion=ConingMotion(mean_pitch_deg=27.0, pitch_amplitude_deg=29.0, phase_deg=100.0, yaw_amplitude_deg=24.0, yaw_skew_deg=60.0,
                            damping_ratio=0.02, spread_yaw_deg=7.0, spread_period_s=2.6, wobble_deg=1.2),
        leaves_frame=True,
    ),
}  # fmt: skip
