"""The verify server answers only its own page: attacks from another page on another port of 127.0.0.1, in Chromium.

A browser counts another port of the same host as the same *site*, so it sends the ``SameSite=Strict`` cookie to
a page served on 127.0.0.1:8000 that frames the verify page, loads its frames or posts to it. Every such request
must be refused (403), counted, and leave the journal, the marks and the run file untouched.
"""

from __future__ import annotations

import json
import shutil
import threading
import urllib.error
import urllib.request
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

import pytest

from conftest import SAMPLE, launch_chromium
from drogue.verify.fix import FixSession
from drogue.verify.review import Review
from drogue.verify.server import SECURITY_HEADERS, make_server, server_url

ATTACK_PAGE = """<!DOCTYPE html>
<html><body>
<iframe id="framed" src="{base}" width="800" height="600"></iframe>
<form id="form" method="POST" action="{base}api/click" enctype="text/plain" target="sink">
  <input name='{{"frame": 0, "chute": "chute1", "kind": "vent", "u_px": 900, "v_px": 500, "x": "' value='"}}'>
</form>
<iframe name="sink"></iframe>
<script>
window.results = {{}};
const img = new Image();
window.imageDone = new Promise(r => {{ img.onload = () => r("loaded"); img.onerror = () => r("refused"); }});
img.src = "{base}frames/0.jpg";
document.body.appendChild(img);
async function attack() {{
  const out = {{}};
  const click = JSON.stringify({{frame: 0, chute: "chute1", kind: "vent", u_px: 900, v_px: 500}});
  try {{ const r = await fetch("{base}api/session", {{credentials: "include"}}); out.cors_get = r.status; }}
  catch (e) {{ out.cors_get = "failed"; }}
  try {{ const r = await fetch("{base}api/session", {{mode: "no-cors", credentials: "include"}}); out.no_cors_get = r.type; }}
  catch (e) {{ out.no_cors_get = "failed"; }}
  try {{ await fetch("{base}api/click", {{method: "POST", mode: "no-cors", credentials: "include", body: click}}); out.no_cors_post = "sent"; }}
  catch (e) {{ out.no_cors_post = "failed"; }}
  try {{
    const json = {{"Content-Type": "application/json"}};
    const r = await fetch("{base}api/click", {{method: "POST", credentials: "include", headers: json, body: click}});
    out.cors_post = r.status;
  }} catch (e) {{ out.cors_post = "failed"; }}
  out.image = await window.imageDone;
  document.getElementById("form").submit();
  return out;
}}
</script>
</body></html>
"""


def _serve(server: ThreadingHTTPServer) -> None:
    threading.Thread(target=server.serve_forever, daemon=True).start()


@pytest.fixture()
def attacker(tmp_path):
    """A plain web server on another port of 127.0.0.1 (any local dev server, a notebook's output), serving tmp_path/www."""
    www = tmp_path / "www"
    www.mkdir()
    server = ThreadingHTTPServer(("127.0.0.1", 0), partial(SimpleHTTPRequestHandler, directory=str(www)))
    server.RequestHandlerClass.log_message = lambda *a: None
    _serve(server)
    yield www, f"http://127.0.0.1:{server.server_address[1]}/"
    server.shutdown()
    server.server_close()


@pytest.mark.parametrize("mode", ["review", "fix"])
def test_a_page_on_another_port_can_neither_frame_nor_read_nor_click(tmp_path, sample_runs, camera, vehicle, attacker, mode):
    from playwright.sync_api import sync_playwright

    run = tmp_path / "pa1_sample.mcap"
    shutil.copy(sample_runs["run"], run)
    if mode == "fix":
        review = FixSession(SAMPLE, run, camera, vehicle, None)
        kept = review.marks_path
    else:
        review = Review(SAMPLE, run, camera, vehicle, every=100)
        review.decode()
        kept = review.journal.path
    server = make_server(review, 0, mode)
    _serve(server)
    url = server_url(server)
    base = url.partition("?")[0]
    www, attack_base = attacker
    (www / "attack.html").write_text(ATTACK_PAGE.format(base=base))
    before = run.read_bytes()
    try:
        with sync_playwright() as p:
            browser = launch_chromium(p)
            context = browser.new_context()
            own = context.new_page()
            own.goto(url)  # the user's own tab: the token now in the cookie, which the browser sends to the same site
            own.wait_for_selector("body[data-ready='1']")
            page = context.new_page()
            page.goto(attack_base + "attack.html")
            results = page.evaluate("attack()")
            page.wait_for_timeout(500)  # the form's post
            # every one refused; even the no-cors answers (opaque, unreadable) are withheld from the page (CORP same-origin)
            assert results == {"cors_get": "failed", "no_cors_get": "failed", "no_cors_post": "failed", "cors_post": "failed", "image": "refused"}
            framed = [f for f in page.frames if f.url.startswith(base)]
            assert framed == [] or all("drogue verify" not in f.content() for f in framed)
            browser.close()
    finally:
        server.shutdown()
        server.server_close()
    whys = {(r.method, r.path, r.why) for r in server.refusals}
    same_site = "from another page (Sec-Fetch-Site: same-site)"
    assert {("GET", "/", same_site), ("GET", "/frames/0.jpg", same_site), ("GET", "/api/session", same_site)} <= whys
    posts = [r for r in server.refusals if r.method == "POST"]
    assert [r.why for r in posts] == [same_site, same_site]  # the no-cors fetch's and the form's
    # the CORS POST's preflight is refused, so the POST itself is never sent
    assert ("OPTIONS", "/api/click", same_site) in whys
    assert not kept.exists() or kept.read_text().strip() in ("", "frame,chute,u_px,v_px")
    assert run.read_bytes() == before


def test_every_answer_forbids_framing_and_cross_origin_reads(tmp_path, sample_runs, camera, vehicle):
    """The headers on the page, a frame, a JSON answer, a 404 and a 403 alike; the page's own fetches pass."""
    run = tmp_path / "pa1_sample.mcap"
    shutil.copy(sample_runs["run"], run)
    review = Review(SAMPLE, run, camera, vehicle, every=100)
    review.decode()
    server = make_server(review, 0)
    _serve(server)
    own = f"http://127.0.0.1:{server.server_address[1]}"

    def answer(path: str, **headers: str):
        token = "" if "token" in path else f"{'&' if '?' in path else '?'}token={server.token}"
        request = urllib.request.Request(f"{own}/{path}{token}", headers=headers)
        try:
            response = urllib.request.urlopen(request)
        except urllib.error.HTTPError as exc:
            response = exc
        return response.status if hasattr(response, "status") else response.code, response.headers

    try:
        for path, status in (("", 200), ("frames/0.jpg", 200), ("api/session", 200), ("nothing", 404), ("api/session?token=guess", 403)):
            code, headers = answer(path)
            assert code == status, path
            for name, value in SECURITY_HEADERS.items():
                assert headers[name] == value, (path, name)
        assert "frame-ancestors 'none'" in SECURITY_HEADERS["Content-Security-Policy"]
        # the page's own requests, and the address bar's, pass; another origin's or another page's do not, GETs included
        assert answer("api/session", **{"Sec-Fetch-Site": "same-origin", "Referer": f"{own}/?token=x"})[0] == 200
        assert answer("", **{"Sec-Fetch-Site": "none"})[0] == 200
        for headers in (
            {"Sec-Fetch-Site": "same-site"},
            {"Sec-Fetch-Site": "cross-site"},
            {"Origin": "http://127.0.0.1:8000"},
            {"Referer": "http://127.0.0.1:8000/attack.html"},
            {"Referer": f"{own}.evil.example/"},
        ):
            assert answer("frames/0.jpg", **headers)[0] == 403, headers
        assert json.loads(json.dumps([r.why for r in server.refusals]))[-5:] == [
            "from another page (Sec-Fetch-Site: same-site)",
            "from another page (Sec-Fetch-Site: cross-site)",
            "foreign Origin",
            "foreign Referer",
            "foreign Referer",
        ]
    finally:
        server.shutdown()
        server.server_close()


def test_the_refusals_are_said_in_one_line_on_stop():
    from drogue.verify.server import Refusal, refusals_text

    same_site = "from another page (Sec-Fetch-Site: same-site)"
    line = refusals_text(
        [Refusal("GET", "/", same_site), Refusal("GET", "/frames/0.jpg", same_site), Refusal("GET", "/api/session", "no valid token")]
    )
    assert "\n" not in line and line == f"verify: refused 3 requests not from this page (2 {same_site}; 1 no valid token)"
