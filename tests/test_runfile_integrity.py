"""Damaged and cut-off run files: every reader gives what is sound or a one-line error (never a
traceback, never a hang), ``drogue recover`` keeps everything sound (checked against what the
mcap library itself reads from the undamaged file), the independent TypeScript reader accepts
what it writes, and a ``track`` killed with SIGKILL mid-film is recovered to its last chunk."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader
from mcap.stream_reader import breakup_chunk

from conftest import SAMPLE, SAMPLE_FILM_START_S, assert_independent_reader_agrees
from drogue.cli import cli
from drogue.errors import DrogueError
from drogue.runfile import read_angle_series, read_run
from drogue.runfile.integrity import recover_run, scan_run

KINDS = ("flipped bytes in the chunks", "flipped bytes in the summary", "flipped bytes in the header", "cut", "zeroed block")
CASES = [(kind, seed) for kind in KINDS for seed in range(6)]


@contextmanager
def deadline(seconds: int):
    """Fail instead of hanging."""

    def expired(*_):
        raise TimeoutError(f"no answer within {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _chunks(path: Path) -> list[tuple[int, int, list]]:
    """(start, end, messages as (topic, log_time, data)) of every chunk, read with the mcap library
    from the sound file's summary: what a perfect recovery could keep of each."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = summary.channels
        for index in summary.chunk_indexes:
            f.seek(index.chunk_start_offset + 9)
            from mcap.data_stream import ReadDataStream
            from mcap.records import Chunk

            chunk = Chunk.read(ReadDataStream(f))
            messages = [(channels[r.channel_id].topic, r.log_time, bytes(r.data)) for r in breakup_chunk(chunk) if hasattr(r, "log_time")]
            out.append((index.chunk_start_offset, index.chunk_start_offset + index.chunk_length, messages))
    return out


def _summary_start(data: bytes) -> int:
    return int.from_bytes(data[-8 - 29 + 9 : -8 - 29 + 17], "little")


def _damage(data: bytes, kind: str, seed: int) -> tuple[bytes, list[int], int | None]:
    """The damaged bytes, the offsets changed, and (for a cut) where it was cut."""
    rng = np.random.default_rng(seed)
    out = bytearray(data)
    summary = _summary_start(data)
    if kind == "cut":
        at = int(rng.integers(9, len(data) - 1))
        return bytes(out[:at]), [], at
    if kind == "zeroed block":
        start = int(rng.integers(8, summary - 4096))
        out[start : start + 4096] = bytes(4096)
        return bytes(out), list(range(start, start + 4096)), None
    low, high, count = {
        "flipped bytes in the chunks": (8, summary, 50),
        "flipped bytes in the summary": (summary, len(data) - 8, 5),
        "flipped bytes in the header": (0, 40, 3),
    }[kind]
    offsets = sorted(int(i) for i in rng.choice(np.arange(low, high), size=count, replace=False))
    for i in offsets:
        out[i] ^= int(rng.integers(1, 256))
    return bytes(out), offsets, None


@pytest.fixture(scope="module")
def sound(sample_runs) -> tuple[Path, list]:
    path = sample_runs["run"]
    assert scan_run(path).sound
    return path, _chunks(path)


def _one_line_or_read_soundly(call, sound_path: Path) -> None:
    """``call()`` (which returns the frames it read, per topic) fails with a one-line error, or what it read is the
    sound file's: every row of every topic found, the same, in the sound file. Anything else (a traceback's
    exception, a timeout) fails the test."""
    try:
        with deadline(30):
            frames = call()
    except DrogueError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    sound = read_run(sound_path)
    for topic, frame in frames.items():
        expected = sound.frame(topic)
        assert list(frame.columns) == list(expected.columns), topic
        assert len(frame.merge(expected, how="inner")) == len(frame), f"{topic}: rows read that the sound file does not hold"


def _cli_one_line(args: list[str]) -> None:
    with deadline(60):
        result = CliRunner().invoke(cli, args)
    assert result.exit_code in (0, 1), (args, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output
    if result.exit_code == 1:
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("Error: "), result.stderr


@pytest.mark.parametrize("kind,seed", CASES)
def test_damaged_run_files_read_what_is_sound_or_fail_in_one_line_and_recover(kind, seed, sound, sample_runs, tmp_path):
    path, chunks = sound
    damaged = tmp_path / "damaged.mcap"
    data, changed, cut = _damage(path.read_bytes(), kind, seed)
    damaged.write_bytes(data)

    def every_reader() -> dict:
        run = read_run(damaged)
        frames = {topic: run.frame(topic) for topic in run.topics}
        read_angle_series(damaged)
        return frames

    _one_line_or_read_soundly(every_reader, path)
    _cli_one_line(["info", str(damaged)])
    _cli_one_line(["export", str(damaged), "--csv", str(tmp_path / "csv")])
    _cli_one_line(["compare", "--measured", str(damaged), "--reference", str(sample_runs["sim"]), "--json"])
    check = CliRunner().invoke(cli, ["info", "--check", str(damaged), "--json"])
    assert check.exit_code in (0, 1) and "Traceback" not in check.output
    verdict = json.loads(check.stdout)
    assert verdict["sound"] == (check.exit_code == 0)
    if kind != "flipped bytes in the header" or any(i >= 8 for i in changed):
        assert not verdict["sound"]  # every change the data or summary CRCs cover is found

    # recovery keeps every message of every chunk the damage did not touch, and nothing that is not in the sound file
    try:
        with deadline(60):
            recovery = recover_run(damaged, tmp_path / "recovered.mcap")
    except DrogueError as exc:
        assert "\n" not in str(exc)
        untouched = [c for c in chunks if (cut is not None and c[1] <= cut) or (cut is None and not any(c[0] <= i < c[1] for i in changed))]
        assert not untouched, f"nothing recovered, though {len(untouched)} chunks are sound"
        return
    recovered = read_run(recovery.out)
    assert recovered.status == "partial" and "recovered from damaged.mcap" in recovered.metadata["run_status"]["reason"]
    original = {(topic, t): d for _, _, messages in chunks for topic, t, d in messages}
    kept = set()
    with open(recovery.out, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            assert original.get((channel.topic, message.log_time)) == bytes(message.data), "a recovered message is not the sound file's"
            kept.add((channel.topic, message.log_time))
    for start, end, messages in chunks:
        whole = end <= cut if cut is not None else not any(start <= i < end for i in changed)
        if whole:
            assert {(topic, t) for topic, t, _ in messages} <= kept, f"the sound chunk at byte {start} was not recovered"
    assert recovery.messages_kept == len(kept)


def test_a_recovered_file_reads_alike_in_the_independent_reader(sound, tmp_path):
    path, chunks = sound
    data = path.read_bytes()
    for kind, seed in (("cut", 3), ("flipped bytes in the chunks", 1), ("zeroed block", 2)):
        damaged = tmp_path / f"{seed}.mcap"
        damaged.write_bytes(_damage(data, kind, seed)[0])
        recovery = recover_run(damaged)
        assert recovery.out == tmp_path / f"{seed}.recovered.mcap"
        theirs = assert_independent_reader_agrees(recovery.out)
        assert "recovery" in theirs["metadata"] and sum(v["count"] for v in theirs["topics"].values()) == recovery.messages_kept


def test_the_issues_cases_name_the_damage(sound, tmp_path):
    """50 bytes flipped at random, and the file cut in half: one line naming the first damaged place (a chunk with
    its topics) and how many more there are, or the cut; ``drogue recover`` keeps the sound half's hundreds of messages."""
    path, _ = sound
    data = path.read_bytes()
    rng = np.random.default_rng(7)
    flipped = bytearray(data)
    for i in rng.choice(len(data), 50, replace=False):
        flipped[i] ^= 0xFF
    (tmp_path / "flipped.mcap").write_bytes(bytes(flipped))
    (tmp_path / "half.mcap").write_bytes(data[: len(data) // 2])
    result = CliRunner().invoke(cli, ["info", str(tmp_path / "flipped.mcap")])
    assert result.exit_code == 1 and result.stderr.count("\n") == 1
    # the first damaged place named (a damaged chunk with its topics), and how many more there are
    damage = scan_run(tmp_path / "flipped.mcap").damage
    assert f"damaged: {damage[0].record} at byte {damage[0].offset}" in result.stderr
    assert all(topic in result.stderr for topic in damage[0].topics) and f"and {len(damage) - 1} more damaged places" in result.stderr
    chunks = [d for d in damage if d.record == "chunk"]
    assert chunks and all(d.topics for d in chunks)  # every damaged chunk knows its topics
    assert "`drogue recover " in result.stderr
    result = CliRunner().invoke(cli, ["info", str(tmp_path / "half.mcap")])
    assert result.exit_code == 1 and "the file is cut" in result.stderr and "`drogue recover " in result.stderr
    result = CliRunner().invoke(cli, ["recover", str(tmp_path / "half.mcap"), "--json"])
    assert result.exit_code == 0, result.output
    kept = json.loads(result.stdout)
    assert kept["messages_kept"] > 300 and kept["topics_kept"]["/drogue/angles"] > 100
    series = read_angle_series(kept["out"])
    assert series.partial_reason.startswith("recovered from half.mcap")


KILLED = """
import sys
from drogue import pa1
from drogue import sync as sync_stage
from drogue.calibration import load_camera
from drogue.tracking.pipeline import TrackOptions, track_film
from drogue.vehicle import load_vehicle
sync = sync_stage.resolve([sync_stage.parse_offset(pa1.SYNC)], pa1.FPS)
def progress(done, total):
    print(done, flush=True)
options = TrackOptions(film_start_s=float(sys.argv[3]), image_every=50)
track_film(sys.argv[1], sys.argv[2], load_camera(), load_vehicle(), sync, options, None, progress)
"""


def test_a_track_killed_mid_film_is_recovered_to_its_last_chunk(sample_runs, tmp_path):
    out = tmp_path / "out" / "pa1_sample.mcap"
    process = subprocess.Popen([sys.executable, "-c", KILLED, str(SAMPLE), str(out), str(SAMPLE_FILM_START_S)], stdout=subprocess.PIPE, text=True)
    last = 0
    started = time.monotonic()
    while last < 250:
        line = process.stdout.readline()
        assert line, "the tracking process ended before it was killed"
        last = int(line)
        assert time.monotonic() - started < 120
    process.kill()  # SIGKILL: no handler runs, the writer never closes
    process.wait()
    last = max([last, *[int(x) for x in process.stdout.read().split()]])
    leftovers = list(out.parent.glob(".pa1_sample.mcap.*.partial"))
    assert len(leftovers) == 1 and not out.exists()
    result = CliRunner().invoke(cli, ["info", str(out.parent)])
    assert result.exit_code == 0 and "drogue recover" in result.output
    result = CliRunner().invoke(cli, ["recover", str(leftovers[0]), "--json"])
    assert result.exit_code == 0, result.output
    recovery = json.loads(result.stdout)
    assert recovery["out"] == str(out.parent / "pa1_sample.recovered.mcap")
    run = read_run(recovery["out"])
    angles, whole = run.frame("/drogue/angles"), read_run(sample_runs["run"]).frame("/drogue/angles")
    assert last - 64 <= len(angles) <= last  # all but the chunk being filled and the block being gathered
    assert all(abs(len(run.frame(f"/track/{c}")) - len(angles)) <= 1 for c in ("chute1", "chute2"))  # written frame by frame
    # the frames recovered are the frames the finished run has, to the bit
    for column in ("bet_s", "pitch_deg", "yaw_deg", "chute1_pitch_deg", "chute2_yaw_deg", "sigma_pitch_deg"):
        np.testing.assert_array_equal(angles[column].to_numpy(float), whole[column].to_numpy(float)[: len(angles)])
    assert run.status == "partial" and "provenance" in run.metadata
    # a later track of the same film points at the leftover
    track = CliRunner().invoke(
        cli,
        ["track", str(SAMPLE), "--out", str(out.parent), "--film-start", "01:39:31.355", "--image-every", "50", "--no-forward-backward", "--json"],
    )
    assert track.exit_code == 0, track.output
    assert f"warning: {leftovers[0]}: a leftover of an interrupted run of this film; `drogue recover" in track.stderr
    assert leftovers[0].exists()  # older than this run: kept for the user to recover
