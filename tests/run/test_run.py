"""``drogue run``: a film to its diagnosed report, each stage reused while its inputs are unchanged."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from conftest import SAMPLE
from drogue.cli import cli
from drogue.run import MANIFEST_NAME, RunRequest, read_manifest, run_film
from drogue.run import steps as run_steps

#: A quick chain for the tests: one free number, two measurement-side candidates (the whole chain is the same code)
QUICK = ("--effects", "angle_bias,camera_misalignment")
STAGES_RUN = ["track", "identify", "simulate", "diagnose", "report", "layout"]


def _run(out: Path, *extra: str, free: str = "aero.cmq_factor"):
    return CliRunner().invoke(cli, ["run", str(SAMPLE), "--out", str(out), *QUICK, "--free", free, "--jobs", "1", *extra])


def _snapshot(folder: Path) -> dict[str, tuple[int, bytes | None]]:
    """Every file in the folder: its modification time, and the manifest's bytes."""
    return {
        str(p.relative_to(folder)): (p.stat().st_mtime_ns, p.read_bytes() if p.name == MANIFEST_NAME else None)
        for p in folder.rglob("*")
        if p.is_file()
    }


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    done = _run(out, "--reference", str(SAMPLE.with_suffix(".truth.csv")))
    assert done.exit_code == 0, done.output
    return out, out / SAMPLE.stem, done


def test_the_first_run_makes_every_stage_and_its_manifest_says_what_each_wrote(first_run):
    out, folder, done = first_run
    manifest = read_manifest(folder)
    assert list(manifest.stages) == STAGES_RUN
    for record in manifest.stages.values():
        assert record.outputs and all((folder / stamp.path).is_file() for stamp in record.outputs.values())
        assert record.seconds > 0 and record.version
    assert (folder / "pa1_sample.mcap").is_file() and (folder / "report" / "report.html").is_file() and (folder / "report" / "report.pdf").is_file()
    assert {"identified.yaml", "identification.json", "sim_given.mcap", "sim_identified.mcap", "diagnosis.mcap"} <= {p.name for p in folder.iterdir()}
    # one line per stage with its time; the headline is the diagnosis's first sentence, with the report's path
    for stage in STAGES_RUN:
        assert f"pa1_sample: {stage} done in" in done.output
    assert (folder / "foxglove_layout.json").is_file()
    assert "the gap (rms pitch" in done.output.lower() and "report/report.html" in done.output


def test_the_same_command_again_reuses_every_stage_and_touches_no_file(first_run):
    out, folder, _ = first_run
    before = _snapshot(folder)
    again = _run(out, "--reference", str(SAMPLE.with_suffix(".truth.csv")), "--json")
    assert again.exit_code == 0, again.output
    result = json.loads(again.output)[0]
    assert result["ran"] == {} and result["reused"] == STAGES_RUN and result["error"] == ""
    assert _snapshot(folder) == before


def test_a_changed_input_reruns_only_what_depends_on_it(first_run, tmp_path):
    out, folder, _ = first_run
    # a report-only input: the report alone
    truth = tmp_path / "truth.csv"
    shutil.copy(SAMPLE.with_suffix(".truth.csv"), truth)
    with truth.open("a") as f:
        f.write("\n")
    done = _run(out, "--reference", str(truth), "--json")
    assert done.exit_code == 0, done.output
    result = json.loads(done.output)[0]
    assert list(result["ran"]) == ["report"] and result["reused"] == [s for s in STAGES_RUN if s != "report"]
    # another free number: identification and what follows it, not the tracking
    done = _run(out, "--reference", str(truth), "--json", free="aero.cmq_factor,capsule.inertia_kg_m2.1")
    result = json.loads(done.output)[0]
    assert list(result["ran"]) == ["identify", "simulate", "diagnose", "report", "layout"] and result["reused"] == ["track"]
    # --video adds the annotated film alone
    done = _run(out, "--reference", str(truth), "--video", "--json", free="aero.cmq_factor,capsule.inertia_kg_m2.1")
    result = json.loads(done.output)[0]
    assert list(result["ran"]) == ["video"] and (folder / "pa1_sample.annotated.mp4").stat().st_size > 10_000
    # --force runs one stage again; what it does not feed stays
    done = _run(out, "--reference", str(truth), "--force", "simulate", "--json", free="aero.cmq_factor,capsule.inertia_kg_m2.1")
    result = json.loads(done.output)[0]
    assert list(result["ran"])[0] == "simulate" and {"track", "identify", "diagnose"} <= set(result["reused"]), result


def test_a_bad_argument_over_a_good_folder_touches_nothing(first_run):
    out, folder, _ = first_run
    before = _snapshot(folder)
    for extra, message in (
        (("--free", "capsule.nope"), "--free capsule.nope: no such key"),
        (("--force", "tracking"), "--force tracking: not a stage"),
        (("--effects", "gremlins"), "--effects gremlins: not a candidate effect"),
        (("--manual", "missing.csv"), "missing.csv"),
    ):
        bad = _run(out, *extra)
        assert bad.exit_code != 0 and message in bad.output, bad.output
        assert bad.output.count("\n") <= 2  # one line
    twice = _run(out, str(SAMPLE))  # the same film twice: one folder for two
    assert twice.exit_code != 0 and "two films named pa1_sample" in twice.output
    assert _snapshot(folder) == before


def test_an_interrupted_stage_leaves_the_earlier_outputs_and_runs_again_next_time(first_run, monkeypatch):
    out, folder, _ = first_run
    diagnosis = folder / "diagnosis.mcap"
    kept = diagnosis.read_bytes()

    def interrupted(stages):
        stages.run("diagnose", {"interrupted": True}, lambda: (_ for _ in ()).throw(KeyboardInterrupt()))

    monkeypatch.setattr(run_steps, "diagnose", interrupted)
    request = RunRequest(films=(str(SAMPLE),), out=out, free=("aero.cmq_factor",), effects=("angle_bias", "camera_misalignment"), jobs=1)
    with pytest.raises(KeyboardInterrupt):
        run_film(request, str(SAMPLE))
    assert diagnosis.read_bytes() == kept  # the earlier diagnosis as it was
    assert "diagnose" not in read_manifest(folder).stages  # and the manifest does not say it is done
    monkeypatch.undo()
    result = run_film(request, str(SAMPLE))
    assert "diagnose" in result.ran and "track" in result.reused


def test_a_film_that_fails_among_good_ones_is_one_line_and_the_others_finish(first_run, tmp_path):
    out, folder, _ = first_run
    bad = tmp_path / "broken.mov"
    bad.write_bytes(b"not a film")
    done = CliRunner().invoke(cli, ["run", str(bad), str(SAMPLE), "--out", str(out), *QUICK, "--free", "aero.cmq_factor", "--jobs", "1", "--json"])
    assert done.exit_code == 1
    lines = [line for line in done.output.splitlines() if line.startswith("Error:")]
    assert len(lines) == 1 and "broken.mov" in lines[0]
    results = json.loads(done.output[: done.output.index("Error:")])
    assert results[0]["error"] and results[1]["error"] == "" and results[1]["headline"]
    # side by side in two processes, the same; and the films in one table at the end (what `campaign summary` reads)
    done = CliRunner().invoke(
        cli, ["run", str(bad), str(SAMPLE), "--out", str(out), *QUICK, "--free", "aero.cmq_factor", "--parallel", "2", "--json"]
    )
    assert done.exit_code == 1 and [line for line in done.output.splitlines() if line.startswith("Error:")] == lines
    results = json.loads(done.output[: done.output.index("Error:")])
    assert results[1]["reused"] == STAGES_RUN and results[1]["headline"]
    table = pd.read_csv(out / "campaign.csv")
    row = table[table.run_file == "pa1_sample/pa1_sample.mcap"].iloc[0]
    assert row.status == "complete" and row.report == "pa1_sample/report/report.html" and row.diagnosis == results[1]["headline"]
    assert "pa1_sample/report/report.html" in (out / "index.html").read_text()


def test_films_on_a_dask_cluster_come_back_as_they_do_here(first_run, tmp_path):
    from conftest import dask_cluster

    out, folder, _ = first_run
    bad = tmp_path / "broken.mov"
    bad.write_bytes(b"not a film")
    assert _run(out).exit_code == 0  # the folder as these options make it, whatever ran before
    with dask_cluster(tmp_path / "cluster") as (address, _):
        done = CliRunner().invoke(
            cli, ["run", str(bad), str(SAMPLE), "--out", str(out), *QUICK, "--free", "aero.cmq_factor", "--scheduler", address, "--json"]
        )
    assert done.exit_code == 1 and sum(line.startswith("Error:") for line in done.output.splitlines()) == 1
    results = json.loads(done.output[: done.output.index("Error:")])
    assert "not a readable video" in results[0]["error"] and results[1]["error"] == "" and results[1]["headline"]
    assert results[1]["reused"] == STAGES_RUN


def test_the_foxglove_layout_names_only_topics_and_fields_the_run_files_hold(first_run):
    from test_layout import check

    from drogue.run.layout import layout_topics
    from drogue.runfile import read_run

    _, folder, _ = first_run
    layout = json.loads((folder / "foxglove_layout.json").read_text())
    check(layout)
    files = [read_run(folder / "pa1_sample.mcap"), read_run(folder / "diagnosis.mcap")]
    held = {topic: run for run in files for topic in run.topics}
    assert layout_topics(layout) <= set(held) and {"/camera/image", "/diagnose/residuals"} <= layout_topics(layout)
    for config in layout["configById"].values():
        for path in config.get("paths", []):
            topic, name = path["value"].split(".", 1)
            assert name in held[topic].frame(topic).columns, path["value"]


def test_the_report_by_hand_takes_the_stored_diagnosis(first_run, tmp_path):
    _, folder, _ = first_run
    run = str(folder / "pa1_sample.mcap")
    done = CliRunner().invoke(cli, ["report", run, "--diagnosis", str(folder / "diagnosis.mcap"), "-o", str(tmp_path / "r")])
    assert done.exit_code == 0, done.output
    assert "<h2>Diagnosis</h2>" in (tmp_path / "r" / "report.html").read_text()
    bad = CliRunner().invoke(cli, ["report", run, "--diagnosis", run, "-o", str(tmp_path / "s")])
    assert bad.exit_code == 1 and "pa1_sample.mcap: not a diagnosis" in bad.output and not (tmp_path / "s").exists()


def test_the_report_an_analyst_reads_first_in_chromium(first_run):
    """The headline first, in sentences with numbers; the flight and its date; identification's warnings in words;
    headers in words; nothing wider than the window."""
    from playwright.sync_api import sync_playwright

    from conftest import launch_chromium

    out, folder, _ = first_run
    assert _run(out, "--reference", str(SAMPLE.with_suffix(".truth.csv"))).exit_code == 0  # the folder as the first run made it
    with sync_playwright() as p:
        browser = launch_chromium(p)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto((folder / "report" / "report.html").as_uri())
            sections = page.evaluate("Array.from(document.querySelectorAll('body > section')).map(s => s.id)")
            headline = page.inner_text("#headline")
            flight = page.inner_text("header .flight")
            warnings = page.inner_text("#warnings")
            headers = page.evaluate("Array.from(document.querySelectorAll('table.data th, dl.record dt')).map(h => h.innerText)")
            wide = page.evaluate("document.documentElement.scrollWidth > window.innerWidth")
            top = page.evaluate("document.querySelector('#headline').getBoundingClientRect().top")
        finally:
            browser.close()
    assert sections[0] == "headline" and top < 900  # read before anything else, on the first screen
    assert "As given, the model departs from the track by" in headline and "After identification (1 numbers, aero.cmq_factor" in headline
    assert "Verdict: " in headline and "Against the truth (pa1_sample.truth), the tracker is off by 0.0" in headline
    assert flight == "Orion PA-1 crew module under two drogues, test of 6 May 2010"
    assert "identification: " in warnings and "warning(s)" not in headline
    assert headers and not [h for h in headers if "_" in h], [h for h in headers if "_" in h]
    assert not wide


def test_the_reports_pdf_is_one_page_size_and_cuts_nothing(first_run):
    from pypdf import PdfReader

    from drogue.report import build_report
    from drogue.report.pdf import PAGE_IN, figure_page

    out, folder, _ = first_run
    assert _run(out, "--reference", str(SAMPLE.with_suffix(".truth.csv"))).exit_code == 0  # the folder as the first run made it
    pdf = PdfReader(folder / "report" / "report.pdf")
    sizes = {(round(float(p.mediabox.width)), round(float(p.mediabox.height))) for p in pdf.pages}
    assert sizes == {(round(PAGE_IN[0] * 72), round(PAGE_IN[1] * 72))}  # A4 landscape, every page
    text = "\n".join(p.extract_text() for p in pdf.pages)
    assert "…" not in text and "Orion PA-1 crew module under two drogues, test of 6 May 2010" in text
    assert "As given, the model departs from the track by" in text.replace("\n", " ")
    # every axis with its labels, ticks and legend inside its page
    report = build_report(folder / "pa1_sample.mcap", sims=[folder / "sim_given.mcap"], references=[SAMPLE.with_suffix(".truth.csv")])
    for f in report.figures:
        with figure_page(f) as (figure, _, _):
            figure.draw_without_rendering()
            renderer, page = figure._get_renderer(), figure.bbox
            for ax in figure.axes:
                box = ax.get_tightbbox(renderer)
                assert box.x0 >= page.x0 - 1 and box.y0 >= page.y0 - 1 and box.x1 <= page.x1 + 1 and box.y1 <= page.y1 + 1, (f.name, ax.get_ylabel())


def test_the_report_gives_each_meaning_one_colour_and_the_tracker_its_own_scale(first_run):
    from matplotlib.collections import PathCollection, PolyCollection
    from matplotlib.colors import to_hex

    from drogue.diagnose import read_diagnosis
    from drogue.identify import read_identification
    from drogue.report import build_report
    from drogue.report.figures import CHUTE_COLOURS, GIVEN_COLOUR, IDENTIFIED_COLOUR, TRACKED_COLOUR

    _, folder, _ = first_run
    report = build_report(
        folder / "pa1_sample.mcap",
        sims=[folder / "sim_given.mcap", folder / "sim_identified.mcap"],
        references=[SAMPLE.with_suffix(".truth.csv")],
        diagnosis=read_diagnosis(folder / "diagnosis.mcap"),
        identification=read_identification(folder / "identification.json"),
    )
    used: dict[str, set[str]] = {}  # colour -> what it was drawn for
    for f in report.figures:
        for ax in f.figure.axes:
            artists = [(a.get_label(), a.get_color()) for a in ax.get_lines()]
            artists += [(c.get_label(), c.get_facecolor()[0]) for c in ax.collections if isinstance(c, PathCollection) and len(c.get_facecolor())]
            for label, colour in artists:
                if label.startswith("_"):
                    continue
                meaning = next((m for m in ("chute1", "chute2", "sim_given", "sim_identified", "truth") if m in label), None)
                meaning = meaning or {"measured": "tracked", "the scenario as given": "sim_given", "identified": "sim_identified"}.get(label, None)
                if label.startswith("tracked ("):
                    meaning = "tracked"
                if meaning:
                    used.setdefault(to_hex(colour), set()).add(meaning)
    assert all(len(meanings) == 1 for meanings in used.values()), used
    assert used[TRACKED_COLOUR] == {"tracked"} and used[GIVEN_COLOUR] == {"sim_given"} and used[IDENTIFIED_COLOUR] == {"sim_identified"}
    assert {to_hex(c) for c in CHUTE_COLOURS[:2]} <= set(used)
    # the tracker against the truth, at its own scale: the +-2 sigma band visible, the axis a few times the band
    tracker = next(f for f in report.figures if f.name == "tracker_residual").figure.axes[0]
    band = next(c for c in tracker.collections if isinstance(c, PolyCollection) and c.get_label() == "tracked +-2 sigma")
    half_band = float(abs(band.get_paths()[0].vertices[:, 1]).max())
    low, high = tracker.get_ylim()
    assert 0 < half_band and (high - low) < 20 * half_band and any("truth" in line.get_label() for line in tracker.get_lines())


def test_diagnose_keeps_an_identified_start_when_told(first_run):
    """`drogue run`'s diagnosis flies the identified scenario from its identified start: its reference is the
    identified simulation (sim_identified.mcap), not a flight re-matched on the first half second."""
    from drogue.diagnose import read_diagnosis
    from drogue.runfile import read_angle_series

    _, folder, _ = first_run
    table = read_diagnosis(folder / "diagnosis.mcap").residuals()
    flown = read_angle_series(folder / "sim_identified.mcap")
    np.testing.assert_allclose(table.pitch_reference_deg, np.interp(table.bet_s, flown.bet_s, flown.axis("pitch")), atol=0.02)
    bad = CliRunner().invoke(cli, ["diagnose", "--measured", str(folder / "pa1_sample.mcap"), "--keep-start"])
    assert bad.exit_code == 1 and "--keep-start goes with --scenario" in bad.output
