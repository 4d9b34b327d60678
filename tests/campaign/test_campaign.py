"""Campaigns on a real Dask cluster (a ``dask scheduler`` and two ``dask worker`` processes on
127.0.0.1): the same numbers as the serial run, failures named, a worker killed mid-film
without loss; Monte Carlo batches and blind diagnosis cases through the cluster; the
campaign summary of an output folder."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from conftest import SAMPLE, SAMPLE_FILM_START_S, dask_cluster
from drogue.campaign.summary import summarize_campaign, write_summary
from drogue.campaign.tasks import FilmJob, remove_superseded_partials, track_task
from drogue.cli import cli
from drogue.engine import run_tasks
from drogue.runfile import read_run
from drogue.tracking.options import TrackOptions

FRAMES = 150
OPTIONS = TrackOptions(
    init=None,
    undistort="points",
    image_every=50,
    image_scale=0.5,
    film_start_s=SAMPLE_FILM_START_S,
    fps=None,
    forward_backward=True,
    scale_calibration=False,
)
SYNC = ("BET=film+11:20:54.890",)


@pytest.fixture(scope="module")
def films(tmp_path_factory) -> list[Path]:
    """Three films of 150 frames: the bundled sample's start, re-encoded, each starting a frame later than the one
    before (its last frame repeated at the end), so the campaign's outputs differ from film to film."""
    folder = tmp_path_factory.mktemp("films")
    reader = cv2.VideoCapture(str(SAMPLE))
    frames = [reader.read()[1] for _ in range(FRAMES)]
    reader.release()
    out = []
    for k, name in enumerate(("alpha", "bravo", "charlie")):
        path = folder / f"{name}.mov"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 200.0, (frames[0].shape[1], frames[0].shape[0]))
        for frame in frames[k:] + frames[-1:] * k:  # each film starts a frame later
            writer.write(frame)
        writer.release()
        out.append(path)
    return out


@pytest.fixture(scope="module")
def serial(films, tmp_path_factory) -> dict[str, Path]:
    """The films tracked one after the other in this process: the reference."""
    from drogue.calibration import default_camera_path
    from drogue.vehicle import default_vehicle_path

    out = tmp_path_factory.mktemp("serial")
    args = [(FilmJob(str(f), str(out), str(default_camera_path()), str(default_vehicle_path()), OPTIONS, SYNC, argv=("test",)),) for f in films]
    outcomes = run_tasks(track_task, args, [str(f) for f in films], jobs=1)
    assert all(not o.error and not o.value.error for o in outcomes), [o.value for o in outcomes]
    return {Path(o.value.out).name: Path(o.value.out) for o in outcomes}


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    with dask_cluster(tmp_path_factory.mktemp("cluster")) as (address, workers):
        yield address


def _same_results(a: Path, b: Path) -> None:
    """The run files hold the same tracks and angles, to the bit (provenance, times and images aside)."""
    ra, rb = read_run(a), read_run(b)
    topics = [t for t in ra.topics if t.startswith(("/track/", "/drogue/"))]
    assert topics and topics == [t for t in rb.topics if t.startswith(("/track/", "/drogue/"))]
    for topic in topics:
        pd.testing.assert_frame_equal(ra.frame(topic), rb.frame(topic), check_exact=True)
    assert ra.metadata["tracking"]["chutes"] == rb.metadata["tracking"]["chutes"]


def test_track_on_the_cluster_gives_the_serial_numbers_and_names_a_bad_film(cluster, films, serial, tmp_path):
    bad = tmp_path / "not_a_film.mov"
    bad.write_bytes(b"\x00" * 5000)
    out = tmp_path / "out"
    result = CliRunner().invoke(
        cli,
        [
            "track",
            *map(str, films),
            str(bad),
            "--out",
            str(out),
            "--scheduler",
            cluster,
            "--film-start",
            "01:39:31.355",
            "--image-every",
            "50",
            "--json",
        ],
    )
    assert result.exit_code == 1, result.output
    summaries = json.loads(result.stdout)
    assert [Path(s["film"]).name for s in summaries] == [f.name for f in films] + [bad.name]  # in the order given
    assert all(not s["error"] for s in summaries[:3])
    assert "not_a_film.mov" in summaries[3]["error"] and "not_a_film.mov" in result.stderr
    for f in films:
        _same_results(out / f"{f.stem}.mcap", serial[f"{f.stem}.mcap"])
    assert not list(out.glob(".*.partial"))


def test_a_worker_killed_mid_film_loses_nothing(films, serial, tmp_path):
    """The worker tracking the first film is killed (SIGKILL, no nanny to restart it) once it has
    reported progress; the scheduler runs that film again on the other worker, every run file is
    whole and equal to the serial one, and the killed attempt's partial file is cleared."""
    from drogue.calibration import default_camera_path
    from drogue.vehicle import default_vehicle_path

    out = tmp_path / "out"
    with dask_cluster(tmp_path / "cluster") as (address, workers):
        from distributed import Client

        with Client(address) as client:
            names = {addr: info["name"] for addr, info in client.scheduler_info()["workers"].items()}
        killed: list[str] = []
        seen: dict[str, set] = {}

        def report(item: tuple) -> None:
            film, done, _, _, worker = item
            seen.setdefault(film, set()).add(worker)
            if not killed and film == str(films[0]) and done >= 20:
                killed.append(worker)
                workers[names[worker]].kill()

        args = [(FilmJob(str(f), str(out), str(default_camera_path()), str(default_vehicle_path()), OPTIONS, SYNC, argv=("test",)),) for f in films]
        outcomes = run_tasks(track_task, args, [str(f) for f in films], scheduler=address, reports=True, on_report=report)
    assert killed, "no worker was killed: the film finished before a report came"
    assert all(not o.error and not o.value.error for o in outcomes), [o.error or o.value.error for o in outcomes]
    assert len(seen[str(films[0])]) == 2  # the first film was begun on the killed worker and finished on the other
    leftovers = list(out.glob(".*.partial"))
    assert leftovers, "the killed attempt left no partial file (was it killed mid-film?)"
    removed = remove_superseded_partials([Path(o.value.out) for o in outcomes])
    assert set(removed) == set(leftovers) and not list(out.glob(".*.partial"))
    assert sorted(p.name for p in out.glob("*.mcap")) == sorted(serial)
    for name, reference in serial.items():
        _same_results(out / name, reference)


def test_monte_carlo_batches_on_the_cluster_match_one_batch_here(cluster, tmp_path):
    from drogue.scenario import disperse, load_scenario, read_dispersions
    from drogue.simulate import monte_carlo, monte_carlo_batches

    dispersions = tmp_path / "d.yaml"
    dispersions.write_text(
        "format: drogue.dispersions/1\nseed: 4\ndispersions:\n  chutes.0.cds_m2: {normal_fraction: 0.05}\n  initial.body_rates_deg_s.1: {normal: 5}\n"
    )
    items, seed = read_dispersions(dispersions)
    runs = disperse(load_scenario("pa1", ["integration.duration_s=1.0"]), items, 45, seed)
    whole = monte_carlo(runs, "legacy")
    statuses = []
    batched = monte_carlo_batches(runs, "legacy", scheduler=cluster, batch_runs=10, on_done=lambda done, total, o: statuses.append((done, o.worker)))
    assert len(statuses) == 5 and statuses[-1][0] == 45 and all(w.startswith("tcp://127.0.0.1") for _, w in statuses)
    for name, values in whole.fields.items():
        assert np.array_equal(values, batched.fields[name], equal_nan=True), name
    pd.testing.assert_frame_equal(whole.summary, batched.summary, check_exact=True)
    assert whole.diverged == batched.diverged


def test_diagnosis_benchmark_on_the_cluster_matches_here(cluster):
    from drogue.campaign.blind_diagnosis import run_benchmark
    from drogue.diagnose import EFFECTS

    # the measurement-side candidates: what is compared is the cluster's answer with this process's, not the diagnosis
    measuring = [name for name, effect in EFFECTS.items() if effect.side != "dynamics"]
    here, score_here = run_benchmark(3, 7, jobs=1, candidates=measuring)
    there, score_there = run_benchmark(3, 7, scheduler=cluster, candidates=measuring)
    assert [c.selected for c in here] == [["angle_bias"], ["time_offset"], ["camera_misalignment"]]
    assert [c.selected for c in here] == [c.selected for c in there] and [c.params for c in here] == [c.params for c in there]
    assert score_here["identification_accuracy"] == score_there["identification_accuracy"]


def test_no_scheduler_there_is_a_one_line_error(films, tmp_path, monkeypatch):
    monkeypatch.setattr("drogue.engine.CONNECT_TIMEOUT_S", 1.0)
    result = CliRunner().invoke(cli, ["track", str(films[0]), "--out", str(tmp_path), "--scheduler", "tcp://127.0.0.1:9"])
    assert result.exit_code == 1
    assert "Error: --scheduler tcp://127.0.0.1:9: no Dask scheduler answers there" in result.output
    assert "Traceback" not in result.output


def test_a_failing_task_is_named_and_the_others_finish():
    outcomes = run_tasks(os.path.getsize, [(__file__,), ("/nonexistent/film.mov",), (__file__,)], ["this", "missing", "again"], jobs=2)
    assert [o.error == "" for o in outcomes] == [True, False, True]
    assert outcomes[1].error.startswith("missing: FileNotFoundError") and outcomes[0].value == Path(__file__).stat().st_size


def test_films_and_run_files_by_url(films, serial):
    """A film and an output folder given as fsspec URLs (here the in-memory file system): the film is
    fetched, the run file put back whole under its name, with the serial run's numbers."""
    import fsspec

    from drogue.calibration import default_camera_path
    from drogue.vehicle import default_vehicle_path

    memory = fsspec.filesystem("memory")
    memory.put_file(str(films[1]), "/campaign/films/bravo.mov")
    result = track_task(
        FilmJob("memory://campaign/films/bravo.mov", "memory://campaign/out", str(default_camera_path()), str(default_vehicle_path()), OPTIONS, SYNC)
    )
    assert result.error == "" and result.out == "memory://campaign/out/bravo.mcap"
    assert memory.ls("/campaign/out", detail=False) == ["/campaign/out/bravo.mcap"]  # no temporary name left
    local = Path(serial["bravo.mcap"]).with_name("from_memory.mcap")
    memory.get_file("/campaign/out/bravo.mcap", str(local))
    _same_results(local, serial["bravo.mcap"])


def test_campaign_summary_lists_every_film_with_its_figures(serial, tmp_path):
    import shutil

    folder = tmp_path / "campaign"
    folder.mkdir()
    for name, path in serial.items():
        shutil.copy(path, folder / name)
    (folder / "damaged.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)
    (folder / ".delta.mcap.host-123.partial").write_bytes(b"\x89MCAP0\r\n")
    (folder / "reports" / "bravo").mkdir(parents=True)
    (folder / "reports" / "bravo" / "report.html").write_text("<html></html>")
    result = CliRunner().invoke(cli, ["campaign", "summary", str(folder), "--json"])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(folder / "campaign.csv")
    assert list(table.run_file) == ["alpha.mcap", "bravo.mcap", "charlie.mcap", "damaged.mcap", ".delta.mcap.host-123.partial"]
    assert list(table.status) == ["complete", "complete", "complete", "unreadable", "leftover"]
    for name in serial:
        row = table[table.run_file == name].iloc[0]
        run = read_run(folder / name)
        angles = run.frame("/drogue/angles")
        chutes = json.loads(run.metadata["tracking"]["chutes"])
        assert row.frames == FRAMES
        assert row.chute1_lost == chutes["chute1"]["lost"] and row.chute2_measured == chutes["chute2"]["tracked"] + chutes["chute2"]["reacquired"]
        assert row.pitch_max_deg == pytest.approx(np.nanmax(angles.pitch_deg.astype(float)), rel=1e-5)
        assert row.yaw_min_deg == pytest.approx(np.nanmin(angles.yaw_deg.astype(float)), rel=1e-5)
    assert table[table.run_file == "damaged.mcap"].problem.iloc[0].startswith(str(folder / "damaged.mcap"))
    html = (folder / "index.html").read_text()
    assert html.count('href="reports/bravo/report.html"') == 1 and "reports/alpha" not in html
    assert "4 tracked run files" not in html and "3 tracked run files" in html


def test_campaign_summary_writes_the_missing_reports(serial, tmp_path):
    import shutil

    folder = tmp_path / "campaign"
    folder.mkdir()
    shutil.copy(serial["alpha.mcap"], folder / "alpha.mcap")
    summary = summarize_campaign(folder)
    assert summary.table.report.fillna("").tolist() == [""]
    result = CliRunner().invoke(cli, ["campaign", "summary", str(folder), "--reports", "--jobs", "1"])
    assert result.exit_code == 0, result.output
    assert (folder / "reports" / "alpha" / "report.html").exists()
    assert 'href="reports/alpha/report.html"' in (folder / "index.html").read_text()
    written = write_summary(summarize_campaign(folder), tmp_path / "again.csv", tmp_path / "again.html")
    assert [p.name for p in written] == ["again.csv", "again.html"]
