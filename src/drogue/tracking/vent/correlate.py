"""The correlate stage: track each drogue vent by normalized cross-correlation.

Per chute and frame (:class:`VentTracker`):

1. predict the vent from the last two measurements (constant velocity);
2. correlate a vent-centred *keyframe* template (``TM_CCOEFF_NORMED``) over a
   search window around the prediction, with the other chute's vent masked out
   (the identity guard: two identical vents must not be taken for each other);
3. locate the peak to sub-pixel precision by a least-squares paraboloid on its
   3x3 neighbourhood;
4. score it: the peak value and the peak-to-sidelobe ratio (PSR); a per-sample
   uncertainty in pixels (:class:`UncertaintyModel`: the match's Cramer-Rao bound,
   the vent-edge fit's residual and shift, and the creep of frames matched without
   a fit, calibrated against synthetic truth);
5. decide the status: ``tracked``, ``coasted`` (a weak or missing peak: the
   position is only predicted, no angle is reported), ``lost`` (coasted too
   long, or out of the frame: it is searched for in a wider window every frame),
   ``reacquired`` (the first confident match after a loss);
6. drift control: the template is a keyframe, not the last match (a
   frame-to-frame template walks away), re-cut on the fitted vent; where the
   vent cannot be fitted it is renewed only when its correlation falls below
   ``rekey_score`` on a confident match (each renewal is counted), and after a
   few such frames the canopy's centre of symmetry anchors it (:class:`CanopyAnchor`).
   A vent lost for long is found again by :class:`drogue.tracking.finding.reacquire.Reacquisition`.

A forward-backward check (:func:`drogue.tracking.following.backward.backward_pass`) tracks the film again
backwards from the last frame, on crops kept during the forward pass, and reports
per frame how far the two tracks disagree.

The tracker works on grey crops of the frame only (never converting or copying
the whole frame), so it costs a small fraction of the decoding.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.tracking.status import Status
from drogue.tracking.vent.edge import fit_vent_edge
from drogue.tracking.vent.geometry import VentGeometry
from drogue.tracking.vent.structure import MAD_PER_SIGMA, FilmNoise
from drogue.tracking.vent.symmetry import canopy_centre_near


@dataclass(frozen=True)
class UncertaintyModel:
    """How a sample's uncertainty (per image axis, pixels) is made up, calibrated on films with truth.

    A sample whose vent hole was fitted:
    ``sigma^2 = crb^2 + (fit_residual * r)^2 + (fit_shift * d)^2``, with ``crb`` the
    correlation peak's Cramer-Rao bound, ``r`` the fit's RMS edge residual and ``d`` how far
    the fit moved the correlation peak (pixels). The bound alone was 2x too small on the
    ``pa1`` films and 10-60x on ``harsh``: it takes the template's pixels as independent,
    and a vent-edge fit in grain can settle on a wrong, self-consistent contour that its
    residual and shift reveal. A sample matched without a fit (the hole lost in grain or
    blur) adds ``drift_px2_per_frame`` for every frame since the last fit: its keyframe,
    re-cut on matches and not on the vent, creeps (where the canopy's centre anchors the track,
    :class:`CanopyAnchor`, its median offset and scatter bound it instead). The factors
    are maximum-likelihood fits of the errors against the truth on the ``pa1`` and
    ``harsh`` renders of seed 7 (``python benchmarks/calibrate_uncertainty.py`` refits
    them and checks them on a render it did not fit, seed 11: 98 % of the ``pa1``
    errors within 2 sigma, 76 % and 82 % on the two ``harsh`` renders, against 86 % for
    an exact 2-D Gaussian).
    """

    fit_residual: float = 0.54
    fit_shift: float = 0.66
    drift_px2_per_frame: float = 0.26
    #: the centre of symmetry's own sigma (its peak's curvature against the residual, which counts every grid
    #: cell as independent where the grain and the blur make neighbours alike) is 6x too small: the factor that
    #: puts 95 % of the centre-placed samples' errors within 2.45 sigma over 10 dev films in both grades
    #: (between 3 and 11 film by film, the high ones shadowed or banded canopies, whose centre is biased)
    centre_scale: float = 6.0

    def centre_px(self, curvature_sigma_px: float) -> float:
        """Sigma of a vent placed by its canopy's centre of symmetry, from the centre's own (the symmetry peak's
        curvature against its residual, :attr:`~drogue.tracking.vent.symmetry.CanopyCentre.sigma_px`), pixels."""
        return max(self.centre_scale * curvature_sigma_px, SYMMETRY_SIGMA_PX)

    def fitted_px(self, residual_px: float, shift_px: float, crb_px: float = 0.0) -> float:
        """Sigma of a sample whose vent hole was fitted (RMS edge residual, the fit's shift of the peak), pixels."""
        return math.sqrt(crb_px**2 + (self.fit_residual * residual_px) ** 2 + (self.fit_shift * shift_px) ** 2)

    def unfitted_px(self, last_fitted_px: float, frames_since_fit: int, crb_px: float = 0.0) -> float:
        """Sigma of a sample matched ``frames_since_fit`` frames after the last fitted one (whose sigma is given), pixels."""
        return math.sqrt(crb_px**2 + last_fitted_px**2 + self.drift_px2_per_frame * frames_since_fit)


#: How far about a fitted vent its canopy's centre of symmetry is looked for, pixels.
SYMMETRY_CHECK_PX = 3.0
#: A fit is confirmed when that centre lies within this (or three of the fit's sigmas) of it, pixels: the
#: centre's own scatter about the vent is 0.1-0.3 px on every dev look.
SYMMETRY_AGREE_PX = 1.0
#: The least sigma of a sample placed by the centre of symmetry, pixels (its scatter on the dev looks).
SYMMETRY_SIGMA_PX = 0.3


@dataclass(frozen=True)
class CanopyAnchor:
    """Drift control where the vent hole cannot be fitted (heavy grain): the canopy's centre of symmetry.

    After ``after_frames`` frames matched without a vent fit, the canopy's centre of
    symmetry (:func:`drogue.tracking.vent.symmetry.centre_of_symmetry`) is found near the track
    every frame; the median of its offsets from the track over the last ``frames`` frames
    (at least ``min_frames``) moves the track, and its keyframe, when it exceeds
    ``shift_px``. ``pa1`` films, whose vent is fitted on every frame, rarely use it.

    Centres farther than ``reach_px`` from the track are not counted. It is a little over a
    vent diameter, so that a rough start is pulled back within a few frames, and not so far
    that another canopy's centre is taken. Not used where another canopy lies on this one's
    grid (it would pull the centre).
    """

    after_frames: int = 3
    frames: int = 12
    min_frames: int = 6
    shift_px: float = 1.0
    reach_px: float = 16.0


@dataclass(frozen=True)
class TrackerSettings:
    """Tuning of :class:`VentTracker` (pixels are distorted image pixels).

    Attributes
    ----------
    template_radius_px : int
        Half-size of the square vent template.
    search_radius_px : int
        Half-size of the search window beyond the template, around the prediction.
    reacquire_radius_px : int
        Search half-size while lost.
    min_score, min_psr : float
        A match weaker than either is not a measurement.
    rekey_score : float
        Renew the keyframe when a confident match correlates less than this fraction of
        the first correlation after the keyframe was cut.
    coast_frames : int
        Frames of coasting before the vent is declared lost.
    exclusion_radius_px : float
        Around the other chute's vent, no peak is accepted (identity guard).
    vent_diameter_px : float
        Expected vent diameter; when > 0 each correlation peak is refined by fitting
        the vent hole's edge (an absolute measurement: the keyframe is then re-cut
        on the vent every frame and cannot drift away from it).
    refine_max_shift_px : float
        A vent fit further than this from the correlation peak is not trusted.
    reacquire_score : float
        While lost, a peak must correlate at least this fraction of the vent's
        typical correlation (a running mean of its accepted matches: in heavy grain even
        a perfect match correlates well below 1) to be taken as the vent again; where
        the geometry says another canopy may cover the vent, a visible vent hole is
        required too.
    gate_px : float
        While tracking, a peak further than this from the prediction is not the vent
        (the vent left the view and something else matches); while lost, any
        confident peak in the wide window is accepted.
    uncertainty : UncertaintyModel
        How each sample's ``sigma_px`` is made up.
    canopy_anchor : CanopyAnchor
        Drift control by the canopy's centre of symmetry where the vent hole cannot be fitted.
    """

    template_radius_px: int = 18
    search_radius_px: int = 12
    reacquire_radius_px: int = 90
    min_score: float = 0.6
    min_psr: float = 3.0
    rekey_score: float = 0.88
    coast_frames: int = 4
    exclusion_radius_px: float = 12.0
    vent_diameter_px: float = 0.0
    refine_max_shift_px: float = 1.5
    gate_px: float = 6.0
    reacquire_score: float = 0.9
    uncertainty: UncertaintyModel = field(default_factory=UncertaintyModel)
    canopy_anchor: CanopyAnchor = field(default_factory=CanopyAnchor)


def _vent_fit_half_px(vent_diameter_px: float) -> int:
    """Half the side of the patch the vent's outline is fitted in, pixels: the vent's 0.7 of a diameter's
    reach either side of the centre twice over (the outline and the fabric round it), and a 6 px margin
    for the correlation peak's error."""
    return int(np.ceil(vent_diameter_px * 1.4)) + 6


@dataclass
class Sample:
    """One tracked sample of one vent (distorted pixels)."""

    u_px: float
    v_px: float
    sigma_px: float
    score: float
    psr: float
    status: Status
    fit_residual_px: float = float("nan")  # RMS edge residual of this frame's vent fit (NaN: none)
    fit_shift_px: float = float("nan")  # how far the fit moved the correlation peak
    frames_since_fit: int = 0  # frames matched without a vent fit since the last one


def paraboloid_peak(response: NDArray[np.float32], x: int, y: int) -> tuple[float, float, float]:
    """Sub-pixel offset of a 3x3 peak by a least-squares paraboloid; also its curvature (min |eigenvalue|).

    Least squares over all nine values, not central differences (as :func:`drogue.tracking.vent.symmetry.centre_of_symmetry`
    takes on its smooth, finely sampled share): a correlation surface on whole pixels carries the frame's noise."""
    if not (0 < x < response.shape[1] - 1 and 0 < y < response.shape[0] - 1):
        return 0.0, 0.0, 0.0
    (z00, z01, z02), (z10, z11, z12), (z20, z21, z22) = response[y - 1 : y + 2, x - 1 : x + 2].tolist()
    # f = a + b x + c y + d x^2 + e x y + f y^2 on the 3x3 grid (closed form; plain floats: nine numbers)
    left, centre_col, right = z00 + z10 + z20, z01 + z11 + z21, z02 + z12 + z22
    top, centre_row, bottom = z00 + z01 + z02, z10 + z11 + z12, z20 + z21 + z22
    b = (right - left) / 6
    c = (bottom - top) / 6
    d = (left + right) / 6 - centre_col / 3
    f = (top + bottom) / 6 - centre_row / 3
    e = (z00 + z22 - z02 - z20) / 4
    det = 4 * d * f - e * e
    if det <= 0 or d >= 0 or f >= 0:
        return 0.0, 0.0, 0.0
    dx = (e * c - 2 * f * b) / det
    dy = (e * b - 2 * d * c) / det
    # eigenvalues of the Hessian [[2d, e], [e, 2f]] (both negative at a maximum): the flatter one
    mean, spread = d + f, math.hypot(d - f, e)
    curvature = min(abs(mean + spread), abs(mean - spread))
    return min(1.0, max(-1.0, dx)), min(1.0, max(-1.0, dy)), curvature


@functools.lru_cache(maxsize=8)
def _hole_mask(size: int, vent_diameter_px: float) -> NDArray[np.float32]:
    """Weights of a ``size`` square template with the vent hole (and a pixel around it) left out."""
    c = (size - 1) / 2
    yy, xx = np.mgrid[0:size, 0:size]
    return (np.hypot(xx - c, yy - c) > vent_diameter_px / 2 + 1.0).astype(np.float32)


class _GreyPatch:
    """One grey conversion of a frame region, serving every crop a step needs inside it."""

    def __init__(self, image: NDArray[np.uint8], x0: int, y0: int, x1: int, y1: int):
        h, w = image.shape[:2]
        self.image = image
        self.x0, self.y0 = max(0, x0), max(0, y0)
        self.grey = grey_crop(image, self.x0, self.y0, min(w, x1), min(h, y1))

    def crop(self, x0: int, y0: int, x1: int, y1: int) -> NDArray[np.float32]:
        """Like :func:`grey_crop` (clipped to the frame), a view when inside the patch."""
        h, w = self.image.shape[:2]
        x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
        gx0, gy0 = x0 - self.x0, y0 - self.y0
        if gx0 >= 0 and gy0 >= 0 and x1 - self.x0 <= self.grey.shape[1] and y1 - self.y0 <= self.grey.shape[0]:
            return self.grey[gy0 : gy0 + max(0, y1 - y0), gx0 : gx0 + max(0, x1 - x0)]
        return grey_crop(self.image, x0, y0, x1, y1)


def peak_to_sidelobe(response: NDArray[np.float32], x: int, y: int, peak: float) -> float:
    """Peak-to-sidelobe ratio: (peak - mean) / std of the response outside the peak's 5x5 neighbourhood."""
    near = response[max(0, y - 2) : y + 3, max(0, x - 2) : x + 3]
    n = response.size - near.size
    if n <= 8:
        return 0.0
    # sums over the whole response and over the peak's neighbourhood (OpenCV accumulates in double)
    (all_mean,), (all_std,) = cv2.meanStdDev(response)
    (near_mean,), (near_std,) = cv2.meanStdDev(near)
    total = float(all_mean[0]) * response.size - float(near_mean[0]) * near.size
    squares = (float(all_std[0]) ** 2 + float(all_mean[0]) ** 2) * response.size - (float(near_std[0]) ** 2 + float(near_mean[0]) ** 2) * near.size
    mean = total / n
    std = math.sqrt(max(squares / n - mean * mean, 0.0))
    return float((peak - mean) / (std + 1e-6))


def grey_crop(image: NDArray[np.uint8], x0: int, y0: int, x1: int, y1: int) -> NDArray[np.float32]:
    """Grey float32 crop [y0:y1, x0:x1] of a BGR (or grey) frame, clipped to the frame."""
    crop = image[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)]
    if crop.ndim == 3:
        crop = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
    return crop.astype(np.float32)


@dataclass(frozen=True)
class _Match:
    """The keyframe's correlation peak on a frame (:meth:`VentTracker._match`)."""

    u_px: float
    v_px: float
    score: float
    psr: float
    crb_px: float  # the match's Cramer-Rao bound, pixels
    status: Status
    patch: _GreyPatch  # the grey frame about the search window
    predicted: tuple[float, float]


@dataclass(frozen=True)
class _Refined:
    """A match after the vent-edge fit (:meth:`VentTracker._refine`)."""

    u_px: float
    v_px: float
    fitted: bool = False
    fit_residual_px: float = float("nan")
    fit_shift_px: float = float("nan")
    symmetry_sigma_px: float | None = None  # set where the canopy's centre of symmetry overrules the fit


@dataclass
class VentTracker:
    """Tracks one vent through a film, frame by frame.

    Parameters
    ----------
    name : str
        Chute name.
    settings : TrackerSettings
    geometry : callable or None
        ``geometry(u, v)`` -> :class:`VentGeometry` predicted by the camera and vehicle
        for a vent seen at (u, v): its outline's shape and where the suspension lines
        converge. With it the vent-edge fit leaves out the side the lines cross and
        fits only centre and size (see :func:`drogue.tracking.vent.edge.fit_vent_edge`).
    noise : FilmNoise or None
        The film's noise, for the canopy's symmetry (None: no symmetry check or anchor).
    """

    name: str
    settings: TrackerSettings = field(default_factory=TrackerSettings)
    geometry: Callable[[float, float], VentGeometry] | None = None
    noise: FilmNoise | None = None
    keyframe: NDArray[np.float32] | None = None
    rekeys: int = 0
    _key_score: float = float("nan")  # the first correlation after the keyframe was cut: its "fresh" level
    _history: list[tuple[int, float, float]] = field(default_factory=list)  # (frame, u, v) of measurements
    _coasted: int = 0
    _lost: bool = False
    _grad_energy: tuple[float, float] = (1.0, 1.0)
    _typical_score: float = float("nan")  # running mean of accepted correlations
    _settling: int = 0  # frames left in which a re-acquired vent's fit may move its match further
    _fit_sigma: float = 0.0  # uncertainty of the last fitted sample, pixels
    _since_fit: int = 0  # samples matched without a fit since then
    _centre_offsets: list = field(default_factory=list)  # canopy's centre of symmetry minus the track, pixels, recent frames

    def start(
        self,
        image: NDArray[np.uint8],
        frame: int,
        u: float,
        v: float,
        previous: tuple[int, float, float] | None = None,
        sigma_px: float = float("nan"),
    ) -> Sample:
        """Begin at a known vent position: the keyframe is cut centred on it (sub-pixel).

        ``previous`` (frame, u, v), a known position on another frame, gives the first
        step a velocity to predict with (without it the first search is centred on the
        start: a vent moving 6 px a frame is then missed at a step of 3 frames).
        ``sigma_px`` is the start's uncertainty (the detector's or the start's fit's, not a
        match's), pixels; the next frames' unfitted matches build on it.
        """
        r = self.settings.template_radius_px + 4
        self._set_keyframe(_GreyPatch(image, int(u) - r, int(v) - r, int(u) + r + 2, int(v) + r + 2), u, v)
        self._history = [(frame, u, v)] if previous is None else [previous, (frame, u, v)]
        self._coasted, self._lost = 0, False
        self._fit_sigma, self._since_fit = (sigma_px if np.isfinite(sigma_px) else 0.0), 0
        self._centre_offsets = []
        return Sample(u, v, sigma_px, 1.0, float("inf"), Status.TRACKED)

    def start_lost(self, frame: int, u: float, v: float) -> Sample:
        """Begin lost, last seen at (u, v) on ``frame``: no keyframe, so only a re-acquisition
        (:meth:`reacquire`) takes the vent up (a re-track from a hand mark, where another chute
        was not measured)."""
        self.keyframe = None
        self._history = [(frame, u, v)]
        self._coasted, self._lost = self.settings.coast_frames + 1, True
        self._centre_offsets = []
        return Sample(u, v, float("nan"), float("nan"), float("nan"), Status.LOST)

    def reacquire(self, image: NDArray[np.uint8], frame: int, u: float, v: float, sigma_px: float) -> Sample:
        """Take a lost vent up again where a detector found it: a new keyframe there.

        The keyframe of a vent lost for long no longer matches it (the canopy turns, its
        scale and lighting change), so the search of :meth:`step` cannot find it again;
        :func:`drogue.tracking.vent.symmetry.find_canopies` can. ``sigma_px`` is the detector's
        uncertainty.
        """
        self.start(image, frame, u, v)
        self._settling = 3
        self._fit_sigma = sigma_px
        return Sample(u, v, sigma_px, float("nan"), float("nan"), Status.REACQUIRED)

    @property
    def frames_missed(self) -> int:
        """Frames since the vent was last measured (0 while it is tracked)."""
        return self._coasted

    def _set_keyframe(self, patch: _GreyPatch, u: float, v: float) -> None:
        r = self.settings.template_radius_px
        size = 2 * r + 1
        x0, y0 = int(np.floor(u)) - r - 2, int(np.floor(v)) - r - 2
        crop = patch.crop(x0, y0, x0 + size + 5, y0 + size + 5)
        self.keyframe = cv2.getRectSubPix(crop, (size, size), (u - x0, v - y0))
        self._key_score = float("nan")
        # gradient energy of the zero-mean template over its energy (Sobel / 8: the gradient per pixel)
        _, deviation = cv2.meanStdDev(self.keyframe)
        energy = float(deviation[0, 0]) ** 2 * self.keyframe.size or 1.0
        gx = cv2.norm(cv2.Sobel(self.keyframe, cv2.CV_32F, 1, 0, ksize=3), cv2.NORM_L2SQR) / 64
        gy = cv2.norm(cv2.Sobel(self.keyframe, cv2.CV_32F, 0, 1, ksize=3), cv2.NORM_L2SQR) / 64
        self._grad_energy = (gx / energy, gy / energy)

    def predict(self, frame: int) -> tuple[float, float]:
        """Predicted vent position at ``frame`` (constant velocity over the last measurements).

        While lost, the last measured position (the search is then wide).
        """
        (f1, u1, v1) = self._history[-1]
        if len(self._history) >= 2 and not self._lost:
            f0, u0, v0 = self._history[-2]
            if f1 != f0:  # forwards or backwards in time
                k = (frame - f1) / (f1 - f0)
                return u1 + k * (u1 - u0), v1 + k * (v1 - v0)
        return u1, v1

    @property
    def lost(self) -> bool:
        return self._lost

    def carry(self, du: float, dv: float) -> None:
        """Move a lost vent's search with the image motion (du, dv) of a vent still tracked, pixels.

        The camera swings with the capsule, which moves both drogues alike in the image: a
        vent that left the view comes back displaced by that swing, not where it left.
        """
        if self._lost:
            f, u, v = self._history[-1]
            self._history[-1] = (f, u + du, v + dv)

    @property
    def holding(self) -> bool:
        """Measured on the last frame (neither coasting nor lost): its position can guard identities."""
        return self._coasted == 0 and not self._lost

    def step(
        self, image: NDArray[np.uint8], frame: int, avoid: list[tuple[float, float]] = (), may_be_hidden: bool = False, covers_other: bool = False
    ) -> Sample:
        """Track the vent into ``frame``.

        ``avoid`` are the other vents' positions (identity guard). ``may_be_hidden``
        says another, nearer canopy covers where this vent should be: then only a
        visible vent hole makes a measurement. Otherwise, when the hole's edge cannot
        be fitted (heavy grain, motion blur), a confident correlation peak still does.
        """
        if self.keyframe is None:  # started lost (start_lost): only a re-acquisition takes it up
            return self._miss(*self.predict(frame))
        match = self._match(image, frame, avoid, covers_other)
        if match is None:
            return self._miss(*self.predict(frame))
        refined = self._refine(image, match, avoid, may_be_hidden, covers_other)
        if refined is None:
            return self._miss(match.predicted[0], match.predicted[1])
        return self._accept(image, frame, match, refined, avoid, may_be_hidden, covers_other)

    def _match(self, image: NDArray[np.uint8], frame: int, avoid: list[tuple[float, float]], covers_other: bool) -> _Match | None:
        """The keyframe's correlation peak in the predicted window, sub-pixel, with its Cramer-Rao bound;
        None where there is no confident peak (out of the frame, weak, flat, on the window's edge, too far)."""
        s = self.settings
        pu, pv = self.predict(frame)
        radius = s.reacquire_radius_px if self._lost else s.search_radius_px + min(10, 2 * self._coasted)
        r = s.template_radius_px
        h, w = image.shape[:2]
        if not (r <= pu <= w - 1 - r and r <= pv <= h - 1 - r) and not self._lost:
            return None  # predicted out of the frame (or too close to its edge to match)
        x0, y0 = int(round(pu)) - r - radius, int(round(pv)) - r - radius
        x1, y1 = int(round(pu)) + r + radius + 1, int(round(pv)) + r + radius + 1
        cx0, cy0, cx1, cy1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
        if cx1 - cx0 <= 2 * r + 3 or cy1 - cy0 <= 2 * r + 3:
            return None
        # one grey conversion for the search window, the vent fit and the new keyframe
        margin = max(0, _vent_fit_half_px(s.vent_diameter_px) - r) + 3
        patch = _GreyPatch(image, x0 - margin, y0 - margin, x1 + margin, y1 + margin)
        window = patch.crop(cx0, cy0, cx1, cy1)
        if covers_other and s.vent_diameter_px > 0:
            # another canopy passes behind this one: seen through the vent hole, it changes the
            # hole's brightness, so the hole is left out of the match (the fabric around it is ours)
            response = cv2.matchTemplate(window, self.keyframe, cv2.TM_CCOEFF_NORMED, mask=_hole_mask(self.keyframe.shape[0], s.vent_diameter_px))
            np.nan_to_num(response, copy=False, nan=-1.0, posinf=-1.0, neginf=-1.0)
        else:
            response = cv2.matchTemplate(window, self.keyframe, cv2.TM_CCOEFF_NORMED)
        # identity guard: the other vents' neighbourhoods are not candidates
        for au, av in avoid:
            ax, ay = au - cx0 - r, av - cy0 - r
            reach = s.exclusion_radius_px
            if -reach < ax < response.shape[1] + reach and -reach < ay < response.shape[0] + reach:
                cv2.circle(response, (int(round(ax)), int(round(ay))), int(s.exclusion_radius_px), -1.0, -1)
        _, score, _, (px, py) = cv2.minMaxLoc(response)
        dx, dy, curvature = paraboloid_peak(response, px, py)
        u = cx0 + px + dx + r
        v = cy0 + py + dy + r
        psr = peak_to_sidelobe(response, px, py, score)
        on_edge = not (0 < px < response.shape[1] - 1 and 0 < py < response.shape[0] - 1)
        jump = math.hypot(u - pu, v - pv)
        gate = s.gate_px + 2 * self._coasted if len(self._history) >= 2 else float(radius)  # no velocity yet: the window
        if score < s.min_score or psr < s.min_psr or curvature == 0.0 or on_edge or (not self._lost and jump > gate):
            return None
        if self._lost and np.isfinite(self._typical_score) and score < s.reacquire_score * self._typical_score:
            return None
        # uncertainty: residual noise of the match over the template's gradient energy
        # (Cramer-Rao: var = (1 - rho^2) / (N rho^2 G), G the unit-norm template's gradient energy)
        n = self.keyframe.size
        residual_fraction = max(1e-4, 1.0 - score * score)
        sigma_u = math.sqrt(residual_fraction / (n * score * score * max(self._grad_energy[0], 1e-9)))
        sigma_v = math.sqrt(residual_fraction / (n * score * score * max(self._grad_energy[1], 1e-9)))
        status = Status.REACQUIRED if (self._lost or self._coasted > s.coast_frames) else Status.TRACKED
        return _Match(u, v, float(score), psr, math.hypot(sigma_u, sigma_v) / math.sqrt(2), status, patch, (pu, pv))

    def _refine(
        self, image: NDArray[np.uint8], match: _Match, avoid: list[tuple[float, float]], may_be_hidden: bool, covers_other: bool
    ) -> _Refined | None:
        """The match refined by the vent-edge fit where it lands close (and checked against the canopy's centre
        of symmetry); None where the fit does not land and the vent may be hidden (the match may be the other
        canopy's fabric)."""
        s = self.settings
        u, v = match.u_px, match.v_px
        if s.vent_diameter_px <= 0:
            return _Refined(u, v)
        half = _vent_fit_half_px(s.vent_diameter_px)
        gx0, gy0 = int(round(u)) - half, int(round(v)) - half
        local = match.patch.crop(gx0, gy0, gx0 + 2 * half + 1, gy0 + 2 * half + 1)
        if local.shape == (2 * half + 1, 2 * half + 1):
            extra, offset = {}, (0.0, 0.0)
            if self.geometry is not None:
                g = self.geometry(u, v)
                extra = {"shape": g.shape, "exclude_toward": (g.confluence_px[0] - gx0, g.confluence_px[1] - gy0)}
                offset = g.outline_offset_px
            fit = fit_vent_edge(local, u - gx0, v - gy0, s.vent_diameter_px, iterations=1, **extra)
            # just after a re-acquisition the keyframe may be cut a few pixels off the vent (the
            # detector's scatter): for a few frames the fit may move the match further (longer,
            # and in heavy grain the fit walks the track off the vent: 10 frames put it 10 px off
            # on one harsh render, none left it 3-6 px off on another)
            reach = s.refine_max_shift_px if self._settling == 0 else max(s.refine_max_shift_px, 4.0)
            shift = math.hypot(fit.u_px + gx0 - u, fit.v_px + gy0 - v) if fit is not None else float("inf")
            if shift < reach:
                u, v = fit.u_px + gx0 - offset[0], fit.v_px + gy0 - offset[1]
                symmetry_sigma = None
                if not (covers_other or may_be_hidden or self._crowded(u, v, avoid)):
                    u, v, symmetry_sigma = self._with_symmetry(image, u, v, s.uncertainty.fitted_px(fit.residual_px, shift))
                return _Refined(u, v, True, fit.residual_px, shift, symmetry_sigma)
        if may_be_hidden:
            # no vent hole where the pattern matched, and the vent may be behind the other
            # canopy: the match may well be that canopy's fabric
            return None
        return _Refined(u, v)

    def _accept(
        self,
        image: NDArray[np.uint8],
        frame: int,
        match: _Match,
        refined: _Refined,
        avoid: list[tuple[float, float]],
        may_be_hidden: bool,
        covers_other: bool,
    ) -> Sample:
        """The sample: an unfitted match anchored on the canopy's centre where it has crept off, its sigma,
        and the tracker's state moved on (history, keyframe renewed)."""
        s, crb, score = self.settings, match.crb_px, match.score
        u, v = refined.u_px, refined.v_px
        anchor = (
            self._anchor_on_canopy(image, u, v)
            if not refined.fitted
            and self._since_fit + 1 >= s.canopy_anchor.after_frames
            and not (covers_other or may_be_hidden or self._crowded(u, v, avoid))
            else None
        )
        moved = anchor is not None and math.hypot(anchor[0], anchor[1]) > s.canopy_anchor.shift_px
        if moved:
            u, v = u + anchor[0], v + anchor[1]
            self._centre_offsets = [(a - anchor[0], b - anchor[1]) for a, b in self._centre_offsets]
            # the pull corrects where the track was, not how it moves: the earlier positions move
            # with it, or the next prediction would carry the pull on as a velocity
            self._history = [(f, a + anchor[0], b + anchor[1]) for f, a, b in self._history]
        model = s.uncertainty
        if refined.fitted:
            sigma = (
                model.fitted_px(refined.fit_residual_px, refined.fit_shift_px, crb)
                if refined.symmetry_sigma_px is None
                else math.hypot(crb, refined.symmetry_sigma_px)
            )
            self._fit_sigma, self._since_fit = sigma, 0
            self._centre_offsets = []
        elif s.vent_diameter_px > 0:
            self._since_fit += 1
            sigma = model.unfitted_px(self._fit_sigma, self._since_fit, crb)
            if anchor is not None:
                # the centre bounds the creep: the track is off the vent by its median offset (none once
                # moved), known to one frame's scatter of it
                remaining = 0.0 if moved else math.hypot(anchor[0], anchor[1])
                sigma = min(sigma, math.sqrt(crb**2 + remaining**2 / 2 + anchor[2] ** 2))
        else:
            sigma = crb  # correlation only: nothing else is measured
        self._history = (self._history + [(frame, u, v)])[-3:]
        self._coasted, self._lost = 0, False
        self._settling = max(0, self._settling - 1)
        self._typical_score = score if not np.isfinite(self._typical_score) else 0.9 * self._typical_score + 0.1 * score
        if refined.fitted or moved:
            self._set_keyframe(match.patch, u, v)
        else:
            # renew the keyframe when the match has faded well below its fresh level (in heavy
            # grain even a fresh keyframe correlates far below 1, so the level is relative)
            if not np.isfinite(self._key_score):
                self._key_score = score
            if score < s.rekey_score * self._key_score and score > s.min_score + 0.1 and match.psr >= s.min_psr:
                self._set_keyframe(match.patch, u, v)
                self.rekeys += 1
        return Sample(
            u,
            v,
            sigma,
            score,
            match.psr,
            match.status,
            fit_residual_px=refined.fit_residual_px,
            fit_shift_px=refined.fit_shift_px,
            frames_since_fit=self._since_fit,
        )

    def _crowded(self, u: float, v: float, others: list[tuple[float, float]]) -> bool:
        """Whether another vent is within a canopy diameter: its canopy then lies on this one's grid."""
        if self.geometry is None or not others:
            return False
        diameter = self.geometry(u, v).canopy_axes_px[0]
        return any(math.hypot(u - a, v - b) < diameter for a, b in others)

    def _canopy_centre(self, image: NDArray[np.uint8], u: float, v: float, reach_px: float, step_px: float | None = None):
        """The canopy's centre of symmetry within ``reach_px`` of (u, v) (:func:`~drogue.tracking.vent.symmetry.canopy_centre_near`)."""
        return canopy_centre_near(image, self.noise, self.geometry, u, v, reach_px, step_px)

    def _with_symmetry(self, image: NDArray[np.uint8], u: float, v: float, sigma_px: float) -> tuple[float, float, float | None]:
        """A fitted vent checked against its canopy's centre of symmetry: (u, v, sigma or None when the fit stands).

        A faint hole's fit can hold on to another edge (a gore's, a line's) and walk the track off
        the vent, where the whole canopy's symmetry still points at it. A fit sharper than the
        centre (:data:`SYMMETRY_SIGMA_PX`) stands: the centre can be pulled a pixel or more by
        the other canopy overlapping this one's grid. A less certain one gives way to the centre
        where the centre contradicts it (further than :data:`SYMMETRY_AGREE_PX` or three of its
        sigmas), and is averaged with it by their weights where not. Only with the canopy's grid,
        and not where another canopy lies on it (:meth:`_crowded`, or covering or covered).
        """
        if self.geometry is None or self.noise is None or sigma_px <= SYMMETRY_SIGMA_PX:
            return u, v, None
        centre = self._canopy_centre(image, u, v, SYMMETRY_CHECK_PX, step_px=1.0)
        if centre is None or not math.isfinite(centre.sigma_px):
            return u, v, None  # no canopy to be seen round it (crossing, edge of the frame): nothing to say
        # where the vent is: decided by the centre's own sigma, floored (the rules the dev looks were tracked with);
        # how sure: its calibrated sigma (UncertaintyModel.centre_px), which changes no position
        deciding = max(centre.sigma_px, SYMMETRY_SIGMA_PX)
        reported = self.settings.uncertainty.centre_px(centre.sigma_px)
        if sigma_px <= deciding:
            return u, v, None
        if math.hypot(centre.u_px - u, centre.v_px - v) > max(SYMMETRY_AGREE_PX, 3 * sigma_px):
            return centre.u_px, centre.v_px, reported
        w_fit, w_centre = 1 / sigma_px**2, 1 / deciding**2
        return (
            (w_fit * u + w_centre * centre.u_px) / (w_fit + w_centre),
            (w_fit * v + w_centre * centre.v_px) / (w_fit + w_centre),
            1 / math.sqrt(w_fit + 1 / reported**2),
        )

    def _anchor_on_canopy(self, image: NDArray[np.uint8], u: float, v: float) -> tuple[float, float, float] | None:
        """Where the canopy's centre of symmetry puts the vent relative to the track: median offset (du, dv)
        over the last frames and its uncertainty per axis, pixels; None until enough frames have one.

        Only for a tracker with geometry (the canopy's apparent size).
        """
        anchor = self.settings.canopy_anchor
        if self.geometry is None or self.settings.vent_diameter_px <= 0:
            return None
        if self.noise is None:
            self.noise = FilmNoise(image)
        centre = self._canopy_centre(image, u, v, anchor.reach_px)
        if centre is not None and math.hypot(centre.u_px - u, centre.v_px - v) < anchor.reach_px:
            self._centre_offsets = (self._centre_offsets + [(centre.u_px - u, centre.v_px - v)])[-anchor.frames :]
        if len(self._centre_offsets) < anchor.min_frames:
            return None
        offsets = np.array(self._centre_offsets)
        median = np.median(offsets, axis=0)
        # robust per-axis scatter of one frame's centre; not divided by the frames' number: a canopy
        # puts its centre off the vent much the same way on consecutive frames
        spread = np.median(np.abs(offsets - median), axis=0) / MAD_PER_SIGMA
        return float(median[0]), float(median[1]), float(np.sqrt(np.mean(spread**2)))

    def _miss(self, pu: float, pv: float) -> Sample:
        self._coasted += 1
        if self._coasted > self.settings.coast_frames:
            self._lost = True
        return Sample(pu, pv, float("nan"), float("nan"), float("nan"), Status.LOST if self._lost else Status.COASTED)
