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
from drogue.analysis.compare import compare
from drogue.analysis.report import build_report, write_report
from drogue.cli import cli
from drogue.errors import DrogueError
from drogue.runfile import read_angle_series

FIGURES = {"angles_before", "angles_after", "monte_carlo_1", "tracks_on_frame", "tracking_quality"}
TABLES = {"alignment", "oscillation", "appendix", "sync", "tracking_summary", "attach_correction", "provenance"}


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory, sample_runs) -> Path:
    out = tmp_path_factory.mktemp("report")
    result = CliRunner().invoke(cli, ["report", str(sample_runs["run"]), "--sim", str(sample_runs["sim"]), "--sim", str(sample_runs["mc"]),
                                      "--manual", str(sample_runs["manual"]), "-o", str(out), "--json"])  # fmt: skip
    assert result.exit_code == 0, result.output
    (out / "result.json").write_text(result.output)
    return out


def test_every_figure_and_table_is_written_in_every_format(report_dir):
    written = json.loads((report_dir / "result.json").read_text())
    assert {Path(p).name for p in written["files"]["figures"]} == {f"{f}.{ext}" for f in FIGURES for ext in ("png", "svg")}
    assert {Path(p).stem for p in written["files"]["tables"]} == TABLES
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
            page.screenshot(path=str(report_dir / "screenshot.png"), full_page=True)
        finally:
            browser.close()
    assert len(widths) == len(FIGURES) and all(w > 0 for w in widths)
    rows = dict(tables)
    assert {f"table-{t}" for t in TABLES} == set(rows) and rows["table-appendix"] == 20 and rows["table-sync"] >= 1
    assert status.startswith("Run file pa1_sample.mcap is complete")
    assert errors == []
    assert (report_dir / "screenshot.png").stat().st_size > 10_000


def test_the_appendix_holds_every_20th_frame_with_each_columns_extremes_marked(report_dir, sample_runs):
    appendix = pd.read_csv(report_dir / "tables" / "appendix.csv")
    assert appendix.frame.tolist() == list(range(0, 400, 20))
    tracked = read_angle_series(sample_runs["run"])
    np.testing.assert_allclose(appendix["pa1_sample pitch, deg"], tracked.effective_pitch_deg[::20], atol=1e-5)
    # the manual clicks (every 10th frame) appear on every row; the simulation too (same 200 Hz grid, from the same BET)
    assert appendix["manual pitch, deg"].notna().all() and appendix["sim yaw, deg"].notna().all()
    html = (report_dir / "report.html").read_text()
    table = html[html.index('id="table-appendix"'):]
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
    from drogue.analysis.diagnose import diagnose

    diagnosis = diagnose(read_angle_series(sample_runs["run"]), read_angle_series(sample_runs["manual"], kind="manual"), camera, vehicle)
    report = build_report(sample_runs["run"], references=[sample_runs["manual"]], diagnosis=diagnosis)
    assert {"gap_map", "diagnosis_overlay"} <= {f.name for f in report.figures}
    assert {"effects", "selected"} <= {t.name for t in report.tables} and report.diagnosis[0] == diagnosis.verdict
    html = Path(write_report(report, tmp_path)["html"][0]).read_text()
    assert 'id="diagnosis"' in html and diagnosis.verdict[:40].replace("'", "&#39;") in html


def test_no_period_or_damping_from_less_than_two_cycles(report_dir, sample_runs):
    """The tracked span (2 s of a 2.1-2.6 s oscillation) holds 1-2 extrema per axis: no figure is reported, the note says why."""
    table = pd.read_csv(report_dir / "tables" / "oscillation.csv")
    short = table[table.extrema < 3]
    assert len(short) >= 4 and short.period_s.isna().all() and short.damping_ratio.isna().all()
    assert short.note.str.match(r"rests on \d extrema \(fewer than 3: less than a whole cycle\): not reported").all()
    # the simulation's own 3.75 s hold enough: simulate's figure, which the report would then show
    from drogue.analysis.oscillation import fit_oscillation

    sim = read_angle_series(sample_runs["sim"])
    whole = fit_oscillation(sim.bet_s, sim.effective_yaw_deg)
    assert whole.reported and 2.0 < whole.period_s < 3.0


def test_captions_name_only_the_sources_given_and_aligned_sources_stay_in_their_span(tmp_path, sample_runs):
    from drogue.analysis.report import build_report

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
