"""Correcting a track by hand on the verify page (``drogue verify --fix``): the stretches, a vent dragged in Chromium,
the marks saved, the run re-tracked from them."""

from __future__ import annotations

import json
import shutil
import urllib.error
import urllib.request

import numpy as np
import pytest

from conftest import launch_chromium, start_verify_server
from drogue.runfile import read_run
from drogue.runfile.reader import vent_track
from drogue.tracking.correction.marks import read_marks
from drogue.tracking.status import Status
from drogue.verify.fix import stretches


def test_a_mark_far_from_the_tracker_is_a_stretch_to_look_at():
    from drogue.verify.fix import far_marks

    corrections = [
        {"mark": {"frame": 120, "chute": "chute1"}, "sigmas": 12.4, "far": True},
        {"mark": {"frame": 40, "chute": "chute2"}, "sigmas": 0.8, "far": False},
        {"mark": {"frame": 7, "chute": "chute2"}, "sigmas": None, "far": True},
    ]
    found = [(s.chute, s.first, s.last, s.kind) for s in far_marks(corrections)]
    assert found == [
        ("chute1", 120, 120, "mark far from the tracker (12 sigma)"),
        ("chute2", 7, 7, "mark far from the tracker (where the tracker had no vent)"),
    ]


def test_stretches_are_the_lost_and_the_uncertain_runs_of_frames():
    status = np.array([0, 0, 2, 2, 0, 1, 0, 0, 0, 0, 0, 0, 0, 4, 0, 0, 0])
    sigma = np.array([0.2, 0.2, np.nan, np.nan, 0.2, np.nan, 0.2, 0.2, 0.2, 0.2, 1.5, 1.6, 1.1, 0.5, 0.2, 0.2, 1.2])
    fb = np.full(17, np.nan)
    found = [(s.first, s.last, s.kind) for s in stretches("chute1", status, sigma, fb)]
    # gaps of under 3 frames joined; a mark is no doubt, nor a lone uncertain frame (16)
    assert found == [(2, 5, "lost"), (10, 12, "low confidence")]
    fb[6:9] = 2.5  # the backward pass disagreeing counts too
    assert (6, 12, "low confidence") in [(s.first, s.last, s.kind) for s in stretches("chute1", status, sigma, fb)]


def test_a_vent_dragged_on_the_page_is_saved_as_a_mark_and_the_run_retracked_from_it(tmp_path, wrong_start):
    from playwright.sync_api import sync_playwright

    film, truth, earlier, _ = wrong_start
    run = tmp_path / "pa1.mcap"
    shutil.copy(earlier, run)
    process, url = start_verify_server(film, run, "--fix")
    errors: list[str] = []
    try:
        base = url.partition("?")[0]
        forged = urllib.request.Request(base + "api/retrack", data=b"{}", headers={"Content-Type": "application/json"}, method="POST")
        with pytest.raises(urllib.error.HTTPError) as refused:  # no token: refused before anything runs
            urllib.request.urlopen(forged)
        assert refused.value.code == 403
        with sync_playwright() as p:
            browser = launch_chromium(p)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            page.wait_for_selector("body[data-ready='1']")
            assert page.evaluate("document.body.classList.contains('fix')") and page.is_visible("#retrack") and not page.is_visible("#finish")
            # it opens on the first stretch to look at: where the tracker lost the fabric it had taken for the vent
            assert "chute1 lost: frames 48" in page.inner_text("#stretches")
            first = page.inner_text("#stretches li").split("frames ")[1].split("\u2013")[0]
            assert f"frame {first} of 79" in page.inner_text("#frame-label")
            page.keyboard.press("g")
            page.keyboard.type("0")
            page.keyboard.press("Enter")
            page.wait_for_function("() => document.getElementById('frame-label').textContent.includes('frame 0 ')")
            assert "tracker: tracked" in page.inner_text("#status")
            # the tracker's chute1 point, 40 px off the vent, dragged onto the vent (in the undistorted view)
            tracked = vent_track(read_run(run), "chute1").iloc[0]
            x0, y0 = page.evaluate(f"window.imageToClient({tracked.u_ideal_px}, {tracked.v_ideal_px})")
            target_u, target_v = truth.chute1_u_ideal_px[0], truth.chute1_v_ideal_px[0]
            x1, y1 = (round(c) for c in page.evaluate(f"window.imageToClient({target_u}, {target_v})"))
            page.mouse.move(x0, y0)
            page.mouse.down()
            page.mouse.move((x0 + x1) / 2, (y0 + y1) / 2)
            page.mouse.move(x1, y1)
            page.mouse.up()
            page.wait_for_function("() => document.getElementById('message').textContent.includes('saved: 1 marks')")
            (mark,) = read_marks(run.with_name("pa1.marks.csv"), ("chute1", "chute2"))
            film_u, film_v = truth.chute1_u_px[0] + truth.weave_dx_px[0], truth.chute1_v_px[0] + truth.weave_dy_px[0]
            # the drop lands on a whole CSS pixel: within half of one each way, in image pixels at the page's scale
            a, b = (
                page.evaluate(f"window.imageToClient({target_u}, {target_v})"),
                page.evaluate(f"window.imageToClient({target_u + 100}, {target_v})"),
            )
            image_px_per_css_px = 100 / np.hypot(b[0] - a[0], b[1] - a[1])
            assert (mark.frame, mark.chute) == (0, "chute1") and np.hypot(mark.u_px - film_u, mark.v_px - film_v) < 0.75 * image_px_per_css_px
            assert "your mark" in page.inner_text("#status")
            page.click("#retrack")
            page.wait_for_function("() => document.getElementById('message').textContent.includes('re-tracked')", timeout=60_000)
            assert "far from the tracker: chute1 frame 0" in page.inner_text("#message")
            # and the mark is among the stretches to look at (a correction and a mistaken mark look alike to the tracker)
            assert "chute1 mark far from the tracker (" in page.inner_text("#stretches") and "frames 0\u20130 (1)" in page.inner_text("#stretches")
            page.keyboard.press("F")  # 10 frames on: the corrected track, on the vent
            page.wait_for_function("() => document.getElementById('frame-label').textContent.includes('frame 10 ')")
            assert "tracker: tracked" in page.inner_text("#status")
            browser.close()
        corrected = vent_track(read_run(run), "chute1")
        assert int(corrected.status[0]) == Status.MARKED
        error = np.hypot(
            corrected.u_px.astype(float) - truth.chute1_u_px - truth.weave_dx_px, corrected.v_px.astype(float) - truth.chute1_v_px - truth.weave_dy_px
        )
        assert np.median(error[1:]) < 0.3  # from 40 px off to on the vent (the mark itself within a CSS pixel)
        assert json.loads(read_run(run).metadata["provenance"]["marks"])[0]["chute"] == "chute1"
    finally:
        process.kill()
        process.wait(timeout=10)
    assert errors == []
