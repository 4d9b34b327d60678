"""Shared fixtures: the shipped PA-1 camera, small synthetic cameras, checkerboard shots, and the bundled
sample film tracked, simulated from its start and clicked (for the analysis tests)."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from drogue import camera as cam
from drogue import pa1
from drogue import sync as sync_stage
from drogue.calibration import default_camera_path, load_camera
from drogue.camera import Camera
from drogue.runfile import read_angle_series, read_run


@pytest.fixture(scope="session")
def pa1_camera() -> Camera:
    return load_camera(default_camera_path())


@pytest.fixture(scope="session")
def camera(pa1_camera: Camera) -> Camera:
    """The shipped PA-1 camera (the name the pipeline tests use)."""
    return pa1_camera


@pytest.fixture(scope="session")
def vehicle():
    """The shipped PA-1 vehicle geometry."""
    from drogue.vehicle import load_vehicle

    return load_vehicle()


@pytest.fixture(scope="session")
def pinhole_camera(pa1_camera: Camera) -> Camera:
    """The PA-1 intrinsics and mounting without distortion (for hand-computed angles)."""
    return replace(pa1_camera, k1=0.0, k2=0.0, p1=0.0, p2=0.0, k3=0.0)


@pytest.fixture(scope="session")
def tangential_camera(pa1_camera: Camera) -> Camera:
    """PA-1 radial distortion plus decentring terms, to exercise all five coefficients."""
    return replace(pa1_camera, p1=4e-4, p2=-3e-4)


# --- checkerboard shots rendered through a known lens model --------------------------------

CHECKERBOARD_TRUTH = cam.Camera(
    width_px=960, height_px=540, fx_px=421.0, fy_px=421.0, cx_px=415.0, cy_px=270.0, k1=-0.03, k2=0.008, p1=3e-4, p2=-2e-4, k3=-0.001
)
SQUARES = (10, 7)  # 9x6 inner corners
CHECKERBOARD_SQUARE_MM = 30.0


def _render_board(camera: cam.Camera, rvec, tvec_mm, supersample: int = 3) -> np.ndarray:
    """Ray-cast each distorted pixel onto a checkerboard plane (with a white margin)."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, float))
    t = np.asarray(tvec_mm, float)
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    v, u = np.mgrid[0 : camera.height_px, 0 : camera.width_px].astype(float)
    acc = np.zeros_like(u)
    for du in offsets:
        for dv in offsets:
            xy = cam.undistort_pixels(camera, np.stack([u + du, v + dv], -1))
            ray = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], -1)
            n = R[:, 2]
            s = (n @ t) / (ray @ n)
            p = ray * s[..., None] - t
            X, Y = p @ R[:, 0], p @ R[:, 1]
            cell = np.floor(X / CHECKERBOARD_SQUARE_MM).astype(int) + np.floor(Y / CHECKERBOARD_SQUARE_MM).astype(int)
            on_board = (X >= 0) & (X < SQUARES[0] * CHECKERBOARD_SQUARE_MM) & (Y >= 0) & (Y < SQUARES[1] * CHECKERBOARD_SQUARE_MM)
            margin = (
                (X >= -CHECKERBOARD_SQUARE_MM)
                & (X < (SQUARES[0] + 1) * CHECKERBOARD_SQUARE_MM)
                & (Y >= -CHECKERBOARD_SQUARE_MM)
                & (Y < (SQUARES[1] + 1) * CHECKERBOARD_SQUARE_MM)
            )
            value = np.where(margin, 235.0, 120.0)
            value = np.where(on_board & (cell % 2 == 0), 20.0, value)
            acc += np.where(s > 0, value, 120.0)
    return np.clip(acc / supersample**2, 0, 255).astype(np.uint8)


@pytest.fixture(scope="session")
def checkerboard_images(tmp_path_factory) -> list[Path]:
    """15 shots: board centres on a 5x3 grid over the field, tilted at random, 450-550 mm away."""
    folder = tmp_path_factory.mktemp("boards")
    rng = np.random.default_rng(7)
    board_centre = np.array([SQUARES[0] * CHECKERBOARD_SQUARE_MM / 2, SQUARES[1] * CHECKERBOARD_SQUARE_MM / 2, 0.0])
    paths = []
    for i, (x, y) in enumerate((x, y) for x in (-0.6, -0.3, 0, 0.3, 0.6) for y in (-0.3, 0, 0.3)):
        rvec = rng.normal(0, 0.45, 3)
        rvec[2] = rng.normal(0, 0.3)
        R, _ = cv2.Rodrigues(rvec)
        z = rng.uniform(450, 550)
        tvec = np.array([x * z, y * z, z]) - R @ board_centre
        path = folder / f"board_{i:02d}.png"
        cv2.imwrite(str(path), _render_board(CHECKERBOARD_TRUTH, rvec, tvec, supersample=2))
        paths.append(path)
    return paths


# --- the bundled sample film as the analysis stages see it --------------------------------

#: The bundled sample film itself (1,000 frames, 5 s): the README's quickstart and the tests of what it shows
BUNDLED_SAMPLE = Path(__file__).resolve().parents[1] / "videos" / "pa1_sample.mov"
#: Its first 400 frames (2 s), the same H.264 packets copied into a film of their own with the truth's first 400 rows:
#: what most tests track, decode and click (the whole film would cost the suite minutes and show them nothing more)
TEST_SAMPLE_FRAMES = 400


def _test_sample() -> Path:
    """The bundled sample's first :data:`TEST_SAMPLE_FRAMES` frames as a film named as it is (``pa1_sample.mov``, its
    truth CSV beside it), made once per version of the sample in the system's temporary folder (a stream copy, not a
    re-encoding: the same pixels)."""
    import hashlib
    import tempfile

    import av
    import pandas as pd

    digest = hashlib.sha256(BUNDLED_SAMPLE.read_bytes()).hexdigest()[:12]
    folder = Path(tempfile.gettempdir()) / f"drogue-test-sample-{digest}"
    film = folder / BUNDLED_SAMPLE.name
    if film.is_file():
        return film
    folder.mkdir(parents=True, exist_ok=True)
    partial = folder / f".{os.getpid()}.partial.mov"
    with av.open(str(BUNDLED_SAMPLE)) as source, av.open(str(partial), "w", format="mov") as target:
        stream = source.streams.video[0]
        copy = target.add_stream_from_template(stream)
        copied = 0
        for packet in source.demux(stream):
            if packet.dts is None:
                continue
            if copied == TEST_SAMPLE_FRAMES:
                break
            packet.stream = copy
            target.mux(packet)
            copied += 1
    truth = pd.read_csv(BUNDLED_SAMPLE.with_suffix(".truth.csv")).iloc[:TEST_SAMPLE_FRAMES]
    truth.to_csv(film.with_suffix(".truth.csv"), index=False)
    os.replace(partial, film)
    return film


SAMPLE = _test_sample()
PA1_SYNC = sync_stage.resolve([sync_stage.parse_offset(pa1.SYNC)], pa1.FPS)
"""The PA-1 film-to-BET sync (drogue.pa1), resolved: every test that tracks a PA-1 film uses this one."""
SAMPLE_FILM_START_S = 1 * 3600 + 39 * 60 + 31.355  # the bundled sample's first frame: film 01:39:31.355


def interrupted_at(frame_index: int):
    """A ``FilmReader.__iter__`` that raises KeyboardInterrupt (Ctrl-C) when it reaches ``frame_index``."""
    from drogue.tracking.frames import video

    original = video.FilmReader.__iter__

    def interrupted(self):
        for frame in original(self):
            if frame.index == frame_index:
                raise KeyboardInterrupt
            yield frame

    return interrupted


@pytest.fixture(scope="session")
def sample_runs(tmp_path_factory, camera, vehicle) -> dict[str, Path]:
    """The bundled sample tracked (complete, and cut by Ctrl-C at frame 150), a legacy simulation and a
    50-run Monte Carlo started from it, and manual clicks on every 10th frame (the truth plus 0.3 deg)."""
    from drogue.scenario import disperse, load_scenario, read_dispersions
    from drogue.simulate import monte_carlo, simulate, write_monte_carlo_run, write_sim_run
    from drogue.simulate.match import match_start
    from drogue.tracking.frames import video
    from drogue.tracking.pipeline import TrackOptions, track_film

    folder = tmp_path_factory.mktemp("sample_runs")
    options = TrackOptions(film_start_s=SAMPLE_FILM_START_S, image_every=50)
    run = folder / "pa1_sample.mcap"
    from drogue.runfile import provenance

    record = provenance(inputs=[SAMPLE])  # as `track` records it: the film's SHA-256 among the inputs
    track_film(SAMPLE, run, camera, vehicle, PA1_SYNC, options, record)
    cut = folder / "cut.mcap"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(video.FilmReader, "__iter__", interrupted_at(150))
        with pytest.raises(KeyboardInterrupt):
            track_film(SAMPLE, cut, camera, vehicle, PA1_SYNC, options, record)
    measured = read_angle_series(run)
    scenario, match = match_start(load_scenario("pa1"), measured, "legacy")
    sim = folder / "sim.mcap"
    write_sim_run(sim, simulate(scenario, "legacy"), scenario, {"command_line": "test"}, {"match": match.as_dict()})
    dispersions = folder / "dispersions.yaml"
    dispersions.write_text(
        "format: drogue.dispersions/1\nseed: 2\ndispersions:\n  chutes.0.cds_m2: {normal_fraction: 0.05}\n  aero.cmq_factor: {uniform: [-0.5, 0.5]}\n"
    )
    items, seed = read_dispersions(dispersions)
    mc = folder / "mc.mcap"
    write_monte_carlo_run(mc, monte_carlo(disperse(scenario, items, 50, seed), "legacy"), scenario, {"command_line": "test"})
    truth = pd.read_csv(SAMPLE.with_suffix(".truth.csv"))
    rng = np.random.default_rng(5)
    clicks = truth.iloc[::10]
    manual = folder / "manual.csv"
    pd.DataFrame(
        {
            "time_s": clicks.bet_s,
            "pitch_deg": clicks.pitch_deg + rng.normal(0, 0.3, len(clicks)),
            "yaw_deg": clicks.yaw_deg + rng.normal(0, 0.3, len(clicks)),
        }
    ).to_csv(manual, index=False)
    return {"run": run, "cut": cut, "sim": sim, "mc": mc, "manual": manual}


@pytest.fixture(scope="session")
def pa1_film(tmp_path_factory, camera, vehicle) -> tuple[Path, pd.DataFrame]:
    """An 80-frame ``pa1``-preset film (seed 5), rendered once a test run, and its truth: (film, truth). Read only."""
    from drogue import synth

    film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=80, seed=5), camera, vehicle)
    path = tmp_path_factory.mktemp("films") / "pa1.mov"
    synth.write_film(film, path)
    return path, film.truth


@pytest.fixture(scope="session")
def wrong_start(tmp_path_factory, pa1_film, camera, vehicle):
    """The 80-frame pa1 film tracked from a start 40 px off chute 1's vent, where the tracker holds on to the fabric:
    (film, truth, run file, options). The run records the film's SHA-256, as `track` does."""
    from drogue.runfile import provenance
    from drogue.tracking.pipeline import TrackOptions, track_film

    folder = tmp_path_factory.mktemp("wrong_start")
    path, truth = pa1_film
    init = [(truth.chute1_u_px[0] + 40.0, truth.chute1_v_px[0]), (truth.chute2_u_px[0], truth.chute2_v_px[0])]
    options = TrackOptions(init=init, film_start_s=SAMPLE_FILM_START_S)
    out = folder / "out" / "pa1.mcap"
    track_film(path, out, camera, vehicle, PA1_SYNC, options, provenance(inputs=[path]))
    return path, truth, out, options


def first_seconds(series, seconds: float):
    """An AngleSeries' first ``seconds`` of BET (the bundled sample's first 2 s: less than one oscillation)."""
    from drogue.angles import AngleSeries

    keep = series.bet_s < series.bet_s[0] + seconds - 1e-9
    return AngleSeries(
        series.bet_s[keep],
        series.pitch_deg[:, keep],
        series.yaw_deg[:, keep],
        series.chute_names,
        series.source,
        series.effective_pitch_deg[keep],
        series.effective_yaw_deg[keep],
        series.kind,
        series.partial_reason,
    )


def start_verify_server(film: Path, run: Path, *extra: str):
    """``drogue verify FILM --run RUN EXTRA...`` in its own process: (the process, the URL it printed with its token)."""
    import subprocess
    import sys

    command = [sys.executable, "-m", "drogue.cli", "verify", str(film), "--run", str(run), *extra]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    if not line.startswith("verify: http"):
        process.kill()
        raise AssertionError(f"the server did not start: {line}{process.stderr.read()}")
    return process, line.split()[1]


# --- the independent TypeScript MCAP reader -------------------------------------------------

TS_READER = Path(__file__).resolve().parent / "mcap_ts" / "read_summary.mjs"


#: What the tests need beyond Python's packages, and how to install each (tests/run.sh installs them all)
TOOLS = {"node": ("node", "apt-get install nodejs npm"), "chromium": ("/usr/bin/chromium", "apt-get install chromium")}


def require_tool(name: str) -> str:
    """The tool's path, or the test fails with one line saying how to install it (a test never skips for it)."""
    import shutil

    command, install = TOOLS[name]
    found = shutil.which(command)
    if found is None:
        pytest.fail(f"{name} is missing: `{install}` (or run the README's test command, tests/run.sh, which installs it)", pytrace=False)
    return found


def launch_chromium(playwright):
    """Debian's chromium under Playwright (never a browser build of Playwright's own), headless and quiet."""
    return playwright.chromium.launch(
        executable_path=require_tool("chromium"),
        args=["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"],
    )


def independent_read(path: Path) -> dict:
    """The run file as the TypeScript @mcap/core reads it (tests/mcap_ts/read_summary.mjs)."""
    import json
    import subprocess

    require_tool("node")
    if not (TS_READER.parent / "node_modules" / "@mcap" / "core").is_dir():
        pytest.fail("tests/mcap_ts has no node_modules: run `npm ci --prefix tests/mcap_ts` (the README's test command does)")
    out = subprocess.run(["node", str(TS_READER), str(path)], capture_output=True, text=True, timeout=60, check=True)
    return json.loads(out.stdout)


def assert_independent_reader_agrees(path: Path) -> dict:
    """The TypeScript reader sees what drogue's reader sees: topics, counts, schema names, metadata and
    attachment names, no undecodable message, and the same decoded values (log time and every field)
    at the first, middle and last message of every topic. Returns its reading."""
    run = read_run(path)
    theirs = independent_read(path)
    assert {t: v["count"] for t, v in theirs["topics"].items()} == {t: i.message_count for t, i in run.topics.items()}
    assert {t: v["schema"] for t, v in theirs["topics"].items()} == {t: i.schema_name for t, i in run.topics.items()}
    assert theirs["json_errors"] == 0
    assert sorted(theirs["metadata"]) == sorted(run.metadata) and sorted(theirs["attachments"]) == sorted(run.attachments)
    assert set(theirs["samples"]) == {t for t, i in run.topics.items() if i.message_count}
    for topic, picks in theirs["samples"].items():
        for pick in picks:
            assert run.message_at(topic, pick["index"]) == pick["value"], (topic, pick["index"])
        times = [int(p["log_time_ns"]) for p in picks]
        assert times == sorted(times)
    return theirs


@contextlib.contextmanager
def dask_cluster(folder: Path, workers: int = 2):
    """A Dask scheduler and ``workers`` workers (no nanny: a killed worker stays dead, as a lost
    machine does), as separate processes; yields the address and the worker processes by name."""
    folder.mkdir(parents=True, exist_ok=True)
    scheduler_file = folder / "scheduler.json"
    log = open(folder / "cluster.log", "wb")
    processes = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "dask",
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(scheduler_file),
            ],
            stdout=log,
            stderr=log,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() or not scheduler_file.read_text().strip():
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        named = {}
        for k in range(workers):
            named[f"w{k}"] = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "dask",
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--name",
                    f"w{k}",
                    "--host",
                    "127.0.0.1",
                ],
                stdout=log,
                stderr=log,
                cwd=folder,
            )
            processes.append(named[f"w{k}"])
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(workers, timeout=60)
        yield address, named
    finally:
        for process in processes[::-1]:
            process.kill()
            process.wait()
        log.close()
