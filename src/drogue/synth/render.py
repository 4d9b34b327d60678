"""The renderer: every random draw planned per frame up front, then each frame drawn from its plan.

What a frame is made of, in the order it is composed:

1. the *ideal* (pinhole) view on a canvas a little larger than the frame: a sky
   gradient with drifting clouds, a fixed sun glare, the two ribbon drogues as 3-D
   disks facing along their risers (vent, gores, ribbons with gaps, vent and skirt
   bands, breathing, slow spin) averaged over sub-frame instants of the exposure
   (motion blur), the suspension lines and risers in front of them, and a static
   piece of the capsule's structure in one corner;
2. the lens: the canvas is remapped through the camera model itself (for every
   distorted pixel, the ideal pixel ``K undistort(uv)``), so the distorted image
   agrees with :func:`drogue.camera.project_body_points` by construction; gate
   weave shifts the map;
3. the film: vignetting, exposure flicker, grain, dust specks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.angles import AngleSeries
from drogue.camera import Camera, body_to_camera, normalized_to_pixels, pixels_to_undistorted_pixels
from drogue.errors import DrogueError
from drogue.synth.looks import FilmLook
from drogue.synth.truth import canopy_poses, disk_basis
from drogue.synth.world import CanopyMotion, FlownCanopy, FrameTiming
from drogue.vehicle import Chute, Vehicle

# --- the camera's gate -----------------------------------------------------------------------------


def gate_aperture(width_px: int, height_px: int, inset_px: float, softness_px: float = 0.7) -> NDArray[np.float32]:
    """The camera gate's aperture on the frame: 1 inside, 0 beyond its edge (never exposed), the edge ``inset_px``
    inside the frame's border with corners rounded to twice that, softened over ``softness_px`` (a Gaussian's sigma,
    the gate's edge a little off the film's plane). Shape (height_px, width_px), float32."""
    from scipy.special import erf  # scipy's parts at first use: only a film with a gate in view needs them

    v, u = np.mgrid[0:height_px, 0:width_px].astype(np.float32)
    radius = 2.0 * inset_px
    # distance inside the rounded rectangle's edge (negative beyond it)
    half_w, half_h = width_px / 2 - inset_px - radius, height_px / 2 - inset_px - radius
    qx, qy = np.abs(u - (width_px - 1) / 2) - half_w, np.abs(v - (height_px - 1) / 2) - half_h
    outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)
    inside = radius - outside
    # the edge's profile: a Gaussian's cumulative over the signed distance
    return (0.5 * (1.0 + erf(inside / (math.sqrt(2.0) * softness_px)))).astype(np.float32)


# --- the frame plan: everything random, decided up front ------------------------------------------


@dataclass
class FramePlan:
    """Per-frame inputs of the renderer (everything random already drawn).

    Shapes: F frames, K sub-frame instants, C chutes.
    """

    vent_c: NDArray[np.float64]  # (F, K, C, 3) vent in camera frame, m
    normal_c: NDArray[np.float64]  # (F, K, C, 3) canopy axis in camera frame (the riser's direction unless the canopy leans)
    diameter_m: NDArray[np.float64]  # (F, K, C)
    spin_rad: NDArray[np.float64]  # (F, K, C)
    attach_c: NDArray[np.float64]  # (C, 3) attach points in camera frame, m
    weave_px: NDArray[np.float64]  # (F, 2)
    gain: NDArray[np.float64]  # (F,) exposure (flicker)
    grain_offset: NDArray[np.int64]  # (F, 2)
    cloud_offset: NDArray[np.int64]  # (F, 2)
    dust: list[NDArray[np.float64]] = field(default_factory=list)  # per frame (n, 4): x, y, radius, level
    tilt: NDArray[np.float64] | None = None  # (F,) the exposure's tilt across the frame, top to bottom (uneven flicker)
    scratches: list[NDArray[np.float64]] = field(default_factory=list)  # per frame (n, 3): x, width px, level


def plan_frames(
    camera: Camera,
    vehicle: Vehicle,
    series: AngleSeries,
    timing: FrameTiming,
    look: FilmLook,
    seed: int,
    bet_zero_s: float,
    canopy: CanopyMotion | FlownCanopy | None = None,
) -> FramePlan:
    """Draw every random quantity and sample the motion at the sub-frame instants."""
    rng = np.random.default_rng([seed, 1])
    frames = timing.exposure.size
    k = max(1, int(look.blur_subframes))
    offsets = ((np.arange(k) + 0.5) / k - 0.5) * look.exposure_s if k > 1 else np.zeros(1)
    instants = timing.bet_s[:, None] + offsets[None, :]  # (F, K)
    poses = canopy_poses(camera, vehicle, series, canopy or CanopyMotion(), look, instants, bet_zero_s)
    vent_c = np.stack([p.vent_c for p in poses], axis=2)  # (F, K, C, 3)
    normal_c = np.stack([p.axis_c for p in poses], axis=2)
    diameter = np.stack([p.diameter_m for p in poses], axis=2)
    spin = np.stack([np.radians(look.spin_deg_s * (instants - bet_zero_s) + 37.0 * c) for c in range(len(poses))], axis=2)
    mounting = camera.require_mounting()
    chutes = vehicle.chutes
    attach_c = body_to_camera(camera, np.array([ch.attach_point_m for ch in chutes]) - mounting.position_m)

    def ar1(sigma: float, rho: float, shape: tuple[int, ...], generator: np.random.Generator | None = None) -> NDArray[np.float64]:
        out = np.zeros(shape)
        noise = (generator or rng).standard_normal(shape)
        out[0] = noise[0] * sigma
        for i in range(1, shape[0]):
            out[i] = rho * out[i - 1] + math.sqrt(1 - rho**2) * sigma * noise[i]
        return out

    weave = ar1(look.gate_weave_px, 0.6, (frames, 2)) if look.gate_weave_px > 0 else np.zeros((frames, 2))
    gain = 1.0 + (ar1(look.flicker, 0.3, (frames,)) if look.flicker > 0 else np.zeros(frames))
    grain_offset = rng.integers(0, _GRAIN_MARGIN, size=(frames, 2))
    elapsed = timing.bet_s - timing.bet_s[0]
    drift = look.cloud_drift_px_s * elapsed
    cloud_offset = np.stack([np.round(drift * 0.8), np.round(drift * 0.35)], axis=1).astype(np.int64)
    dust = []
    for _ in range(frames):
        n = rng.poisson(look.dust_per_frame) if look.dust_per_frame > 0 else 0
        specks = np.column_stack(
            [
                rng.uniform(0, camera.width_px, n),
                rng.uniform(0, camera.height_px, n),
                rng.uniform(0.7, 2.8, n),
                rng.choice([25.0, 235.0], n, p=[0.7, 0.3]),
            ]
        )
        dust.append(specks)
    plan = FramePlan(
        vent_c=vent_c,
        normal_c=normal_c,
        diameter_m=diameter,
        spin_rad=spin,
        attach_c=attach_c,
        weave_px=weave,
        gain=gain,
        grain_offset=grain_offset,
        cloud_offset=cloud_offset,
        dust=dust,
    )
    # what scanned film brings, drawn from their own generator: a look without them renders as it always has
    extra = np.random.default_rng([seed, 5])
    if look.flicker_tilt > 0:
        plan.tilt = ar1(look.flicker_tilt, 0.5, (frames,), extra)
    if look.scratches > 0:
        w = camera.width_px
        x0 = extra.uniform(0.05 * w, 0.95 * w, look.scratches)
        sway = extra.uniform(2.0, 25.0, look.scratches)
        period = extra.uniform(20.0, 120.0, look.scratches)  # frames
        phase = extra.uniform(0, 2 * math.pi, look.scratches)
        width = extra.uniform(0.8, 2.2, look.scratches)
        level = extra.choice([30.0, 225.0], look.scratches, p=[0.4, 0.6])
        seen = extra.random((frames, look.scratches)) < 0.85
        t = np.arange(frames)[:, None]
        x = x0 + sway * np.sin(2 * math.pi * t / period + phase)
        plan.scratches = [np.column_stack([x[f][seen[f]], width[seen[f]], level[seen[f]]]) for f in range(frames)]
    return plan


_MARGIN = 72  # ideal-canvas margin around the frame, px (covers the barrel distortion and weave)
_GRAIN_MARGIN = 64  # grain tile margin for random crops, px
_CLOUD_TRAVEL = 160  # sky texture margin for the cloud drift, px

_LINE_BGR = np.array([48.0, 48.0, 54.0])
_SKIRT_BAND_HALF_M = 0.07  # half the skirt band's width, metres


def _blend(roi: NDArray[np.uint8], premultiplied: NDArray[np.float32], transmission: NDArray[np.float32]) -> None:
    """In place: ``roi = roi * transmission + premultiplied`` (float maths, rounded back to uint8)."""
    mixed = roi.astype(np.float32)
    cv2.multiply(mixed, transmission.astype(np.float32, copy=False), dst=mixed)
    cv2.add(mixed, premultiplied.astype(np.float32, copy=False), dst=mixed)
    roi[...] = cv2.convertScaleAbs(mixed)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], scales: tuple[int, ...]) -> NDArray[np.float32]:
    """Fractal noise in [0, 1]: octaves of upsampled white noise."""
    h, w = shape
    total = np.zeros(shape, np.float32)
    weight = 0.0
    for i, scale in enumerate(scales):
        small = rng.standard_normal((max(2, h // scale + 2), max(2, w // scale + 2))).astype(np.float32)
        big = cv2.resize(small, (w + 2 * scale, h + 2 * scale), interpolation=cv2.INTER_CUBIC)[scale : scale + h, scale : scale + w]
        amplitude = 0.55**i
        total += amplitude * big
        weight += amplitude
    total /= weight
    return (total - total.min()) / (total.max() - total.min() + 1e-9)


class SceneRenderer:
    """Renders frames of one film. Build once (the static layers are costly), then
    call :meth:`render` per frame; a pure function of the frame's plan.

    Parameters
    ----------
    camera : Camera
        The rendered world's camera.
    vehicle : Vehicle
    look : FilmLook
    seed : int
    """

    def __init__(self, camera: Camera, vehicle: Vehicle, look: FilmLook, seed: int):
        self.camera, self.vehicle, self.look = camera, vehicle, look
        w, h = camera.width_px, camera.height_px
        self.canvas_size = (w + 2 * _MARGIN, h + 2 * _MARGIN)
        rng = np.random.default_rng([seed, 2])
        # lens: for each distorted output pixel, the ideal canvas pixel it sees
        v, u = np.mgrid[0:h, 0:w].astype(np.float64)
        ideal = pixels_to_undistorted_pixels(camera, np.stack([u, v], axis=-1))
        if not np.all(np.isfinite(ideal)):
            raise DrogueError("the lens model cannot be inverted over the whole frame; check the distortion")
        self.map_x = (ideal[..., 0] + _MARGIN).astype(np.float32)
        self.map_y = (ideal[..., 1] + _MARGIN).astype(np.float32)
        self.sky = self._make_sky(rng)
        self.glare = self._make_glare()
        self.structure = self._make_structure() if look.capsule_structure else None
        radius = np.hypot((u - camera.cx_px) / (w / 2), (v - camera.cy_px) / (h / 2)) / math.sqrt(2)
        vignette = 1.0 - look.vignetting * np.clip(radius, 0, 1.3) ** 2
        if look.exposure_gradient > 0:  # uneven exposure across the frame, along a direction
            a = math.radians(look.exposure_gradient_deg)
            along = ((u - w / 2) * math.cos(a) + (v - h / 2) * math.sin(a)) / (abs(w * math.cos(a)) + abs(h * math.sin(a)))
            vignette = vignette * (1.0 + look.exposure_gradient * along)
        vignette = np.clip(vignette, 0, 1)
        self.vignette = cv2.merge([np.round(vignette * 255).astype(np.uint8)] * 3)  # 255 = 1
        self.gate = np.round(gate_aperture(w, h, look.gate_edge_px) * 255).astype(np.uint8) if look.gate_edge_px > 0 else None  # 255 = 1
        if look.grain_sigma > 0:
            tile = rng.standard_normal((h + _GRAIN_MARGIN, w + _GRAIN_MARGIN)).astype(np.float32)
            if look.grain_size_px > 0.3:
                tile = cv2.GaussianBlur(tile, (0, 0), look.grain_size_px)
            tile = np.round(tile * (look.grain_sigma / tile.std()))
            # luminance grain (the same in every channel), split in two saturating uint8 layers
            self.grain = (cv2.merge([np.clip(tile, 0, 255).astype(np.uint8)] * 3), cv2.merge([np.clip(-tile, 0, 255).astype(np.uint8)] * 3))
        else:
            self.grain = None
        if look.gamma != 1.0 or look.contrast != 1.0:
            levels = np.arange(256, dtype=np.float64) / 255.0
            curve = 0.5 + look.contrast * (levels**look.gamma - 0.5)
            self.tone = np.clip(np.round(255.0 * curve), 0, 255).astype(np.uint8)
        else:
            self.tone = None
        self.defocus = self._make_defocus(radius) if look.defocus_px > 0 or look.defocus_edge_px > 0 else None
        self.lateral_colour = self._make_lateral_colour() if look.chromatic_aberration != 0 else None
        self.fade = self._make_fade() if (look.colour_cast_bgr != (1.0, 1.0, 1.0) or look.saturation != 1.0 or look.black_level > 0) else None
        self._canvas = np.empty((self.canvas_size[1], self.canvas_size[0], 3), np.uint8)
        self._line_mask = np.zeros((self.canvas_size[1], self.canvas_size[0]), np.uint8)
        self._textures = [self._make_canopy_texture(chute) for chute in vehicle.chutes]

    # static layers -------------------------------------------------------------------------

    def _make_defocus(self, radius: NDArray[np.float64]) -> tuple[float, float, NDArray[np.float32]]:
        """Soft focus: the blur at the principal point and at the corners, px, and each pixel's share of the latter."""
        weight = np.clip(radius, 0, 1) ** 2
        return self.look.defocus_px, self.look.defocus_px + self.look.defocus_edge_px, cv2.merge([weight.astype(np.float32)] * 3)

    def _make_lateral_colour(self) -> tuple[NDArray[np.float32], ...]:
        """Lateral colour: where the red and the blue channel sample the image (magnified by 1 + k and 1 - k)."""
        k, cam = self.look.chromatic_aberration, self.camera
        v, u = np.mgrid[0 : cam.height_px, 0 : cam.width_px].astype(np.float32)
        maps = []
        for scale in (1.0 - k, 1.0 + k):  # blue, red
            maps += [(cam.cx_px + (u - cam.cx_px) / scale).astype(np.float32), (cam.cy_px + (v - cam.cy_px) / scale).astype(np.float32)]
        return tuple(maps)

    def _make_fade(self) -> NDArray[np.float32]:
        """Faded stock as one 3x4 colour transform: the cast per channel, the colour left, the blacks lifted."""
        look = self.look
        cast = np.asarray(look.colour_cast_bgr, np.float64)
        sat = look.saturation
        matrix = sat * np.diag(cast) + (1.0 - sat) * np.tile(cast / 3.0, (3, 1))
        matrix *= (255.0 - look.black_level) / 255.0
        return np.hstack([matrix, np.full((3, 1), look.black_level)]).astype(np.float32)

    def _make_sky(self, rng: np.random.Generator) -> NDArray[np.float32]:
        cw, ch = self.canvas_size
        h, w = ch + _CLOUD_TRAVEL, cw + _CLOUD_TRAVEL
        rows = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
        top, bottom = np.array(self.look.sky_top_bgr, np.float32), np.array(self.look.sky_bottom_bgr, np.float32)
        sky = np.broadcast_to(top + (bottom - top) * rows, (h, w, 3)).copy()
        if self.look.cloud_cover > 0:
            noise = _smooth_noise(rng, (h, w), (256, 128, 64, 24, 10))
            threshold = 1.0 - self.look.cloud_cover
            density = np.clip((noise - threshold) / 0.18, 0, 1) ** 1.5
            cloud = np.array(self.look.cloud_bgr, np.float32)
            shade = (0.88 + 0.12 * _smooth_noise(rng, (h, w), (48, 16)))[..., None]
            sky = sky * (1 - density[..., None]) + cloud * shade * density[..., None]
        return np.clip(np.round(sky), 0, 255).astype(np.uint8)

    def _make_glare(self) -> NDArray[np.uint8] | None:
        if self.look.glare <= 0:
            return None
        cw, ch = self.camera.size  # veiling glare is a lens effect: laid on the distorted frame
        v, u = np.mgrid[0:ch, 0:cw].astype(np.float32)
        sun = (
            np.array([cw + 50.0, -90.0], np.float32)
            if self.look.sun_position is None  # just outside the top-right corner
            else np.array([self.look.sun_position[0] * cw, self.look.sun_position[1] * ch], np.float32)
        )
        r = np.hypot(u - sun[0], v - sun[1])
        glow = np.exp(-r / 520.0) + 0.35 * np.exp(-r / 170.0)
        # a faint flare streak through the frame centre
        direction = np.array([cw / 2, ch / 2], np.float32) - sun
        direction /= np.linalg.norm(direction)
        across = np.abs((u - sun[0]) * direction[1] - (v - sun[1]) * direction[0])
        streak = 0.12 * np.exp(-across / 6.0) * np.exp(-r / 1400.0)
        layer = (self.look.glare * (glow + streak)).astype(np.float32)
        layer = np.repeat(layer[..., None], 3, axis=2) * np.array([0.9, 0.97, 1.0], np.float32)
        return np.clip(np.round(layer), 0, 255).astype(np.uint8)

    def _make_structure(self) -> tuple[tuple[slice, slice], NDArray[np.float32], NDArray[np.float32]]:
        """A piece of the capsule (back-shell edge and a bracket) in the lower-left corner.

        Drawn in the ideal canvas at the place whose distorted image is the
        corner, so it is distorted like the rest of the scene.
        """
        cam = self.camera
        w, h = cam.width_px, cam.height_px
        t = np.linspace(0, 1, 40)
        edge = np.column_stack([t * 0.30 * w, h * (0.70 + 0.30 * t**1.6)])  # curved back-shell edge
        outline = np.vstack([[[-_MARGIN + 1.0, h * 0.70]], edge, [[0.30 * w, h + _MARGIN - 1.0], [-_MARGIN + 1.0, h + _MARGIN - 1.0]]])
        inside_frame = np.clip(outline, [0, 0], [w - 1, h - 1])
        ideal = pixels_to_undistorted_pixels(cam, inside_frame) + _MARGIN
        ideal[outline[:, 0] < 0, 0] = 0
        ideal[outline[:, 1] > h - 1, 1] = self.canvas_size[1] - 1
        mask = np.zeros((self.canvas_size[1], self.canvas_size[0]), np.uint8)
        cv2.fillPoly(mask, [np.round(ideal * 16).astype(np.int32)], 255, cv2.LINE_AA, shift=4)
        corners = np.array([[0.05 * w, 0.80 * h], [0.13 * w, 0.78 * h], [0.14 * w, 0.83 * h], [0.06 * w, 0.86 * h]])
        bracket = pixels_to_undistorted_pixels(cam, corners) + _MARGIN
        cv2.fillConvexPoly(mask, np.round(bracket * 16).astype(np.int32), 255, cv2.LINE_AA, shift=4)
        ys, xs = np.nonzero(mask)
        box = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
        alpha = (mask[box].astype(np.float32) / 255.0)[..., None]
        alpha3 = np.repeat(alpha, 3, axis=2)
        hh, ww = alpha.shape[:2]
        yy, xx = np.mgrid[0:hh, 0:ww].astype(np.float32)
        base = 52.0 + 26.0 * (xx / ww) - 12.0 * (yy / hh)
        color = np.stack([base * 1.02, base, base * 0.96], axis=-1).astype(np.float32)
        # a bright rim along the edge (sunlit lip) and a bolt row
        edge_ideal = pixels_to_undistorted_pixels(cam, edge) + _MARGIN - [box[1].start, box[0].start]
        lip = np.zeros((hh, ww), np.uint8)
        cv2.polylines(lip, [np.round(edge_ideal * 16).astype(np.int32)], False, 255, 3, cv2.LINE_AA, shift=4)
        for p in edge_ideal[4:36:4]:
            q = p + [6.0, 14.0]
            cv2.circle(lip, (int(q[0] * 16), int(q[1] * 16)), 3 * 16, 160, -1, cv2.LINE_AA, shift=4)
        color += (lip.astype(np.float32) / 255.0 * 110.0)[..., None]
        return box, color * alpha3, 1.0 - alpha3

    # per-frame layers --------------------------------------------------------------------------

    def _make_canopy_texture(self, chute: Chute) -> tuple[NDArray[np.float32], float]:
        """The canopy seen from the riser side, in its own plane: premultiplied BGRA.

        Returns the texture (N, N, 4) and its scale in texels per metre. One texel
        is half an image pixel at the nominal trailing distance; the texture is
        evaluated with 3x3 supersampling, so its edges are antialiased.
        """
        look = self.look
        texels_per_m = 2.0 * self.camera.fx_px / chute.trailing_distance_m
        R = chute.inflated_diameter_m / 2
        n = int(math.ceil(2 * R * 1.04 * texels_per_m)) | 1  # odd: the vent centre is a texel centre
        centre = (n - 1) / 2
        sub = 3
        acc = np.zeros((n, n, 4), np.float64)
        vent_r = chute.vent_diameter_m / 2
        ribbons = look.ribbons
        first_colour, second_colour = (np.array(c, np.float64) for c in look.gore_colours_bgr)
        band_half_m = look.vent_band_width_m / 2
        haze = self.sky.reshape(-1, 3)[::9973].mean(axis=0)
        for i in range(sub):
            for j in range(sub):
                ty, tx = np.mgrid[0:n, 0:n].astype(np.float64)
                x = (tx + (j + 0.5) / sub - 0.5 - centre) / texels_per_m
                y = (ty + (i + 0.5) / sub - 0.5 - centre) / texels_per_m
                rho = np.hypot(x, y)
                theta = np.arctan2(y, x)
                disk = rho <= R
                hole = rho >= vent_r
                # ribbons (concentric) with gaps through which the sky shows
                phase = (rho - vent_r) / ((R - vent_r) / ribbons)
                ribbon = (phase - np.floor(phase)) < look.ribbon_fill
                if look.solid_skirt:  # the skirt band (the outer 0.14 m) solid, whatever the ribbons: the canopy ends in fabric
                    ribbon |= R - rho < 2 * _SKIRT_BAND_HALF_M
                opacity = disk * hole * np.where(ribbon, 1.0, look.gap_opacity)
                # gores: two-colour panels (by gore or by band), radial tapes on the seams, vent and skirt bands
                gore_pos = theta * chute.gores / (2 * np.pi)
                gore = np.floor(gore_pos).astype(np.int64) % chute.gores
                seam_m = np.abs(gore_pos - np.round(gore_pos)) * 2 * np.pi * rho / chute.gores
                factor = np.minimum.reduce(
                    [
                        np.where(seam_m < 0.045, look.seam_factor, 1.0),
                        np.where(np.abs(rho - vent_r - band_half_m) < band_half_m, look.vent_band_factor, 1.0),
                        np.where(np.abs(R - rho - _SKIRT_BAND_HALF_M) < _SKIRT_BAND_HALF_M, look.skirt_band_factor, 1.0),
                    ]
                )
                if look.gore_pattern == "bands":
                    band = np.floor(np.clip((rho - vent_r) / (R - vent_r), 0, 0.999) * look.band_count).astype(np.int64)
                    first = (band % 2 == 0)[..., None]
                else:
                    first = ((gore // look.gore_group) % 2 == 0)[..., None]
                shading = (0.82 + 0.18 * (rho / R))[..., None]
                fabric = np.where(first, first_colour, second_colour) * shading
                fabric = fabric * factor[..., None]
                fabric = haze + look.canopy_contrast * (fabric - haze)
                acc[..., :3] += fabric * opacity[..., None]
                acc[..., 3] += opacity
                if look.vent_cover > 0:
                    # a mesh across the vent hole, in the fabric's mean colour
                    mesh = (rho < vent_r) * look.vent_cover
                    colour = haze + look.canopy_contrast * ((first_colour + second_colour) / 2 * 0.82 - haze)
                    acc[..., :3] += colour * mesh[..., None]
                    acc[..., 3] += mesh
        return (acc / sub**2).astype(np.float32), texels_per_m

    def _canopy(self, canvas: NDArray[np.float32], plan: FramePlan, f: int, c: int) -> None:
        """Composite chute ``c`` into the canvas, averaged over the sub-frame instants (motion blur).

        A disk in space projects to the ideal image by a homography,
        ``H = K [e1 e2 V]`` from disk-plane metres; the texture is warped with it.
        """
        cam, chute = self.camera, self.vehicle.chutes[c]
        texture, texels_per_m = self._textures[c]
        k = plan.vent_c.shape[1]
        vents = plan.vent_c[f, :, c]
        if np.any(vents[:, 2] <= 1.0):
            return
        radii = plan.diameter_m[f, :, c] / 2
        centre = normalized_to_pixels(cam, vents[:, :2] / vents[:, 2:3]) + _MARGIN
        extent = cam.fx_px * radii / vents[:, 2] * 1.6 + 3  # generous: oblique views stretch the disk
        x0 = int(max(0, np.floor(np.min(centre[:, 0] - extent))))
        x1 = int(min(canvas.shape[1], np.ceil(np.max(centre[:, 0] + extent)) + 1))
        y0 = int(max(0, np.floor(np.min(centre[:, 1] - extent))))
        y1 = int(min(canvas.shape[0], np.ceil(np.max(centre[:, 1] + extent)) + 1))
        if x1 <= x0 or y1 <= y0:
            return
        K_roi = cam.K.copy()
        K_roi[0, 2] += _MARGIN - x0
        K_roi[1, 2] += _MARGIN - y0
        t_centre = (texture.shape[0] - 1) / 2
        acc = np.zeros((y1 - y0, x1 - x0, 4), np.float32)
        for s in range(k):
            e1, e2 = disk_basis(plan.normal_c[f, s, c])
            spin = plan.spin_rad[f, s, c]
            a1 = math.cos(spin) * e1 + math.sin(spin) * e2
            a2 = -math.sin(spin) * e1 + math.cos(spin) * e2
            scale = (radii[s] / (chute.inflated_diameter_m / 2)) / texels_per_m  # metres per texel
            disk_from_texture = np.array([[scale, 0, -t_centre * scale], [0, scale, -t_centre * scale], [0, 0, 1.0]])
            H = K_roi @ np.column_stack([a1, a2, vents[s]]) @ disk_from_texture
            acc += cv2.warpPerspective(texture, H, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        if k > 1:
            acc *= np.float32(1.0 / k)
        if self.look.canopy_shadow > 0:  # a soft shadow band across the canopy, fixed in the image
            a = math.radians(self.look.canopy_shadow_deg)
            yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
            middle = centre.mean(axis=0)
            reach = float(cam.fx_px * radii.mean() / vents[:, 2].mean())
            along = ((xx - middle[0]) * math.cos(a) + (yy - middle[1]) * math.sin(a)) / max(reach, 1.0)
            shade = 1.0 - self.look.canopy_shadow * np.clip((along + 0.2) / 0.6, 0, 1)  # from a little before the vent outward
            acc[..., :3] *= shade[..., None]
        _blend(canvas[y0:y1, x0:x1], acc[..., :3], np.repeat(1 - acc[..., 3:4], 3, axis=2))

    def _lines(self, canvas: NDArray[np.float32], plan: FramePlan, f: int, c: int) -> None:
        """Risers and suspension lines of chute ``c`` at mid-exposure, in front of the canopies."""
        cam, chute = self.camera, self.vehicle.chutes[c]
        mid = plan.vent_c.shape[1] // 2
        V, n, R = plan.vent_c[f, mid, c], plan.normal_c[f, mid, c], plan.diameter_m[f, mid, c] / 2
        if V[2] <= 1.0:
            return
        attach = plan.attach_c[c]
        confluence = V - n * chute.suspension_line_length_m
        e1, e2 = disk_basis(n)
        angles = plan.spin_rad[f, mid, c] + 2 * np.pi * np.arange(chute.gores) / chute.gores
        rim = V + R * (np.cos(angles)[:, None] * e1 + np.sin(angles)[:, None] * e2)

        def to_canvas(p: NDArray[np.float64]) -> NDArray[np.float64]:
            p = np.atleast_2d(p)
            return normalized_to_pixels(cam, p[:, :2] / p[:, 2:3]) + _MARGIN

        mask = self._line_mask
        q = to_canvas(confluence)[0]
        pts = [q]
        line_level = int(round(120 * self.look.line_strength))  # thin lines: partial coverage
        for r in to_canvas(rim):
            if line_level > 0:
                cv2.line(mask, tuple(np.round(q * 16).astype(int)), tuple(np.round(r * 16).astype(int)), line_level, 1, cv2.LINE_AA, shift=4)
            pts.append(r)
        # the riser, from where it enters the view (4 m in front of the camera) to the confluence
        z_near = 4.0
        riser_level = int(round(200 * self.look.riser_strength))
        if confluence[2] > z_near and riser_level > 0:
            s = (z_near - attach[2]) / (confluence[2] - attach[2]) if attach[2] < z_near else 0.0
            near = attach + s * (confluence - attach)
            a, b = to_canvas(near)[0], q
            width_a = max(1.0, cam.fx_px * 0.05 / near[2])
            width_b = max(1.0, cam.fx_px * 0.05 / confluence[2])
            along = b - a
            if np.linalg.norm(along) > 1e-6:
                perp = np.array([-along[1], along[0]]) / np.linalg.norm(along)
                quad = np.array([a + perp * width_a / 2, b + perp * width_b / 2, b - perp * width_b / 2, a - perp * width_a / 2])
                cv2.fillConvexPoly(mask, np.round(quad * 16).astype(np.int32), riser_level, cv2.LINE_AA, shift=4)
                pts += list(quad)
        pts = np.array(pts)
        x0 = int(max(0, np.floor(pts[:, 0].min()) - 2))
        x1 = int(min(canvas.shape[1], np.ceil(pts[:, 0].max()) + 3))
        y0 = int(max(0, np.floor(pts[:, 1].min()) - 2))
        y1 = int(min(canvas.shape[0], np.ceil(pts[:, 1].max()) + 3))
        if x1 <= x0 or y1 <= y0:
            return
        m = (mask[y0:y1, x0:x1].astype(np.float32) / 255.0)[..., None]
        _blend(canvas[y0:y1, x0:x1], m * _LINE_BGR.astype(np.float32), np.repeat(1 - m, 3, axis=2))
        mask[y0:y1, x0:x1] = 0

    def render(self, plan: FramePlan, f: int) -> NDArray[np.uint8]:
        """Frame ``f`` of the plan as a BGR uint8 image (height, width, 3): the ideal view, through the lens, on film."""
        return self._on_film(self._through_lens(self._ideal_view(plan, f), plan, f), plan, f)

    def _ideal_view(self, plan: FramePlan, f: int) -> NDArray[np.uint8]:
        """The sky, the canopies far first, their lines and the capsule's structure, on the canvas."""
        cw, ch = self.canvas_size
        ox, oy = (int(v) % _CLOUD_TRAVEL for v in plan.cloud_offset[f])
        canvas = self._canvas
        np.copyto(canvas, self.sky[oy : oy + ch, ox : ox + cw])
        order = np.argsort(-np.linalg.norm(plan.vent_c[f, 0], axis=1))  # far chute first
        for c in order:
            self._canopy(canvas, plan, f, int(c))
        if self.look.suspension_lines:
            for c in order:
                self._lines(canvas, plan, f, int(c))
        if self.structure is not None:
            box, premultiplied, transmission = self.structure
            _blend(canvas[box], premultiplied, transmission)
        return canvas

    def _through_lens(self, canvas: NDArray[np.uint8], plan: FramePlan, f: int) -> NDArray[np.uint8]:
        """The canvas through the lens: distorted (and woven) into the frame, its lateral colour and defocus."""
        dx, dy = plan.weave_px[f]
        if dx or dy:
            image = cv2.remap(canvas, self.map_x - np.float32(dx), self.map_y - np.float32(dy), cv2.INTER_LINEAR)
        else:
            image = cv2.remap(canvas, self.map_x, self.map_y, cv2.INTER_LINEAR)
        if self.lateral_colour is not None:  # the lens: red and blue magnified apart
            bx, by, rx, ry = self.lateral_colour
            blue, green, red = cv2.split(image)
            edge = cv2.BORDER_REPLICATE
            image = cv2.merge(
                [cv2.remap(blue, bx, by, cv2.INTER_LINEAR, borderMode=edge), green, cv2.remap(red, rx, ry, cv2.INTER_LINEAR, borderMode=edge)]
            )
        if self.defocus is not None:  # the lens: soft, softer towards the corners
            centre, corner, weight = self.defocus
            sharp = cv2.GaussianBlur(image, (0, 0), centre) if centre > 0 else image
            soft = cv2.GaussianBlur(image, (0, 0), corner).astype(np.float32)
            image = np.clip(sharp + weight * (soft - sharp), 0, 255).astype(np.uint8)
        return image

    def _on_film(self, image: NDArray[np.uint8], plan: FramePlan, f: int) -> NDArray[np.uint8]:
        """The image as the film and its scan give it: exposure, flicker, halation, glare, tone, fade, grain, dust,
        scratches, compression."""
        # the film: uint8 arithmetic saturates, as exposure does
        look = self.look
        out = cv2.multiply(image, self.vignette, scale=float(plan.gain[f]) * look.exposure_gain / 255.0)
        if self.gate is not None:  # the gate's edge, fixed to the camera: it moves on the film with the weave, as the image does
            dx, dy = plan.weave_px[f]
            gate = cv2.warpAffine(self.gate, np.float32([[1, 0, dx], [0, 1, dy]]), (out.shape[1], out.shape[0]), flags=cv2.INTER_LINEAR)
            out = cv2.multiply(out, cv2.merge([gate] * 3), scale=1 / 255.0)
        if plan.tilt is not None:  # uneven flicker: this frame's exposure tilted top to bottom
            h = out.shape[0]
            rows = (1.0 + plan.tilt[f] * (np.arange(h, dtype=np.float32) / (h - 1) - 0.5) * 2)[:, None, None]
            out = np.clip(out * rows, 0, 255).astype(np.uint8)
        if look.halation > 0:
            # light scattered back from the film base around the bright areas
            bright = cv2.subtract(out, np.full_like(out, 180))
            cv2.scaleAdd(cv2.GaussianBlur(bright, (0, 0), 6.0), look.halation, out, dst=out)
        if self.glare is not None:
            cv2.add(out, self.glare, dst=out)
        if self.tone is not None:
            out = cv2.LUT(out, self.tone)
        if self.fade is not None:
            out = cv2.transform(out, self.fade)
        if not look.colour:
            out = cv2.cvtColor(cv2.cvtColor(out, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
        if self.grain is not None:
            gx, gy = (int(v) for v in plan.grain_offset[f])
            h, w = out.shape[:2]
            cv2.add(out, self.grain[0][gy : gy + h, gx : gx + w], dst=out)
            cv2.subtract(out, self.grain[1][gy : gy + h, gx : gx + w], dst=out)
        for x, y, r, level in plan.dust[f]:
            cv2.circle(out, (int(x * 16), int(y * 16)), int(r * 16), (level, level, level), -1, cv2.LINE_AA, shift=4)
        for x, width, level in plan.scratches[f] if plan.scratches else ():
            cv2.line(
                out, (int(x * 16), 0), (int(x * 16), (out.shape[0] - 1) * 16), (level, level, level), max(1, int(round(width))), cv2.LINE_AA, shift=4
            )
        if look.jpeg_quality > 0:
            ok, data = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(look.jpeg_quality)])
            out = cv2.imdecode(data, cv2.IMREAD_COLOR)
        return out
