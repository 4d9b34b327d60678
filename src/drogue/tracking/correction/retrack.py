"""The edge of a correction by hand: an earlier run file's track read back, the film's frames next to new marks
decoded (from a seek), the corrected run file written (:mod:`drogue.tracking.correction.correct` does the re-track).

What is not re-tracked is copied: the stored frames (``/camera/image``, as they were), the calibration message,
the attachments and the frame-rate record; the tracks, the angles, the annotations of the stored frames and the
forward-backward drift are written again from the corrected track, and the ``tracking`` metadata lists every
mark and what each did (``marks``, ``corrections``), as the provenance lists the marks.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from drogue.camera import Camera, pixels_to_undistorted_pixels, undistort_frame
from drogue.errors import DrogueError
from drogue.runfile import RunWriter, read_run, sha256_file
from drogue.runfile.reader import vent_track
from drogue.sync import Sync, SyncCheck
from drogue.timebase import log_time_ns_to_bet
from drogue.tracking.attach_angles import TrackedAngles
from drogue.tracking.canopy.state import CanopyMeasurer, CanopyRow
from drogue.tracking.correction.correct import Correction, correct_track
from drogue.tracking.correction.marks import Mark, marks_from_records, read_marks
from drogue.tracking.frames.telecine import Pulldown
from drogue.tracking.frames.video import DecodeReport, probe, read_film_frames
from drogue.tracking.options import TrackOptions
from drogue.tracking.pipeline import track_film
from drogue.tracking.results import FilmTrack, VentRow
from drogue.tracking.status import MEASURED
from drogue.tracking.writer import ResultStream, StoredWeave, annotation, to_film_pixels
from drogue.vehicle import Vehicle

#: The tracking options a track's pixels depend on: an earlier run made with others is tracked again whole.
TRACKING_KEYS = ("undistort", "deinterlace", "scale_calibration", "settings", "backward_stride", "forward_backward")


@dataclass(frozen=True)
class CorrectedRun:
    """A run file corrected by hand: its track and angles as written, the correction (every mark's report, the frames
    re-tracked) and one line saying what was done (:func:`track_with_marks`'s; "" from :func:`retrack_run`)."""

    track: FilmTrack
    angles: TrackedAngles
    correction: Correction
    note: str = ""


def belongs(film: Path, run) -> str:
    """ "" if the run was tracked from this film, else why not (one sentence)."""

    recorded = run.input_sha256()
    if not recorded:  # a run with no record of its inputs: the frame count is checked instead
        frames = json.loads(run.metadata.get("decode", {}).get("frames", "0") or "0")
        count = probe(film).frame_count
        return (
            ""
            if not frames or not count or frames == count
            else (f"{film} has {count} frames, the film {run.path} was tracked from had {frames}: not the same film")
        )
    digest = sha256_file(film)
    if digest in recorded.values():
        return ""
    films = [name for name in recorded if name.lower().endswith((".mov", ".mp4", ".avi", ".mkv"))]
    return (
        f"{film} is not the film {run.path} was tracked from ({', '.join(films) or 'its inputs'}: other SHA-256); "
        "give that film, or track this one first"
    )


def applied_marks(run) -> list[Mark]:
    """The marks an earlier run file was corrected with (none for a run the tracker made alone)."""
    return marks_from_records(run.metadata_json("tracking", "marks", []) or [])


def reusable(run, film: Path, marks: list[Mark], options: TrackOptions, sync: Sync, fps: float) -> str:
    """ "" if an earlier run file can be corrected in place (only the segments next to new marks re-tracked), else why
    not (the film is then tracked again whole, and corrected)."""
    if run.status != "complete":
        return f"{run.path} is {run.status}"
    if "tracking" not in run.metadata:
        return f"{run.path} is not a tracked run"
    reason = belongs(film, run)
    if reason:
        return reason
    earlier = run.metadata_json("tracking", "options", {}) or {}
    now = json.loads(json.dumps(asdict(options), default=str))
    changed = [k for k in TRACKING_KEYS if json.loads(json.dumps(earlier.get(k), default=str)) != now.get(k)]
    if changed:
        return f"{run.path} was tracked with other {', '.join(changed)}"
    rate = run.metadata_json("frame_rate", "fps", None)
    if rate is None or not math.isclose(float(rate), fps, rel_tol=1e-9):
        return f"{run.path} was tracked at {rate} frames/s, not {fps}"
    offset = run.metadata_json("sync", "bet_minus_film_s", None)
    start = earlier.get("film_start_s")
    if offset is None or not math.isclose(float(offset), sync.bet_minus_film_s, abs_tol=1e-9) or start != options.film_start_s:
        return f"{run.path} was tracked with another film-to-BET sync"
    # a mark moved (the same chute on the same frame, placed elsewhere) is re-tracked next to it as a new one; only a
    # mark taken back altogether leaves frames whose track came from it with nothing to come from
    given = {(m.frame, m.chute) for m in marks}
    removed = [m for m in applied_marks(run) if (m.frame, m.chute) not in given]
    if removed:
        m = removed[0]
        return f"{run.path} was corrected with a mark no longer given ({m.chute} on frame {m.frame})"
    return ""


def earlier_track(run, names: tuple[str, ...], camera: Camera, options: TrackOptions, fps: float) -> FilmTrack:
    """An earlier run file's track, in the tracker's pixels (undistorted where frames were), with its decoding record."""

    tables = [vent_track(run, n) for n in names]
    ideal = options.undistort == "frames"

    def column(name: str) -> np.ndarray:
        return np.array([t[name].to_numpy(dtype=float, na_value=np.nan) for t in tables])

    decode = run.metadata.get("decode", {})
    report = DecodeReport(
        frames_read=int(json.loads(decode.get("container_frame_count", "0") or "0")),
        decode_error=json.loads(decode.get("error", '""') or '""'),
        timestamp_faults=[tuple(x) for x in json.loads(decode.get("timestamp_faults", "[]") or "[]")],
        duplicated=json.loads(decode.get("duplicated_frames", "[]") or "[]"),
    )
    rate = run.metadata.get("frame_rate", {})
    pulldown = None
    if "video_frames" in rate:
        pulldown = Pulldown(
            int(json.loads(rate["video_frames"])),
            tuple(json.loads(rate.get("repeated_frames", "[]"))),
            tuple(json.loads(rate.get("combed_frames", "[]"))),
            bool(json.loads(rate.get("deinterlaced", "false"))),
            film=str(run.path),
        )
    frame = tables[0]["frame"].to_numpy(dtype=np.int64)
    return FilmTrack(
        chute_names=names,
        frame=frame,
        film_time_s=options.film_start_s + frame / fps,
        u_px=column("u_ideal_px" if ideal else "u_px"),
        v_px=column("v_ideal_px" if ideal else "v_px"),
        sigma_px=column("sigma_px"),
        score=column("score"),
        psr=column("psr"),
        status=column("status").astype(np.int64),
        fb_error_px=column("fb_error_px"),
        rekeys=list(run.metadata_json("tracking", "chutes", {}).get(n, {}).get("keyframe_renewals", 0) for n in names),
        decode=report,
        pulldown=pulldown,
    )


def tracker_marks(marks: list[Mark], camera: Camera, options: TrackOptions) -> list[Mark]:
    """Marks (film pixels) in the tracker's pixels: undistorted where frames are."""
    if options.undistort != "frames" or not marks:
        return list(marks)
    ideal = pixels_to_undistorted_pixels(camera, np.array([[m.u_px, m.v_px] for m in marks]))
    return [replace(m, u_px=float(u), v_px=float(v)) for m, (u, v) in zip(marks, ideal)]


def retrack_run(
    film: str | os.PathLike,
    earlier_path: str | os.PathLike,
    out_path: str | os.PathLike,
    marks: list[Mark],
    camera: Camera,
    vehicle: Vehicle,
    sync: Sync,
    options: TrackOptions,
    fps: float,
    provenance_record: dict,
    progress: Callable[[int], None] | None = None,
    marks_source: str = "",
    earlier_run=None,
) -> CorrectedRun:
    """Correct an earlier run file from hand marks (those it was not corrected with yet) into ``out_path``, atomically
    (it may be the earlier file itself: that is replaced only by a whole new one). ``earlier_run``: that file as read
    already, if it was.

    Raises
    ------
    DrogueError
        A frame next to a mark cannot be decoded (nothing is written then).
    """

    film = Path(film)
    run = earlier_run if earlier_run is not None else read_run(earlier_path)
    names = tuple(c.name for c in vehicle.chutes)
    track = earlier_track(run, names, camera, options, fps)
    past = [m for m in marks if m.frame >= track.frame.size]
    if past:
        raise DrogueError(f"{marks_source or 'marks'}: frame {past[0].frame} is past the film's last ({track.frame.size - 1})")
    earlier_marks = applied_marks(run)
    new = [m for m in marks if m not in earlier_marks]
    skip = track.pulldown.repeated_frames if track.pulldown else ()

    def source(first: int, last: int) -> list[np.ndarray]:
        frames = read_film_frames(film, first, last, skip=skip, deinterlace=options.deinterlace)
        return [undistort_frame(camera, f.image) if options.undistort == "frames" else f.image for f in frames]

    correction = correct_track(
        track, tracker_marks(marks, camera, options), tracker_marks(new, camera, options), source, camera, vehicle, options, fps, progress
    )
    corrected = correction.track
    given = {(m.frame, m.chute): m for m in marks}  # the reports in film pixels, as the marks were given
    reports = []
    for r in correction.reports:
        u, v = to_film_pixels(camera, options, r.tracker_u_px, r.tracker_v_px) if math.isfinite(r.tracker_u_px) else (math.nan, math.nan)
        reports.append(replace(r, mark=given[(r.mark.frame, r.mark.chute)], tracker_u_px=float(u), tracker_v_px=float(v)))
    correction.reports = reports
    record = dict(provenance_record) | {"marks": json.dumps([m.as_dict() for m in marks])}
    extra = {
        "marks": [m.as_dict() for m in marks],
        "corrections": [r.as_dict() for r in correction.reports],
        "corrected_by_hand": True,
        "retracked_frames": int(correction.retracked.sum()),
    }
    canopies = None
    if options.canopy:
        film_frames = lambda first, last: [f.image for f in read_film_frames(film, first, last, skip=skip, deinterlace=options.deinterlace)]  # noqa: E731
        canopies = _canopies_after(run, corrected, camera, vehicle, options, film_frames)
    with RunWriter(Path(out_path), record, run.test_date) as writer:
        film_track, angles = _write(writer, run, corrected, camera, vehicle, sync, options, fps, extra, canopies)
    return CorrectedRun(film_track, angles, correction)


def _stored_weave(run, frames: int) -> StoredWeave | None:
    """The earlier run's weave, every frame's (``/track/weave``), so that the corrected run's angles take it out as
    the earlier run's did; None where it registered none."""
    if "/track/weave" not in run.topics:
        return None
    table = run.frame("/track/weave")
    weave = np.zeros((frames, 2))
    rows = table.frame.to_numpy(dtype=np.int64)
    inside = rows < frames
    weave[rows[inside]] = table[["weave_dx_px", "weave_dy_px"]].to_numpy(dtype=float)[inside]
    return StoredWeave(weave)


def _write(
    writer,
    run,
    track: FilmTrack,
    camera: Camera,
    vehicle: Vehicle,
    sync: Sync,
    options: TrackOptions,
    fps: float,
    extra: dict,
    canopies: list[list[CanopyRow]] | None = None,
):
    """The corrected run file: what is not re-tracked copied from the earlier one, the rest written from ``track``
    (and ``canopies``, each frame's canopy rows, where the canopies are measured)."""

    names = track.chute_names
    copied = [t for t in ("/camera/calibration", "/camera/image") if t in run.topics]
    with open(run.path, "rb") as f:
        summary = make_reader(f).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    for topic in copied:
        schema = summary.schemas[channels[topic].schema_id]
        writer.add_topic(topic, schema.name, json.loads(schema.data), metadata=channels[topic].metadata)
    results = ResultStream(writer, names, camera, vehicle, sync, options, fps, _stored_weave(run, track.frame.size))
    weave = run.metadata_json("tracking", "weave")
    extra = extra | ({"weave": weave} if weave else {})  # as the earlier run registered it
    writer.add_metadata("frame_rate", dict(run.metadata.get("frame_rate", {})))  # as it was (its values are JSON text)
    for name, data in run.attachments.items():
        writer.attach(name, data, "application/yaml" if name.endswith(".yaml") else "application/octet-stream")
    image_times: list[int] = []
    with open(run.path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=copied, log_time_order=True):
            writer.write_raw(channel.topic, message.log_time, message.data, message.publish_time)
            if channel.topic == "/camera/image":
                image_times.append(message.log_time)
    columns = np.stack([track.u_px, track.v_px, track.sigma_px, track.score, track.psr, track.status.astype(float)], axis=-1)  # (C, F, 6)
    rows = [[VentRow(*map(float, columns[c, f, :5]), int(columns[c, f, 5])) for c in range(len(names))] for f in range(track.frame.size)]
    results.block(rows, track.decode, canopies, flush=True)
    angles = results.angles()
    if image_times:
        _annotations(writer, track, angles, camera, options, image_times)
    film_track = replace(track)
    if options.undistort == "frames":
        film_track.u_px, film_track.v_px = to_film_pixels(camera, options, track.u_px, track.v_px)
    results.finish(film_track, angles, extra)
    return film_track, angles


def _canopies_after(run, track: FilmTrack, camera: Camera, vehicle: Vehicle, options: TrackOptions, film_frames) -> list[list[CanopyRow]]:
    """Each frame's canopy rows after a correction: the earlier run's where the correction left every vent where it
    was (the same status, within 1 px), measured again on the others' film frames (``film_frames(first, last)``,
    a stretch of them at a time), the rim next to the vent as corrected."""

    u, v = to_film_pixels(camera, options, track.u_px, track.v_px)
    frames, names = track.frame.size, track.chute_names
    same = np.ones(frames, bool)
    earlier_rows: list[list[CanopyRow]] = [[] for _ in range(frames)]
    for c, name in enumerate(names):
        earlier = vent_track(run, name)
        was, now = earlier.status.to_numpy(dtype=int), track.status[c]
        moved = np.hypot(earlier.u_px.to_numpy(dtype=float) - u[c], earlier.v_px.to_numpy(dtype=float) - v[c])
        same &= (was == now) & ((moved <= 1.0) | ~np.isin(now, MEASURED))
        table = run.frame(f"/canopy/{name}") if f"/canopy/{name}" in run.topics else None
        if table is None or len(table) != frames:
            same[:] = False
            continue
        for f, record in enumerate(table.itertuples(index=False)):
            earlier_rows[f].append(CanopyRow(*(_value(getattr(record, k), k) for k in CanopyRow._fields)))
    out = [rows if same[f] else [] for f, rows in enumerate(earlier_rows)]
    changed = np.nonzero(~same)[0]
    for stretch in np.split(changed, np.nonzero(np.diff(changed) > 1)[0] + 1) if changed.size else []:
        measurer = CanopyMeasurer(camera, vehicle)
        for f, image in zip(range(int(stretch[0]), int(stretch[-1]) + 1), film_frames(int(stretch[0]), int(stretch[-1]))):
            vents = [(float(u[c, f]), float(v[c, f])) if int(track.status[c, f]) in MEASURED else None for c in range(len(names))]
            out[f] = measurer.measure(f, image, vents, [float(track.sigma_px[c, f]) for c in range(len(names))])
    return out


def _value(x, key: str):
    """A stored canopy field as :class:`CanopyRow` holds it (a null read back as NaN)."""
    if key == "axis_resolved":
        return bool(x)
    if key == "status":
        return int(x)
    return float("nan") if x is None else float(x)


def _annotations(writer, track: FilmTrack, angles: TrackedAngles, camera: Camera, options: TrackOptions, image_times: list[int]) -> None:
    """The stored frames' annotations drawn again from the corrected track (at the earlier images' times)."""

    writer.add_topic("/camera/annotations", "foxglove.ImageAnnotations")
    image_bet = log_time_ns_to_bet(np.asarray(image_times, dtype=np.int64), writer.test_date)
    after = np.clip(np.searchsorted(angles.bet_s, image_bet), 1, angles.bet_s.size - 1)  # each image's frame: the nearest BET
    nearest = np.where(np.abs(angles.bet_s[after - 1] - image_bet) <= np.abs(angles.bet_s[after] - image_bet), after - 1, after)
    u, v = to_film_pixels(camera, options, track.u_px, track.v_px)
    for f in (int(i) for i in nearest):
        shown = [(n, float(u[c, f]), float(v[c, f]), int(track.status[c, f])) for c, n in enumerate(track.chute_names)]
        writer.write("/camera/annotations", float(angles.bet_s[f]), annotation(shown, float(angles.bet_s[f]), options.image_scale))


def track_with_marks(
    film: str | os.PathLike,
    out_path: str | os.PathLike,
    marks_path: str | os.PathLike,
    camera: Camera,
    vehicle: Vehicle,
    sync: Sync,
    options: TrackOptions,
    fps: float,
    provenance_record: dict,
    progress: Callable[[int, int], None] | None = None,
) -> CorrectedRun:
    """``track --marks``: the film's track corrected from hand marks into ``out_path``, with one line saying what was done.

    Where ``out_path`` already holds a whole run of this film made the same way (its marks, if any, all still
    given), only the segments next to the new marks are re-tracked and the rest is copied. Otherwise the film is
    tracked whole first (into a hidden file beside it, deleted once the corrected one is written) and then corrected.
    The marks file is checked before any output is touched.
    """

    film, out_path = Path(film), Path(out_path)
    names = tuple(c.name for c in vehicle.chutes)
    marks = read_marks(marks_path, names, frame_count=probe(film).frame_count or None, size=camera.size)
    if not marks:
        raise DrogueError(f"{marks_path}: holds no marks")
    reason, earlier = "no earlier run file", None
    if out_path.is_file():
        try:
            earlier = read_run(out_path)
            reason = reusable(earlier, film, marks, options, sync, fps)
        except DrogueError as exc:
            reason = str(exc)
    done = [0]

    def retracked(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(done[0], 0)

    source, unmarked = out_path, out_path.with_name(f".{out_path.stem}.unmarked{out_path.suffix}")
    if reason:  # tracked whole first, into a hidden file beside the target
        track_film(film, unmarked, camera, vehicle, sync, options, provenance_record, progress)
        source, earlier = unmarked, None
    try:
        corrected = retrack_run(
            film, source, out_path, marks, camera, vehicle, sync, options, fps, provenance_record, retracked, str(marks_path), earlier
        )
    finally:
        if reason:
            unmarked.unlink(missing_ok=True)
    count = int(corrected.correction.retracked.sum())
    if reason:
        given = f"{len(marks)} mark{'s' * (len(marks) != 1)}"
        return replace(corrected, note=f"tracked whole ({reason}), then corrected from {given}: {count} frames re-tracked")
    new = len(corrected.correction.reports)
    frames = corrected.track.frame.size
    return replace(
        corrected, note=f"{new} new mark{'s' * (new != 1)}: re-tracked {count} frames, the other {frames - count} copied from the earlier run"
    )


def run_setup(run) -> tuple[TrackOptions, Sync, float]:
    """How an earlier run file was tracked, from its records: the options, the film-to-BET sync and the frame rate, so
    that it can be corrected (the verify page's re-track) without the command line that made it.

    Raises
    ------
    DrogueError
        The run was tracked with tracker settings other than the defaults (give them again on ``track --marks``).
    """

    stored = run.metadata_json("tracking", "options", None)
    if not isinstance(stored, dict):
        raise DrogueError(f"{run.path}: not a tracked run (no tracking options recorded)")
    defaults = TrackOptions()
    if json.dumps(stored.get("settings"), sort_keys=True, default=str) != json.dumps(asdict(defaults.settings), sort_keys=True, default=str):
        raise DrogueError(f"{run.path}: tracked with other tracker settings than the defaults: correct it with `track --marks` and those settings")
    simple = {
        k: stored[k] for k in ("undistort", "image_every", "image_scale", "film_start_s", "fps", "forward_backward", "backward_stride") if k in stored
    }
    simple |= {k: bool(stored[k]) for k in ("scale_calibration", "deinterlace") if k in stored}
    init = stored.get("init")
    options = replace(defaults, **simple, init=[tuple(p) for p in init] if init else None)
    fps = run.metadata_json("frame_rate", "fps", None)
    offset = run.metadata_json("sync", "bet_minus_film_s", None)
    if fps is None or offset is None:
        raise DrogueError(f"{run.path}: has no frame-rate or sync record to re-track with")
    checks = [SyncCheck(**c) for c in run.metadata_json("sync", "checks", []) or []]
    return options, Sync(float(offset), run.metadata.get("sync", {}).get("used", ""), checks), float(fps)
