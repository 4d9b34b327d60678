"""The report: every figure and table written, the page opened in a real browser, the numbers checked."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from conftest import launch_chromium
from drogue.angles import AngleSeries
from drogue.cli import cli
from drogue.compare import compare
from drogue.errors import DrogueError
from drogue.report import build_report, write_report
from drogue.runfile import read_angle_series

FIGURES = {"angles_before", "angles_after", "residuals", "tracker_residual", "monte_carlo_1", "tracks_on_frame", "tracking_quality"}
TABLES = {"alignment", "oscillation", "appendix", "sync", "tracking_summary", "attach_correction", "provenance"}


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory, sample_runs) -> Path:
    out = tmp_path_factory.mktemp("report")
    result = CliRunner().invoke(
        cli,
        [
            "report",
            str(sample_runs["run"]),
            "--sim",
            str(sample_runs["sim"]),
            "--sim",
            str(sample_runs["mc"]),
            "--manual",
            str(sample_runs["manual"]),
            "-o",
            str(out),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    (out / "result.json").write_text(result.output)
    return out


def test_every_figure_and_table_is_written_in_every_format(report_dir):
    written = json.loads((report_dir / "result.json").read_text())
    assert {Path(p).name for p in written["files"]["figures"]} == {f"{f}.{ext}" for f in FIGURES for ext in ("png", "svg")}
    assert {Path(p).stem for p in written["files"]["tables"]} == TABLES | {"summary"}
    for name in FIGURES:
        assert (report_dir / "figures" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert b"<svg" in (report_dir / "figures" / f"{name}.svg").read_bytes()[:2000]
    pdf = (report_dir / "report.pdf").read_bytes()
    assert pdf[:5] == b"%PDF-" and len(re.findall(rb"/Type\s*/Page[^s]", pdf)) >= 1 + len(FIGURES) + len(TABLES)
    assert written["status"].startswith("Run file pa1_sample.mcap is complete") and not written["partial"]
    assert not list(report_dir.rglob("*.partial"))  # every file was renamed into place


def test_the_page_stands_alone(report_dir):
    html = (report_dir / "report.html").read_text()
    # nothing fetched from anywhere: the figures are embedded, the links point beside the page
    assert not re.search(r"""(src|href)=["'](https?:|//)""", html)
    assert html.count('src="data:image/png;base64,') == len(FIGURES)
    first = re.search(r"<body>\s*<p[^>]*>([^<]*)</p>", html).group(1)
    assert first.startswith("Run file pa1_sample.mcap is complete: BET 13:00:26.245 to 13:00:28.240, 400 frames")


def test_the_page_loads_in_headless_chromium_with_every_figure_and_table(report_dir):
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    with sync_playwright() as p:
        browser = launch_chromium(p)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto((report_dir / "report.html").as_uri())
            widths = page.evaluate("Array.from(document.images).map(i => i.complete ? i.naturalWidth : 0)")
            tables = page.evaluate("Array.from(document.querySelectorAll('section.table')).map(s => [s.id, s.querySelectorAll('tbody tr').length])")
            status = page.inner_text("#status")
            layout = page.evaluate((Path(__file__).parent / "layout_check.js").read_text())
            page.set_viewport_size({"width": 1000, "height": 900})  # a narrower window, as on a laptop beside a terminal
            narrow = page.evaluate((Path(__file__).parent / "layout_check.js").read_text())
        finally:
            browser.close()
    assert len(widths) == len(FIGURES) and all(w > 0 for w in widths)
    rows = dict(tables)
    assert {f"table-{t}" for t in TABLES} == set(rows) and rows["table-appendix"] == 20 and rows["table-sync"] >= 1
    assert status.startswith("Run file pa1_sample.mcap is complete")
    assert errors == []
    # every text box on the page, the tables' cells included: none overlaps another, none is clipped
    assert layout["boxes"] > 500 and layout["overlaps"] == [] and layout["clipped"] == []
    assert narrow["overlaps"] == [] and narrow["clipped"] == []


def test_the_appendix_holds_every_20th_frame_with_each_columns_extremes_marked(report_dir, sample_runs):
    appendix = pd.read_csv(report_dir / "tables" / "appendix.csv")
    assert appendix.frame.tolist() == list(range(0, 400, 20))
    tracked = read_angle_series(sample_runs["run"])
    np.testing.assert_allclose(appendix["pa1_sample pitch, deg"], tracked.effective_pitch_deg[::20], atol=1e-5)
    # the manual clicks (every 10th frame) appear on every row; the simulation too (same 200 Hz grid, from the same BET)
    assert appendix["manual pitch, deg"].notna().all() and appendix["sim yaw, deg"].notna().all()
    html = (report_dir / "report.html").read_text()
    table = html[html.index('id="table-appendix"') :]
    table = table[: table.index("</table>")]
    # pandas' Styler marks a cell through a CSS rule on its id (rules may list several cells): minimum yellow, maximum green
    column = list(appendix.columns).index("pa1_sample pitch, deg")
    low, high = int(appendix.iloc[:, column].idxmin()), int(appendix.iloc[:, column].idxmax())
    assert re.search(rf"#T_\w+_row{low}_col{column}\b[^{{}}]*\{{\s*background-color: #fff176", table)
    assert re.search(rf"#T_\w+_row{high}_col{column}\b[^{{}}]*\{{\s*background-color: #a5d6a7", table)


def test_the_alignment_table_is_compares_result(report_dir, sample_runs):
    alignment = pd.read_csv(report_dir / "tables" / "alignment.csv")
    expected = compare(read_angle_series(sample_runs["run"]), read_angle_series(sample_runs["manual"], kind="manual"), paired=True)
    row = alignment[(alignment.source == "manual") & (alignment.drogue == "effective") & (alignment.axis == "yaw")].iloc[0]
    assert row.bias_deg == pytest.approx(expected.axes["yaw"].bias_deg, rel=1e-9) and np.isnan(row.lag_s)
    assert row.note == "paired at the reference's own samples" and row.samples == 40
    # the clicks are the truth plus 0.3 deg of noise: the tracked run agrees with them within their noise
    manual = alignment[(alignment.source == "manual") & (alignment.drogue == "effective")]
    assert (manual.bias_deg.abs() < 0.1).all() and (manual.rms_after_deg < 0.4).all()
    sim = alignment[(alignment.source == "sim") & (alignment.drogue == "effective")]
    assert sim.lag_s.notna().all() and (sim.note.isna() | (sim.note == "")).all()  # a dense simulation carries a lag
    assert set(alignment.source) == {"sim", "mc", "manual"}
    provenance = pd.read_csv(report_dir / "tables" / "provenance.csv")
    assert provenance.input.tolist() == ["pa1_sample", "sim", "mc", "manual"] and provenance.sha256.str.len().eq(64).all()
    sync = pd.read_csv(report_dir / "tables" / "sync.csv")
    assert sync.correspondence.iloc[0] == "BET=film+11:20:54.890"
    correction = pd.read_csv(report_dir / "tables" / "attach_correction.csv")
    assert (correction.mean_deg > 0.1).all()  # the paper's limitation 3, measured


def test_a_partial_run_says_so_on_the_first_line(tmp_path, sample_runs):
    report = build_report(sample_runs["cut"], [sample_runs["sim"]])
    assert report.partial and report.status_line.startswith("PARTIAL RUN FILE: cut.mcap is partial (interrupted by the user)")
    written = write_report(report, tmp_path)
    html = Path(written["html"][0]).read_text()
    assert re.search(r"<body>\s*<p id=\"status\" class=\"status partial\">PARTIAL RUN FILE", html)
    assert "150 frames" in report.status_line


def test_bad_inputs_are_one_line_errors(tmp_path, sample_runs):
    with pytest.raises(DrogueError, match=r"sim.mcap: not a tracked run"):
        build_report(sample_runs["sim"])
    later = tmp_path / "later.csv"
    pd.DataFrame({"time_s": 46900.0 + np.arange(10) * 0.1, "pitch_deg": 20.0, "yaw_deg": 0.0}).to_csv(later, index=False)
    result = CliRunner().invoke(cli, ["report", str(sample_runs["run"]), "--reference", str(later), "-o", str(tmp_path / "r")])
    assert result.exit_code == 1 and "do not overlap in time" in result.output and "13:01:40.000..13:01:40.900" in result.output
    assert not (tmp_path / "r" / "report.html").exists()


def test_a_diagnosis_adds_its_section(tmp_path, sample_runs, camera, vehicle):
    from drogue.diagnose import diagnose

    # the clicks carry 0.3 deg of scatter about the truth; read 0.5 deg low in pitch as well, a bias to find
    manual = read_angle_series(sample_runs["manual"], kind="manual")
    manual = AngleSeries(
        manual.bet_s,
        manual.pitch_deg - 0.5,
        manual.yaw_deg,
        manual.chute_names,
        manual.source,
        manual.effective_pitch_deg - 0.5,
        manual.effective_yaw_deg,
        "manual",
    )
    diagnosis = diagnose(read_angle_series(sample_runs["run"]), manual, camera, vehicle)
    report = build_report(sample_runs["run"], references=[sample_runs["manual"]], diagnosis=diagnosis)
    assert {"gap_map", "diagnosis_overlay"} <= {f.name for f in report.figures}
    assert {"effects", "selected", "verdict"} <= {t.name for t in report.tables} and report.diagnosis[0] == diagnosis.verdict
    verdict = next(t for t in report.tables if t.name == "verdict").frame
    assert list(verdict.effect) == ["angle_bias"] and "offset the reference by +0.5" in verdict["what to do"][0]
    # the clicks' 0.3 deg scatter leaves a camera rotation within the noise of the bias: both listed, the fewer
    # parameters first, with what would tell them apart
    alternatives = next(t for t in report.tables if t.name == "alternatives").frame
    assert list(alternatives.effects)[:2] == ["angle_bias", "camera_misalignment"] and "second camera" in alternatives["told apart by"][1]
    html = Path(write_report(report, tmp_path)["html"][0]).read_text()
    assert 'id="diagnosis"' in html and diagnosis.verdict[:40].replace("'", "&#39;") in html
    # stored and read back (`diagnose --out`, a run's reused stage), the same section to the number
    from drogue.diagnose import read_diagnosis, write_diagnosis
    from drogue.runfile import provenance

    write_diagnosis(tmp_path / "diagnosis.mcap", diagnosis, provenance())
    stored = build_report(sample_runs["run"], references=[sample_runs["manual"]], diagnosis=read_diagnosis(tmp_path / "diagnosis.mcap"))
    assert stored.diagnosis == report.diagnosis and [f.name for f in stored.figures] == [f.name for f in report.figures]
    for a, b in zip(report.tables, stored.tables, strict=True):
        pd.testing.assert_frame_equal(a.frame, b.frame, check_dtype=False)


def test_the_bundled_samples_5_s_report_a_period_and_damping_and_2_s_say_why_not(report_dir, sample_runs):
    """The tests' sample (the bundled film's first 2 s, 1-2 extrema per axis): no period or damping, the note says why.
    The bundled film's 5 s (two and a half oscillations, its truth here: the tracker follows it to 0.1 px) report both."""
    from conftest import BUNDLED_SAMPLE
    from drogue.signal import fit_oscillation

    table = pd.read_csv(report_dir / "tables" / "oscillation.csv")
    short = table[table.extrema < 3]
    assert len(short) >= 4 and short.period_s.isna().all() and short.damping_ratio.isna().all()
    assert short.note.str.match(r"rests on \d extrema \(fewer than 3: less than a whole cycle\): not reported").all()
    whole = read_angle_series(BUNDLED_SAMPLE.with_suffix(".truth.csv"))
    for axis in ("pitch", "yaw"):
        fit = fit_oscillation(whole.bet_s, whole.axis(axis))
        assert fit.reported and fit.extrema >= 4 and 2.0 < fit.period_s < 3.0 and 0 < fit.damping_ratio < 0.3, (axis, fit)


def test_captions_name_only_the_sources_given_and_aligned_sources_stay_in_their_span(tmp_path, sample_runs):
    from drogue.report import build_report

    alone = build_report(sample_runs["run"], [sample_runs["sim"]])
    before = next(f for f in alone.figures if f.name == "angles_before")
    assert "tracked and simulated" in before.caption and "clicked" not in before.caption
    clicked = build_report(sample_runs["run"], [sample_runs["sim"]], manual=sample_runs["manual"])
    assert "tracked, simulated and clicked" in next(f for f in clicked.figures if f.name == "angles_before").caption
    after = next(f for f in alone.figures if f.name == "angles_after")
    tracked = read_angle_series(sample_runs["run"])
    for ax in after.figure.axes[:2]:
        for line in ax.get_lines():  # every line, the aligned simulation's too, lies within the tracked span
            x = np.asarray(line.get_xdata(), float)
            assert x.min() >= tracked.bet_s[0] - 1e-6 and x.max() <= tracked.bet_s[-1] + 1e-6


def test_the_report_opens_on_its_summary_and_draws_what_an_analyst_reads(sample_runs):
    """The summary first (page and PDF), the residual against BET over the tracked sigma band, the truth when given,
    the tracks one colour per chute over a named frame."""
    from matplotlib.collections import PathCollection, PolyCollection

    from conftest import SAMPLE
    from drogue.report import build_report
    from drogue.report.pdf import front_pages

    truth = SAMPLE.with_suffix(".truth.csv")
    report = build_report(sample_runs["run"], [sample_runs["sim"]], references=[truth])
    summary = report.summary.frame
    sim = summary[(summary.source == "sim") & (summary.axis == "pitch")].iloc[0]
    expected = compare(read_angle_series(sample_runs["run"]), read_angle_series(sample_runs["sim"])).axes["pitch"]
    assert sim.bias_deg == pytest.approx(expected.bias_deg, rel=1e-9) and sim.lag_s == pytest.approx(expected.lag_s, rel=1e-9)
    assert sim.rms_after_deg == pytest.approx(expected.rms_after_deg, rel=1e-9)
    # the truth, drawn: the tracked run agrees with it to hundredths of a degree, and the summary says so
    assert summary[summary.source == "pa1_sample.truth"].rms_after_deg.max() < 0.02
    figures = {f.name: f for f in report.figures}
    before = figures["angles_before"].figure.axes[0]
    assert any(line.get_linestyle() == "--" and "truth" in line.get_label() for line in before.get_lines())
    assert any(isinstance(c, PolyCollection) and "+-2 sigma" in c.get_label() for c in before.collections)
    # the residual figure: tracked minus the aligned simulation, as compare's aligned table gives it
    residual = figures["residuals"].figure.axes[0]
    drawn = next(line for line in residual.get_lines() if line.get_label().startswith("simulated"))
    table = compare(read_angle_series(sample_runs["run"]), read_angle_series(sample_runs["sim"])).aligned_table()
    np.testing.assert_allclose(np.asarray(drawn.get_ydata(), float), table.pitch_residual_after_deg, equal_nan=True)
    assert any(isinstance(c, PolyCollection) and c.get_label() == "tracked +-2 sigma" for c in residual.collections)
    # the tracks: one colour per chute, the frame underneath named
    ax = figures["tracks_on_frame"].figure.axes[0]
    colours = {tuple(np.round(c.get_facecolor()[0], 3)) for c in ax.collections if isinstance(c, PathCollection)}
    assert len(colours) == 2
    assert any(t.get_text().startswith("underneath: frame ") for t in ax.get_legend().get_texts())
    assert "on frame " in figures["tracks_on_frame"].caption
    # the PDF's first page carries the summary
    texts = [t.get_text() for page in front_pages(report) for t in page.texts]
    assert texts[0].startswith("Run file pa1_sample.mcap is complete") and "Summary" in texts
    assert any(f"{expected.bias_deg:+.3f} ± {expected.bias_sigma_deg:.3f}" in t for t in texts)


def test_pdf_pages_keep_their_titles_clear_of_the_figures_and_the_provenance_whole(sample_runs):
    from drogue.report import build_report
    from drogue.report.pdf import figure_page, record_pages

    report = build_report(sample_runs["run"], [sample_runs["sim"], sample_runs["mc"]], manual=sample_runs["manual"])
    for f in report.figures:
        with figure_page(f) as (figure, title, caption):
            figure.draw_without_rendering()
            renderer = figure._get_renderer()
            page = figure.bbox
            heading, text = title.get_window_extent(renderer), caption.get_window_extent(renderer)
            assert page.contains(heading.x0, heading.y0) and page.contains(heading.x1, heading.y1), f.name
            assert text.x1 <= page.x1 + 1 and text.y0 >= page.y0 - 1, f.name  # the caption wraps within the page
            for ax in figure.axes:
                box = ax.get_tightbbox(renderer)  # the axes with its title, labels and legend
                assert not box.overlaps(heading) and not box.overlaps(text), (f.name, ax.get_title())
    provenance = next(t for t in report.tables if t.name == "provenance")
    lines = [t.get_text() for page in record_pages(provenance) for t in page.texts]
    assert max(len(line) for line in lines) <= 140
    for sha in provenance.frame.sha256:  # whole, on one line
        assert any(sha in line for line in lines)
    for command in provenance.frame.command_line:  # whole, though wrapped
        assert command.replace(" ", "") in "".join(lines).replace(" ", "")


def test_a_figure_and_its_sigma_are_shown_to_the_sigmas_two_significant_digits():
    from drogue.report.tables import plus_minus

    assert plus_minus(2.9e-5, 2.1e-5, 4) == "+0.000029 ± 0.000021"  # not +0.0000 ± 0.0000
    assert plus_minus(0.1234, 0.05, 3) == "+0.123 ± 0.050"  # never fewer decimals than asked
    assert plus_minus(-1.23456, 0.0123, 2) == "-1.235 ± 0.012"
    assert plus_minus(1.0, float("nan"), 2) == "+1.00" and plus_minus(float("nan"), 0.1) == ""
