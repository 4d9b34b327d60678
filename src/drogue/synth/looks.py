"""How a synthetic film looks: the scene, lens and film effects, and the named presets."""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from drogue.errors import DrogueError
from drogue.synth.world import ConingMotion
from drogue.vehicle import Vehicle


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
    gate_edge_px : float
        The camera gate's edge in view, this far inside the frame's border, px (an overscanned transfer: beyond
        it the film was never exposed; 0 = none). Fixed to the camera, it moves with the weave, as the image does.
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

    The appearance (what :data:`LOOK_FAMILIES` vary; the defaults are the ``pa1`` look):

    colour : bool
        False: a monochrome film (the frames are grey, written as three equal channels).
    gore_colours_bgr : ((b, g, r), (b, g, r))
        The canopy's two fabric colours, 8-bit BGR, backlit.
    gore_pattern : {"gores", "bands"}
        "gores": the colours alternate by gore, ``gore_group`` gores each (1 = every other
        gore); "bands": by radius, ``band_count`` concentric bands from the vent to the skirt.
    gore_group, band_count : int
    seam_factor, vent_band_factor, skirt_band_factor : float
        Brightness factor of the radial tapes on the gore seams, the band around the vent
        and the band at the skirt (1 = not seen, 0.45 = the pa1 tapes, 0.2 = dark).
    solid_skirt : bool
        The skirt band (the canopy's outer 0.14 m) is solid fabric, as a ribbon drogue's is; False (every
        preset and look family, as the films were always rendered): the last ribbon gap runs out to the edge,
        so the canopy's visible edge lies up to a gap's width inside its diameter.
    vent_band_width_m : float
        Width of the vent band, metres.
    vent_cover : float
        Opacity of a mesh across the vent hole, in the fabric's mean colour (0 = the sky
        shows through; 0.85 = the vent is barely visible).
    ribbons : int
        Concentric ribbons from the vent to the skirt.
    ribbon_fill : float
        Share of each ribbon's pitch that is fabric (the rest is the gap).
    gap_opacity : float
        Opacity of the gaps between ribbons (0 = the sky shows through them unveiled).
    line_strength, riser_strength : float
        Darkness of the suspension lines and of the risers (0 = invisible, 1 = the pa1 lines).
    sky_top_bgr, sky_bottom_bgr, cloud_bgr : (b, g, r)
        The sky's gradient from the top of the frame to the bottom, and the clouds' colour.
    gamma, contrast : float
        The film and scanner's tone response: ``out = 0.5 + contrast ((in)^gamma - 0.5)``
        on levels scaled to 0..1 (1, 1 = linear).
    halation : float
        Light scattered back from the film base around bright areas (0 = none; its
        share of the light above level 180, spread over ~6 px).
    jpeg_quality : int
        0: no extra compression; 1-100: every frame goes through a JPEG of that quality
        before the film's own (mp4v) encoding.
    canopy_scale : float
        The rendered canopies' diameters (inflated and vent) against the vehicle file's:
        the film's own vehicle file says so (:func:`film_vehicle`).
    gores : int or None
        Gores of the rendered canopies (None: the vehicle file's).

    What real scanned film brings (all off by default):

    exposure_gradient : float
        Uneven exposure across the frame: the gain runs linearly from 1 - g/2 to 1 + g/2
        along ``exposure_gradient_deg`` (0: left to right, 90: top to bottom).
    exposure_gradient_deg : float
    flicker_tilt : float
        Uneven flicker: each frame's exposure also tilts across the frame, top to bottom,
        by this relative standard deviation (correlated from frame to frame).
    scratches : int
        Scratches along the film (vertical lines the height of the frame, 1-2 px wide,
        bright or dark, wandering slowly across and missing on some frames).
    canopy_shadow : float
        A canopy partly shadowed: its fabric darkened by up to this share, in a soft band
        across it along ``canopy_shadow_deg`` in the image (fixed, whatever the canopy's spin).
    canopy_shadow_deg : float
    sun_position : (float, float) or None
        Where the sun's glare is centred, in fractions of the frame's width and height (None:
        just outside the top-right corner); inside the frame near a canopy's path, it is a
        low sun behind the canopy, washing out the fabric around it.

    What a worn lens, an aged stock or a poor exposure brings (all off by default):

    defocus_px, defocus_edge_px : float
        Soft focus: a Gaussian blur of this standard deviation at the principal point, px,
        growing by ``defocus_edge_px`` towards the frame's corners (field curvature).
    chromatic_aberration : float
        Lateral colour: the red image magnified by 1 + k and the blue by 1 - k about the
        principal point (k = 0.004 moves them ~4 px at the frame's corners).
    exposure_gain : float
        The whole film's exposure against the right one (0.4 = underexposed by ~1.3 stops).
    colour_cast_bgr : (b, g, r)
        Faded stock: a gain per channel on the developed image (1, 1, 1 = none).
    saturation : float
        Colour left in the image (1 = all; 0 = grey).
    black_level : float
        Fog: 8-bit levels the blacks are lifted by (the scale compressed to fit).
    """

    exposure_s: float = 1 / 400
    blur_subframes: int = 4
    grain_sigma: float = 4.0
    grain_size_px: float = 0.8
    flicker: float = 0.02
    canopy_contrast: float = 1.0
    vignetting: float = 0.18
    gate_weave_px: float = 0.0
    gate_edge_px: float = 0.0
    dust_per_frame: float = 0.0
    breathing: float = 0.03
    breathing_hz: float = 1.3
    spin_deg_s: float = 8.0
    cloud_cover: float = 0.35
    cloud_drift_px_s: float = 12.0
    glare: float = 45.0
    suspension_lines: bool = True
    capsule_structure: bool = True
    # appearance
    colour: bool = True
    gore_colours_bgr: tuple[tuple[float, float, float], tuple[float, float, float]] = ((40.0, 105.0, 232.0), (222.0, 226.0, 230.0))
    gore_pattern: str = "gores"
    gore_group: int = 3
    band_count: int = 4
    seam_factor: float = 0.45
    vent_band_factor: float = 0.45
    skirt_band_factor: float = 0.45
    solid_skirt: bool = False
    vent_band_width_m: float = 0.18
    vent_cover: float = 0.0
    ribbons: int = 11
    ribbon_fill: float = 0.72
    gap_opacity: float = 0.42
    line_strength: float = 1.0
    riser_strength: float = 1.0
    sky_top_bgr: tuple[float, float, float] = (196.0, 150.0, 104.0)
    sky_bottom_bgr: tuple[float, float, float] = (228.0, 204.0, 178.0)
    cloud_bgr: tuple[float, float, float] = (238.0, 238.0, 240.0)
    gamma: float = 1.0
    contrast: float = 1.0
    halation: float = 0.0
    jpeg_quality: int = 0
    canopy_scale: float = 1.0
    gores: int | None = None
    # what scanned film brings
    exposure_gradient: float = 0.0
    exposure_gradient_deg: float = 0.0
    flicker_tilt: float = 0.0
    scratches: int = 0
    canopy_shadow: float = 0.0
    canopy_shadow_deg: float = 0.0
    sun_position: tuple[float, float] | None = None
    # what a worn lens, an aged stock or a poor exposure brings
    defocus_px: float = 0.0
    defocus_edge_px: float = 0.0
    chromatic_aberration: float = 0.0
    exposure_gain: float = 1.0
    colour_cast_bgr: tuple[float, float, float] = (1.0, 1.0, 1.0)
    saturation: float = 1.0
    black_level: float = 0.0


@dataclass(frozen=True)
class Preset:
    """A named look with its coning motion."""

    look: FilmLook
    motion: ConingMotion
    leaves_frame: bool = False  # the preset's motion takes a drogue out of the frame on purpose


PRESETS: dict[str, Preset] = {
    "clean": Preset(
        look=FilmLook(blur_subframes=1, grain_sigma=0.0, flicker=0.0, vignetting=0.0, breathing=0.0, spin_deg_s=0.0, cloud_cover=0.0, glare=0.0),
        motion=ConingMotion(),
    ),
    "pa1": Preset(
        look=FilmLook(grain_sigma=3.0, grain_size_px=0.6, gate_weave_px=0.15, dust_per_frame=0.3),
        motion=ConingMotion(),
    ),
    "harsh": Preset(
        look=FilmLook(
            exposure_s=1 / 200,
            blur_subframes=6,
            grain_sigma=9.0,
            grain_size_px=1.1,
            flicker=0.05,
            canopy_contrast=0.45,
            vignetting=0.3,
            gate_weave_px=0.4,
            dust_per_frame=1.5,
            breathing=0.05,
            spin_deg_s=20.0,
            cloud_cover=0.6,
            glare=80.0,
        ),
        motion=ConingMotion(
            mean_pitch_deg=27.0,
            pitch_amplitude_deg=29.0,
            phase_deg=100.0,
            yaw_amplitude_deg=24.0,
            yaw_skew_deg=60.0,
            damping_ratio=0.02,
            spread_yaw_deg=7.0,
            spread_period_s=2.6,
            wobble_deg=1.2,
        ),
        leaves_frame=True,
    ),
}


# --- appearance families ---------------------------------------------------------------------------
#
# What the real PA-1 film's drogues look like is not known beyond "two ribbon drogues against the
# sky", so the tracker is measured on families of looks, each drawn at random within its family from
# the film's seed. The split is fixed here: the development families may be used while choosing the
# tracker's constants and thresholds; the held-out ones never are (benchmarks report both, apart).


@dataclass(frozen=True)
class LookFamily:
    """A family of film appearances (``drogue synth --look NAME``), drawn from the seed.

    Attributes
    ----------
    name : str
    description : str
    held_out : bool
        Never used to choose a tracker constant or threshold; reported apart.
    """

    name: str
    description: str
    held_out: bool
    _draw: Callable[[np.random.Generator], dict] = field(repr=False, compare=False)

    def draw(self, seed: int) -> dict:
        """The appearance fields of :class:`FilmLook` for this seed (the same seed, the same look)."""
        rng = np.random.default_rng([seed, 3, zlib.crc32(self.name.encode())])
        if self.name == "pa1":
            return {}
        return {**_common(rng), **self._draw(rng)}


def _uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(rng.uniform(low, high))


def _common(rng: np.random.Generator) -> dict:
    """What every family varies alike: canopy size in the frame (60-250 px for the PA-1 camera and
    vehicle), gores, ribbons, lines and risers, the sky, and the film's tone response and compression."""
    sky = rng.choice(["clear", "hazy", "overcast"], p=[0.5, 0.3, 0.2])
    if sky == "clear":  # blue: red below green below blue
        blue = _uniform(rng, 170, 220)
        green = blue - _uniform(rng, 25, 55)
        top = (blue, green, green - _uniform(rng, 25, 50))
        bottom = tuple(min(250.0, c + _uniform(rng, 20, 50)) for c in top)
    elif sky == "hazy":
        blue = _uniform(rng, 205, 235)
        green = blue - _uniform(rng, 5, 20)
        top = (blue, green, green - _uniform(rng, 5, 25))
        bottom = tuple(min(250.0, c + _uniform(rng, 5, 20)) for c in top)
    else:
        level = _uniform(rng, 150, 205)
        top = (level + 4, level + 2, level)
        bottom = tuple(min(250.0, c + _uniform(rng, 5, 30)) for c in top)
    cloud = _uniform(rng, 225, 248)
    size_px = math.exp(_uniform(rng, math.log(60), math.log(250)))
    return {
        "canopy_scale": size_px / 125.0,  # the PA-1 canopy is ~125 px across
        "gores": int(rng.choice([16, 20, 24, 28, 32])),
        "ribbons": int(rng.integers(8, 15)),
        "ribbon_fill": _uniform(rng, 0.6, 0.85),
        "gap_opacity": _uniform(rng, 0.2, 0.6),
        "line_strength": 0.0 if rng.random() < 0.25 else _uniform(rng, 0.3, 1.3),
        "riser_strength": 0.0 if rng.random() < 0.3 else _uniform(rng, 0.5, 1.2),
        "sky_top_bgr": top,
        "sky_bottom_bgr": bottom,
        "cloud_bgr": (cloud, cloud, min(255.0, cloud + 2)),
        "cloud_cover": _uniform(rng, 0.0, 0.7),
        "glare": 0.0 if rng.random() < 0.4 else _uniform(rng, 20, 90),
        "gamma": _uniform(rng, 0.7, 1.5),
        "contrast": _uniform(rng, 0.75, 1.3),
        "halation": 0.0 if rng.random() < 0.5 else _uniform(rng, 0.1, 0.4),
        "jpeg_quality": 0 if rng.random() < 0.5 else int(rng.integers(45, 91)),
    }


def _colour(rng: np.random.Generator, kind: str) -> tuple[float, float, float]:
    """A backlit fabric colour, BGR: "bright" (international orange to red and yellow), "white", "grey"."""
    if kind == "white":
        level = _uniform(rng, 205, 240)
        return (level - _uniform(rng, 0, 12), level - _uniform(rng, 0, 6), level)
    if kind == "grey":
        level = _uniform(rng, 80, 165)
        return (level, level, level)
    red, green = _uniform(rng, 190, 245), _uniform(rng, 40, 190)
    return (_uniform(rng, 20, 70), green, red)


def _alternating(rng: np.random.Generator) -> dict:
    return {
        "gore_colours_bgr": (_colour(rng, "bright"), _colour(rng, "white")),
        "gore_group": int(rng.choice([1, 2, 3])),
        "seam_factor": _uniform(rng, 0.35, 0.9),
        "vent_band_factor": _uniform(rng, 0.3, 1.0),
        "skirt_band_factor": _uniform(rng, 0.3, 1.0),
    }


def _grey_white(rng: np.random.Generator) -> dict:
    return {
        "colour": False,
        "gore_colours_bgr": (_colour(rng, "grey"), _colour(rng, "white")),
        "gore_group": int(rng.choice([1, 2])),
        "seam_factor": _uniform(rng, 0.5, 1.0),
        "vent_band_factor": 1.0,
        "skirt_band_factor": _uniform(rng, 0.5, 1.0),
    }


def _one_colour(rng: np.random.Generator) -> dict:
    fabric = _colour(rng, "white" if rng.random() < 0.6 else "bright")
    return {
        "colour": bool(rng.random() < 0.5),
        "gore_colours_bgr": (fabric, fabric),
        "seam_factor": _uniform(rng, 0.3, 0.7),
        "vent_band_factor": _uniform(rng, 0.4, 1.0),
        "skirt_band_factor": _uniform(rng, 0.4, 1.0),
    }


def _faint_vent(rng: np.random.Generator) -> dict:
    base = _alternating(rng) if rng.random() < 0.5 else _grey_white(rng)
    return {**base, "vent_cover": _uniform(rng, 0.6, 0.9), "vent_band_factor": 1.0}


def _banded(rng: np.random.Generator) -> dict:
    mono = bool(rng.random() < 0.5)
    first = _colour(rng, "grey" if mono else "bright")
    return {
        "colour": not mono,
        "gore_pattern": "bands",
        "band_count": int(rng.integers(3, 7)),
        "gore_colours_bgr": (first, _colour(rng, "white")),
        "seam_factor": _uniform(rng, 0.4, 0.9),
        "vent_band_factor": _uniform(rng, 0.4, 1.0),
        "skirt_band_factor": _uniform(rng, 0.4, 1.0),
    }


def _dark_vent(rng: np.random.Generator) -> dict:
    base = _alternating(rng) if rng.random() < 0.5 else _grey_white(rng)
    return {**base, "vent_band_factor": _uniform(rng, 0.12, 0.3), "vent_band_width_m": _uniform(rng, 0.2, 0.45)}


def _wide_gaps(rng: np.random.Generator) -> dict:
    base = _alternating(rng) if rng.random() < 0.6 else _grey_white(rng)
    return {**base, "ribbons": int(rng.integers(6, 11)), "ribbon_fill": _uniform(rng, 0.4, 0.55), "gap_opacity": _uniform(rng, 0.0, 0.2)}


def _overcast(rng: np.random.Generator) -> dict:
    level = _uniform(rng, 165, 215)
    muted = tuple(level * 0.55 + 0.45 * c for c in _colour(rng, "bright"))
    return {
        "colour": bool(rng.random() < 0.5),
        "gore_colours_bgr": (muted, _colour(rng, "white")),
        "gore_group": int(rng.choice([1, 2, 3])),
        "sky_top_bgr": (level + 3, level + 1, level),
        "sky_bottom_bgr": (level + 12, level + 10, level + 8),
        "cloud_cover": _uniform(rng, 0.6, 0.9),
        "cloud_bgr": (level + 25, level + 25, level + 26),
        "canopy_contrast": _uniform(rng, 0.6, 0.9),
        "seam_factor": _uniform(rng, 0.5, 0.9),
        "vent_band_factor": _uniform(rng, 0.5, 1.0),
        "halation": _uniform(rng, 0.1, 0.3),
    }


def _any_fabric(rng: np.random.Generator) -> dict:
    """One of the development fabrics, for the film effects' families to be drawn on."""
    return [_alternating, _grey_white, _one_colour, _banded][int(rng.integers(4))](rng)


def _uneven_exposure(rng: np.random.Generator) -> dict:
    return {
        **_any_fabric(rng),
        "exposure_gradient": _uniform(rng, 0.25, 0.6),
        "exposure_gradient_deg": _uniform(rng, 0, 360),
        "flicker": _uniform(rng, 0.04, 0.09),
        "flicker_tilt": _uniform(rng, 0.04, 0.12),
        "vignetting": _uniform(rng, 0.25, 0.45),
    }


def _dust_and_scratches(rng: np.random.Generator) -> dict:
    return {**_any_fabric(rng), "dust_per_frame": _uniform(rng, 3.0, 9.0), "scratches": int(rng.integers(2, 7))}


def _shadowed(rng: np.random.Generator) -> dict:
    return {**_any_fabric(rng), "canopy_shadow": _uniform(rng, 0.3, 0.6), "canopy_shadow_deg": _uniform(rng, 0, 360)}


def _low_sun(rng: np.random.Generator) -> dict:
    # the sun inside the frame, in the right half where the PA-1 drogues swing, washing out the fabric near it
    return {
        **_any_fabric(rng),
        "sun_position": (_uniform(rng, 0.55, 0.85), _uniform(rng, 0.2, 0.55)),
        "glare": _uniform(rng, 110, 190),
        "halation": _uniform(rng, 0.2, 0.45),
        "canopy_contrast": _uniform(rng, 0.6, 0.9),
    }


def _soft_focus(rng: np.random.Generator) -> dict:
    return {**_any_fabric(rng), "defocus_px": _uniform(rng, 0.8, 1.8), "defocus_edge_px": _uniform(rng, 1.0, 3.0)}


def _faded_colour(rng: np.random.Generator) -> dict:
    # an aged colour stock: the dyes fade unevenly (the cyan and yellow layers first: a red-magenta cast), fog lifts the blacks
    cast = (_uniform(rng, 0.7, 0.92), _uniform(rng, 0.72, 0.95), _uniform(rng, 0.98, 1.1))
    return {**_alternating(rng), "colour": True, "colour_cast_bgr": cast, "saturation": _uniform(rng, 0.3, 0.7), "black_level": _uniform(rng, 15, 45)}


def _underexposed(rng: np.random.Generator) -> dict:
    return {**_any_fabric(rng), "exposure_gain": _uniform(rng, 0.3, 0.55), "black_level": _uniform(rng, 0, 12)}


def _worn_print(rng: np.random.Generator) -> dict:
    # a worn release print: faded dyes, fog, dust and scratches printed in, a slightly soft optical printer
    cast = (_uniform(rng, 0.8, 0.97), _uniform(rng, 0.8, 0.97), _uniform(rng, 0.95, 1.08))
    return {
        **_any_fabric(rng),
        "colour_cast_bgr": cast,
        "saturation": _uniform(rng, 0.4, 0.8),
        "black_level": _uniform(rng, 8, 30),
        "dust_per_frame": _uniform(rng, 1.5, 5.0),
        "scratches": int(rng.integers(1, 4)),
        "defocus_px": _uniform(rng, 0.5, 1.1),
    }


def _contrasty_dupe(rng: np.random.Generator) -> dict:
    # a duplicate negative's print: the tone curve steepened (highlights and shadows clipped), recompressed hard
    return {
        **_any_fabric(rng),
        "gamma": float(rng.choice([_uniform(rng, 0.55, 0.8), _uniform(rng, 1.3, 1.7)])),
        "contrast": _uniform(rng, 1.45, 1.9),
        "jpeg_quality": int(rng.integers(30, 55)),
    }


def _far_drogues(rng: np.random.Generator) -> dict:
    # the drogues far behind the camera (a longer riser, a wider lens): canopies 35-60 px across, in haze
    size_px = math.exp(_uniform(rng, math.log(35), math.log(60)))
    return {**_any_fabric(rng), "canopy_scale": size_px / 125.0, "halation": _uniform(rng, 0.1, 0.3)}


def _overexposed(rng: np.random.Generator) -> dict:
    # overexposed by 1-1.5 stops: the white fabric and the bright sky clip together, a little soft
    return {**_any_fabric(rng), "exposure_gain": _uniform(rng, 1.6, 2.4), "defocus_px": _uniform(rng, 0.3, 0.8)}


def _chromatic(rng: np.random.Generator) -> dict:
    return {
        **_alternating(rng),
        "colour": True,
        "chromatic_aberration": _uniform(rng, 0.002, 0.006) * float(rng.choice([-1, 1])),
        "halation": _uniform(rng, 0.0, 0.25),
    }


#: The split. The development families may be used while choosing the tracker's constants and thresholds.
#: ``banded``, ``dark-vent``, ``wide-gaps`` and ``overcast`` were held out until they were studied to fix the
#: tracker's failures on them (issue #17): they are development families now. The held-out families below
#: them were designed before the tracker's next change and are scored once, at its end. The film effects
#: ``uneven-exposure``, ``dust-scratches``, ``shadowed`` and ``low-sun`` were scored once (issue #26) and are
#: development families now, their failures studied; ``soft-focus``, ``faded-colour``, ``underexposed`` and
#: ``chromatic``, held out in their place and scored twice, are development families from issue #46 on (its
#: decisions study them); ``worn-print``, ``contrasty-dupe``, ``far-drogues`` and ``overexposed`` were designed
#: before #46's first change and are held out, to be scored once at its end.
LOOK_FAMILIES: dict[str, LookFamily] = {
    f.name: f
    for f in [
        LookFamily("pa1", "the pa1 preset's own look (orange and white gores in threes, dark vent band, blue sky)", False, lambda rng: {}),
        LookFamily("orange-white", "colour film, a bright colour and white alternating by 1-3 gores", False, _alternating),
        LookFamily("grey-white", "monochrome film, grey and white gores alternating, no vent band", False, _grey_white),
        LookFamily("one-colour", "a canopy of one colour, seams taped; colour or monochrome film", False, _one_colour),
        LookFamily("faint-vent", "a mesh across the vent: the hole barely shows, no vent band", False, _faint_vent),
        LookFamily("banded", "colours in concentric bands instead of gores; colour or monochrome", False, _banded),
        LookFamily("dark-vent", "the vent inside a wide dark band", False, _dark_vent),
        LookFamily("wide-gaps", "ribbons with wide open gaps, the sky showing through", False, _wide_gaps),
        LookFamily("overcast", "a grey overcast sky, muted fabric, halation", False, _overcast),
        LookFamily("uneven-exposure", "exposure uneven across the frame and tilting from frame to frame, strong flicker", False, _uneven_exposure),
        LookFamily("dust-scratches", "heavy dust and scratches along the film, wandering, missing on some frames", False, _dust_and_scratches),
        LookFamily("shadowed", "each canopy partly in shadow, a soft dark band across it fixed in the image", False, _shadowed),
        LookFamily("low-sun", "a low sun inside the frame near the drogues' path, its glare washing out the fabric", False, _low_sun),
        LookFamily("soft-focus", "soft focus, softer towards the frame's corners (a worn lens, field curvature)", False, _soft_focus),
        LookFamily("faded-colour", "an aged colour stock: a red-magenta cast, colour faded, the blacks fogged", False, _faded_colour),
        LookFamily("underexposed", "the whole film underexposed by 1-2 stops, the grain and the compression larger against it", False, _underexposed),
        LookFamily("chromatic", "lateral colour: the red and blue images magnified apart by a few pixels at the corners", False, _chromatic),
        LookFamily("worn-print", "a worn release print: faded dyes, fog, dust and scratches printed in, slightly soft", True, _worn_print),
        LookFamily("contrasty-dupe", "a duplicate's print: a steeper tone curve, both ends clipped, hard compression", True, _contrasty_dupe),
        LookFamily("far-drogues", "the drogues far from the camera: canopies 35-60 px across, in haze", True, _far_drogues),
        LookFamily("overexposed", "overexposed by 1-1.5 stops: white fabric and bright sky clipping together, a little soft", True, _overexposed),
    ]
}


def family_for(name: str, seed: int) -> LookFamily:
    """The family ``--look NAME`` names; ``random`` draws one from the seed (held-out ones included).

    Raises
    ------
    DrogueError
        An unknown name, listing the families.
    """
    if name == "random":
        names = sorted(LOOK_FAMILIES)
        return LOOK_FAMILIES[names[int(np.random.default_rng([seed, 4]).integers(len(names)))]]
    if name not in LOOK_FAMILIES:
        raise DrogueError(f"--look {name!r}: unknown (choose from {', '.join(LOOK_FAMILIES)}, or random)")
    return LOOK_FAMILIES[name]


def film_look(preset: str, look_name: str | None, seed: int) -> FilmLook:
    """The preset's look (its noise: grain, blur, weave, dust, flicker) with a family's appearance drawn on it."""
    base = PRESETS[preset].look
    return base if look_name is None else replace(base, **family_for(look_name, seed).draw(seed))


def film_vehicle(vehicle: Vehicle, look: FilmLook) -> Vehicle:
    """The vehicle the film shows: the canopies scaled by ``look.canopy_scale``, with ``look.gores``."""
    if look.canopy_scale == 1.0 and look.gores is None:
        return vehicle
    s = look.canopy_scale
    chutes = tuple(
        replace(
            c,
            inflated_diameter_m=c.inflated_diameter_m * s,
            vent_diameter_m=c.vent_diameter_m * s,
            suspension_line_length_m=c.suspension_line_length_m * s,
            gores=look.gores or c.gores,
        )
        for c in vehicle.chutes
    )
    return replace(vehicle, name=f"{vehicle.name} (canopies x{s:.3f})", chutes=chutes, source=f"{vehicle.source} scaled by the film's look")
