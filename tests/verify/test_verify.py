"""Manual verification: the journal, the two manual methods, the review, and the page in a real browser."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from conftest import SAMPLE, launch_chromium, start_verify_server
from drogue.cli import cli
from drogue.errors import DrogueError
from drogue.runfile import read_angle_series, read_run
from drogue.verify.manual import paper_method_angles, rim_diameter_px
from drogue.verify.review import Review
from drogue.verify.session import Journal, replay

TRUTH = pd.read_csv(SAMPLE.with_suffix(".truth.csv"))


@pytest.fixture()
def run_copy(tmp_path, sample_runs) -> Path:
    """A copy of the sample's tracked run (verify rewrites it with its manual topics)."""
    target = tmp_path / "pa1_sample.mcap"
    shutil.copy(sample_runs["run"], target)
    return target


def test_the_journal_replays_undo_and_survives_a_torn_last_line(tmp_path):
    path = tmp_path / "j.jsonl"
    journal = Journal(path)
    for event in (
        {"frame": 0, "chute": "chute1", "kind": "vent", "u_px": 10.0, "v_px": 20.0, "view": "raw"},
        {"frame": 0, "chute": "chute1", "kind": "vent", "u_px": 11.0, "v_px": 21.0, "view": "raw"},
        {"frame": 0, "chute": "chute2", "kind": "not_visible"},
        {"frame": 0, "kind": "undo"},
    ):
        journal.append(event)
    state = replay(Journal(path).events, ("chute1", "chute2"))[0]
    assert state["chute1"].vent == (11.0, 21.0, "raw") and not state["chute2"].not_visible  # the undo took back the last one
    with open(path, "ab") as f:
        f.write(b'{"frame": 0, "chute": "chu')  # a crash mid-write
    assert len(Journal(path).events) == 4
    path.write_text(path.read_text().replace('"kind": "not_visible"', "garbage", 1))
    with pytest.raises(DrogueError, match="line 3 is not a click event"):
        Journal(path)


def test_the_papers_manual_method_and_the_rim_diameter(camera, vehicle):
    # three points on a circle of diameter 100 px give it back exactly
    angles = np.radians([10, 130, 250])
    assert rim_diameter_px(np.column_stack([500 + 50 * np.cos(angles), 300 + 50 * np.sin(angles)])) == pytest.approx(100.0)
    # a vent 200 px right of the principal point (the pitch plane), at a scale of D_full / D_frame metres per pixel:
    # Z = 200 SF, T = Z, theta = asin(T / R), X = R cos(theta), phi = atan(Z / X) (the paper's equations 13-18)
    d_frame = 120.0
    vents = np.array([[[camera.cx_px + 200.0, camera.cy_px]], [[camera.cx_px + 200.0, camera.cy_px]]])
    pitch, yaw = paper_method_angles(camera, vehicle, vents, np.array([[d_frame], [d_frame]]))
    sf = vehicle.chutes[0].inflated_diameter_m / d_frame
    R = vehicle.chutes[0].trailing_distance_m
    Z = 200 * sf
    assert pitch[0] == pytest.approx(math.degrees(math.atan(Z / (R * math.cos(math.asin(Z / R))))), abs=1e-9)
    assert yaw[0] == pytest.approx(0.0, abs=1e-9)
    up = np.array([[[camera.cx_px, camera.cy_px - 150.0]]] * 2)  # image up is +yaw with the PA-1 mounting
    assert paper_method_angles(camera, vehicle, up, np.array([[d_frame], [d_frame]]))[1][0] > 0


def test_a_film_and_a_run_that_do_not_belong_together_are_refused(tmp_path, run_copy, camera, vehicle):
    other = tmp_path / "other.mov"
    other.write_bytes(SAMPLE.read_bytes()[:-1000] + bytes(1000))
    with pytest.raises(DrogueError, match="is not the film .* was tracked from"):
        Review(other, run_copy, camera, vehicle)


def test_clicks_from_a_csv_go_into_the_run_files_manual_topics(tmp_path, run_copy, camera, vehicle):
    frames = list(range(0, len(TRUTH), 10))
    rows = []
    rng = np.random.default_rng(2)
    for f in frames:
        for c in ("chute1", "chute2"):
            u, v = TRUTH.loc[f, f"{c}_u_ideal_px"], TRUTH.loc[f, f"{c}_v_ideal_px"]
            rows.append({"frame": f, "chute": c, "u_px": u + rng.normal(0, 0.3), "v_px": v + rng.normal(0, 0.3)})
            d = TRUTH.loc[f, f"{c}_diameter_px"]
            rows += [
                {
                    "frame": f,
                    "chute": c,
                    "kind": "rim",
                    "u_px": TRUTH.loc[f, f"{c}_u_px"] + d / 2 * math.cos(a),
                    "v_px": TRUTH.loc[f, f"{c}_v_px"] + d / 2 * math.sin(a),
                    "view": "raw",
                }
                for a in (0.3, 2.4, 4.5)
            ]
    clicks = tmp_path / "clicks.csv"
    pd.DataFrame(rows).to_csv(clicks, index=False)
    result = CliRunner().invoke(cli, ["verify", str(SAMPLE), "--run", str(run_copy), "--clicks", str(clicks), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    effective = {a["axis"]: a for a in data["agreement"] if a["chute"] == "effective"}
    # the clicks are the truth plus 0.3 px: the tracker (0.08 px) agrees with them to a few hundredths of a degree
    assert effective["pitch"]["samples"] == len(frames) and effective["pitch"]["rms_deg"] < 0.04 and abs(effective["yaw"]["bias_deg"]) < 0.01
    assert effective["pitch"]["limits_of_agreement_deg"][0] < 0 < effective["pitch"]["limits_of_agreement_deg"][1]
    run = read_run(run_copy)
    assert run.status == "complete" and {"/manual/chute1", "/manual/angles", "/track/chute1", "/camera/image"} <= set(run.topics)
    manual = read_angle_series(run_copy, topic="/manual/angles", kind="manual")
    truth_pitch = TRUTH.pitch_deg.to_numpy()[frames]
    assert np.sqrt(np.mean((manual.effective_pitch_deg - truth_pitch) ** 2)) < 0.04
    # the paper's method, with no lens and no camera offset, is degrees off: what the two methods' difference shows
    assert abs(data["methods_difference"][0]["rms_deg"]) > 0.5
    assert set(data["where"]["image_radius_spearman"]) == {"pitch", "yaw"}
    # the report takes the run file's manual topics, and shows the agreement
    from drogue.report import build_report

    report = build_report(run_copy, manual=run_copy)
    assert "manual_agreement" in {t.name for t in report.tables} and any(s.role == "manual" for s in report.sources)
    # the report pairs the clicks with the track at their frames: verify's own figures (its bias is manual - tracker)
    clicked = next(s for s in report.sources if s.role == "manual").comparison
    for axis in ("pitch", "yaw"):
        assert clicked.axes[axis].bias_deg == pytest.approx(-effective[axis]["bias_deg"], abs=1e-9)
        assert clicked.axes[axis].samples == effective[axis]["samples"] and not clicked.axes[axis].lag_fitted
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,chute,u_px,v_px\n0,chute1,5000,10\n")
    result = CliRunner().invoke(cli, ["verify", str(SAMPLE), "--run", str(run_copy), "--clicks", str(bad)])
    assert result.exit_code == 1 and "row 1: frame 0: the click (5000.0, 10.0) is outside the 1920x1080 image" in result.output


def _at(url: str, path: str) -> str:
    """``path`` on the page's server, with the session's token from the URL the command printed."""
    base, _, query = url.partition("?")
    return f"{base}{path}?{query}"


def _start_server(film: Path, run: Path, *extra: str) -> tuple[subprocess.Popen, str]:
    process, url = start_verify_server(film, run, "--every", "100", *extra)
    for _ in range(100):  # the URL is printed before the frames are decoded
        try:
            urllib.request.urlopen(_at(url, "frames/0.jpg")).read()
            return process, url
        except urllib.error.URLError:
            time.sleep(0.1)
        except urllib.error.HTTPError:
            time.sleep(0.1)
    process.kill()
    raise AssertionError("the server never served a frame")


def _frame(url: str, frame: int) -> dict:
    return json.loads(urllib.request.urlopen(_at(url, f"api/frame/{frame}")).read())


def test_clicks_in_the_browser_are_stored_as_clicked_and_survive_kill_9(tmp_path, run_copy, camera):
    from playwright.sync_api import sync_playwright

    process, url = _start_server(SAMPLE, run_copy)
    errors: list[str] = []
    questions: list[str] = []
    try:
        second = subprocess.run(
            [sys.executable, "-m", "drogue.cli", "verify", str(SAMPLE), "--run", str(run_copy), "--every", "100"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert second.returncode == 1 and "a verify server already holds this session" in second.stderr
        with sync_playwright() as p:
            browser = launch_chromium(p)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.goto(url)
            page.wait_for_selector("body[data-ready='1']")
            assert "nudge" in page.inner_text("#keys") and page.inner_text("#status").count("not marked") == 2
            expected = {}
            for chute in ("chute1", "chute2"):
                u, v = TRUTH.loc[0, f"{chute}_u_ideal_px"], TRUTH.loc[0, f"{chute}_v_ideal_px"]
                x, y = page.evaluate(f"window.imageToClient({u}, {v})")
                page.mouse.move(x, y)
                page.mouse.wheel(0, -500)  # zoom in about the vent
                page.wait_for_timeout(100)
                x, y = (round(c) for c in page.evaluate(f"window.imageToClient({u}, {v})"))  # a whole CSS pixel, as a mouse gives
                view = page.evaluate("window.drogueView()")
                box = page.locator("#canvas").bounding_box()
                # the pixel the page must store: the display's scale and offset undone (pixel centres at integers)
                expected[chute] = ((x - box["x"] - view["ox"]) / view["scale"] - 0.5, (y - box["y"] - view["oy"]) / view["scale"] - 0.5)
                page.mouse.click(x, y)
                page.wait_for_timeout(200)
                page.keyboard.press("0")  # fit the frame again
            blind = _frame(url, 0)
            for chute, (u, v) in expected.items():
                vent = blind["chutes"][chute]["vent"]
                assert vent["clicked_view"] == "undistorted"
                assert vent["u_ideal_px"] == pytest.approx(u, abs=1e-6) and vent["v_ideal_px"] == pytest.approx(v, abs=1e-6)
                assert blind["chutes"][chute]["difference_px"] < 1.0  # the tracker, shown now the frame is marked
            assert "tracker" in page.inner_text("#status")
            assert page.eval_on_selector("#chute", "e => e.value") == "1"  # the last click was chute2's
            page.keyboard.press("f")  # the next frame: not marked, so the tracker stays hidden there
            page.wait_for_timeout(300)
            assert "tracker" not in json.dumps(_frame(url, 100)) and "frame 100" in page.inner_text("#frame-label")
            # the selector is back on the first chute not yet marked, and the user's own marks of frame 0 show which is which
            assert page.eval_on_selector("#chute", "e => e.value") == "0"
            previous = _frame(url, 100)["previous"]
            assert {c: p["frame"] for c, p in previous.items()} == {"chute1": 0, "chute2": 0}
            assert previous["chute1"]["u_ideal_px"] == pytest.approx(expected["chute1"][0], abs=1e-6)
            # the loupe gives film pixels in the undistorted view, as the status panel does, by drogue's own lens model
            from drogue.camera import undistorted_pixels_to_pixels

            u, v = 1234.0, 321.0
            x, y = (round(c) for c in page.evaluate(f"window.imageToClient({u}, {v})"))  # a whole CSS pixel, as a mouse gives
            page.mouse.move(x, y)
            page.wait_for_timeout(100)
            shown = [float(c) for c in page.eval_on_selector("#loupe", "e => e.dataset.filmPx").split(",")]
            ideal = page.evaluate(
                "(() => { const r = document.getElementById('canvas').getBoundingClientRect();"
                f" const s = window.drogueView(); return [({x} - r.left - s.ox) / s.scale - 0.5,"
                f" ({y} - r.top - s.oy) / s.scale - 0.5]; }})()"
            )
            np.testing.assert_allclose(shown, undistorted_pixels_to_pixels(camera, np.array(ideal)), atol=1e-6)

            # the loupe keeps out of the cursor's way: in the corner opposite its quadrant (the top-right one here), then
            # back at the top right for a cursor at the bottom left
            def loupe_at() -> tuple[str, dict]:
                return page.eval_on_selector("#loupe", "e => e.dataset.corner"), page.locator("#loupe").bounding_box()

            corner, loupe_box = loupe_at()
            assert corner == "bottom-left" and not (loupe_box["x"] <= x <= loupe_box["x"] + loupe_box["width"])
            box_stage = page.locator("#canvas").bounding_box()
            assert loupe_box["y"] > box_stage["y"] + box_stage["height"] / 2 and loupe_box["x"] < box_stage["x"] + box_stage["width"] / 2
            page.mouse.move(box_stage["x"] + 40, box_stage["y"] + box_stage["height"] - 40)
            page.wait_for_timeout(100)
            corner, loupe_box = loupe_at()
            assert corner == "top-right" and loupe_box["x"] > box_stage["x"] + box_stage["width"] / 2
            # finish with frames unmarked asks first: declined, nothing written; accepted, written, and said how many
            page.once("dialog", lambda d: (questions.append(d.message), d.dismiss()))
            page.click("#finish")
            page.wait_for_timeout(300)
            assert questions == ["1 of 4 frames marked: write them into the run file now?"]
            assert "Not written: 1 of 4 frames marked." in page.inner_text("#message") and "/manual/angles" not in read_run(run_copy).topics
            page.once("dialog", lambda d: d.accept())
            page.click("#finish")
            page.wait_for_function("() => document.getElementById('message').textContent.includes('written into')")
            assert "1 of 4 frames marked, written into" in page.inner_text("#message") and "/manual/angles" in read_run(run_copy).topics
            page.keyboard.press("0")
            page.mouse.click(box["x"] + 3, box["y"] + box["height"] - 3)  # outside the image (the letterbox below it)
            page.wait_for_timeout(300)
            assert "outside the 1920x1080 image" in page.inner_text("#message")
            browser.close()
        os.kill(process.pid, signal.SIGKILL)  # no goodbye
        process.wait(timeout=10)
        process, url = _start_server(SAMPLE, run_copy)  # the kernel released the dead server's lock
        session = json.loads(urllib.request.urlopen(_at(url, "api/session")).read())
        assert session["resume_frame"] == 100 and session["clicked"] == [0]
        again = _frame(url, 0)
        for chute, (u, _) in expected.items():
            assert again["chutes"][chute]["vent"]["u_ideal_px"] == pytest.approx(u, abs=1e-6)
    finally:
        process.kill()
        process.wait(timeout=10)
    # the browser logs the refused click's 400 answer; nothing else
    assert [e for e in errors if "400 (Bad Request)" not in e] == [] and len(errors) == 1


def test_start_mode_prints_the_init_for_track(tmp_path, run_copy):
    film = tmp_path / SAMPLE.name  # the .init file is written beside the film: here, not into the repository
    film.symlink_to(SAMPLE)
    process, url = _start_server(film, run_copy, "--start")
    try:
        for chute in ("chute1", "chute2"):
            body = json.dumps(
                {
                    "frame": 0,
                    "chute": chute,
                    "kind": "vent",
                    "view": "raw",
                    "u_px": float(TRUTH.loc[0, f"{chute}_u_px"]),
                    "v_px": float(TRUTH.loc[0, f"{chute}_v_px"]),
                }
            ).encode()
            urllib.request.urlopen(urllib.request.Request(_at(url, "api/click"), body, {"Content-Type": "application/json"})).read()
        line = process.stdout.readline()
        assert line.startswith(f"start: track {film} --init 1634.") and "--init 1566." in line
        assert (tmp_path / (SAMPLE.name + ".init")).read_text().startswith("--init 1634.")
        assert not (SAMPLE.parent / (SAMPLE.name + ".init")).exists()
    finally:
        process.kill()
        process.wait(timeout=10)


def test_two_tabs_clicking_at_once_do_not_corrupt_the_journal(tmp_path, run_copy, camera, vehicle):
    import threading

    from drogue.verify.server import make_server, server_url

    review = Review(SAMPLE, run_copy, camera, vehicle, every=100)
    server = make_server(review, 0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    url = server_url(server)

    def tab(chute: str, offset: float) -> None:
        for k in range(40):
            body = json.dumps({"frame": 100, "chute": chute, "kind": "vent", "u_px": 900.0 + offset + k, "v_px": 500.0, "client": chute}).encode()
            urllib.request.urlopen(urllib.request.Request(_at(url, "api/click"), body, {"Content-Type": "application/json"})).read()

    try:
        tabs = [threading.Thread(target=tab, args=(c, d)) for c, d in (("chute1", 0.25), ("chute2", 0.5))]
        for t in tabs:
            t.start()
        for t in tabs:
            t.join()
    finally:
        server.shutdown()
        server.server_close()
    lines = review.journal.path.read_text().splitlines()
    events = [json.loads(line) for line in lines]  # every line whole
    assert len(events) == 80 and [e["seq"] for e in events] == list(range(1, 81))
    marks = replay(Journal(review.journal.path).events, review.chutes)[100]
    assert marks["chute1"].vent[0] == 939.25 and marks["chute2"].vent[0] == 939.5  # each tab's last click stands


def test_the_server_answers_only_its_own_page(tmp_path, run_copy, camera, vehicle):
    """What another web page or a DNS-rebinding host can send is refused (403) and never journaled."""
    import threading

    from drogue.verify.server import make_server, server_url

    review = Review(SAMPLE, run_copy, camera, vehicle, every=100)
    server = make_server(review, 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = server_url(server)
    port = server.server_address[1]
    base = f"http://127.0.0.1:{port}/"
    click = json.dumps({"frame": 0, "chute": "chute1", "kind": "vent", "u_px": 900.0, "v_px": 500.0}).encode()
    before = run_copy.read_bytes()

    def status(request: urllib.request.Request) -> int:
        try:
            return urllib.request.urlopen(request).status
        except urllib.error.HTTPError as exc:
            return exc.code

    try:
        first = urllib.request.urlopen(url)  # the printed URL: the page, and its token kept in a cookie
        cookie = first.headers["Set-Cookie"].split(";")[0]
        assert first.status == 200 and cookie == f"drogue_verify_{port}={server.token}" and "HttpOnly" in first.headers["Set-Cookie"]
        assert "SameSite=Strict" in first.headers["Set-Cookie"]
        assert status(urllib.request.Request(base + "api/session", headers={"Cookie": cookie})) == 200
        # no token, a wrong one
        assert status(urllib.request.Request(base + "api/session")) == 403
        assert status(urllib.request.Request(base + "api/session?token=guess")) == 403
        assert status(urllib.request.Request(base + "frames/0.jpg", headers={"Cookie": f"drogue_verify_{port}=guess"})) == 403
        # DNS rebinding: the right token is no help under a foreign Host
        assert status(urllib.request.Request(_at(url, "api/session"), headers={"Host": f"evil.example.com:{port}"})) == 403
        # what any page the user has open can send without a preflight, even were the cookie sent with it
        for path in ("api/click", "api/finish"):
            for headers in (
                {"Content-Type": "text/plain", "Origin": "http://evil.example.com", "Cookie": cookie},
                {"Content-Type": "text/plain", "Cookie": cookie},
                {"Content-Type": "application/json", "Origin": "http://evil.example.com", "Cookie": cookie},
                {"Content-Type": "application/json"},
            ):
                assert status(urllib.request.Request(base + path, click, headers)) == 403, (path, headers)
        assert not review.journal.path.exists() or review.journal.path.read_text() == ""
        assert run_copy.read_bytes() == before  # no manual topics written
        # the page's own POST
        own = {"Content-Type": "application/json", "Origin": f"http://127.0.0.1:{port}", "Cookie": cookie}
        assert status(urllib.request.Request(base + "api/click", click, own)) == 200
        assert len(review.journal.path.read_text().splitlines()) == 1
    finally:
        server.shutdown()
        server.server_close()


def test_stopping_with_nothing_clicked_writes_nothing_and_the_question_defaults_to_no(tmp_path, run_copy, camera, vehicle, monkeypatch, capsys):
    """Ctrl-C: with no vent clicked nothing is asked or written; with frames unmarked, Enter at the question keeps
    the clicks in the journal only (the answer that writes is never the default)."""
    from drogue.cli.verify import _stopped

    review = Review(SAMPLE, run_copy, camera, vehicle, every=100)
    before = run_copy.read_bytes()
    review.click({"frame": 0, "chute": "chute1", "kind": "vent", "u_px": 900.0, "v_px": 500.0})
    review.click({"frame": 0, "kind": "undo"})  # clicked, then taken back: nothing stands
    asked: list[str] = []
    monkeypatch.setattr("sys.stdin.isatty", lambda: True)
    monkeypatch.setattr("click.termui._readline_prompt", lambda func, prompt, err: asked.append(prompt) or "")
    _stopped(review, "review")
    assert "no vent clicked; nothing written" in capsys.readouterr().out and asked == []
    review.click({"frame": 0, "chute": "chute1", "kind": "vent", "u_px": 900.0, "v_px": 500.0})
    _stopped(review, "review")
    out = capsys.readouterr().out
    assert "0 of 4 frames marked" in out and "not written" in out and len(asked) == 1 and "[y/N]" in asked[0]
    assert run_copy.read_bytes() == before
