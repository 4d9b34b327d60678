"""The verify page's server: the standard library's threading HTTP server, on 127.0.0.1 only.

It serves the page (``verify/static/``: HTML, JS and CSS files, no build step), the sampled
frames as JPEG, and a small JSON API the page calls:

* ``GET /api/session``: the film, the run, the sampled frames, the chutes, the image size,
  the frame to resume at, the mode (``review`` or ``start``);
* ``GET /api/frame/<n>``: what the page shows of frame n (the clicks; the tracker's points
  and the differences once it is clicked);
* ``GET /frames/<n>.jpg?view=undistorted|raw``;
* ``POST /api/click``: a click event (``frame``, ``chute``, ``kind``, ``u_px``, ``v_px``,
  ``view``); journaled before the answer; a refused click answers 400 with the reason;
* ``POST /api/retrack`` (``--fix``): the run file corrected from the marks and reloaded;
* ``POST /api/finish``: the manual topics written into the run file, and the agreement; with frames still
  unmarked it answers only the question ("N of M frames marked: write them ... now?") until the page
  posts again with ``confirm: true``.

Film is often export-controlled, so the server answers only its own page, as Jupyter's does:

* a secret token for each server, in the URL the command prints (``/?token=...``), required on
  every request: in the query, in an ``X-Drogue-Token`` header, or in the cookie the first
  request with it sets (``HttpOnly``, ``SameSite=Strict``, named for the port);
* the ``Host`` header must be the server's own address (``127.0.0.1:PORT`` or ``localhost:PORT``),
  which defeats DNS rebinding;
* every request, GETs included, must come from the page itself or from the address bar: a
  ``Sec-Fetch-Site`` other than ``same-origin`` or ``none`` is refused (a browser counts another
  port of 127.0.0.1 as the *same site* and sends it the ``SameSite=Strict`` cookie, so the cookie
  alone would let a page served on 127.0.0.1:8000 frame the page or load its frames), and so is an
  ``Origin`` or ``Referer`` of another origin, for browsers that send no ``Sec-Fetch-*`` headers;
* a POST must be ``application/json`` (what another web page can send without a preflight is refused);
* every answer forbids framing (``X-Frame-Options: DENY``, CSP ``frame-ancestors 'none'``), reading
  from another origin (``Cross-Origin-Resource-Policy: same-origin``), caching (``no-store``) and
  MIME sniffing; the page's CSP admits only its own scripts, styles and connections;
* anything else is answered 403, never reaches the journal, and is counted (``refusals``: the
  command says at the end how many requests it refused, and why).

What it cannot defend against: a process of the same user, or another user of the same machine
who reads the printed URL (the token) off the terminal, the shell history or the process list.
"""

from __future__ import annotations

import hmac
import json
import secrets
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from http import HTTPStatus
from http.cookies import SimpleCookie
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from urllib.parse import parse_qs, urlparse

from drogue.errors import DrogueError
from drogue.runfile import jsonable
from drogue.verify.fix import session_fields

STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/verify.js": ("verify.js", "text/javascript; charset=utf-8"),
    "/verify.css": ("verify.css", "text/css; charset=utf-8"),
}


@dataclass
class _Session:
    """What a server's handlers share: the review, its token, the lock that orders the clicks, the mode."""

    review: object
    token: str
    mode: str
    on_start_done: Callable | None
    argv: list[str] | None = None  # the command line, for the provenance of a re-track from the page
    lock: threading.Lock = field(default_factory=threading.Lock)  # one click at a time: the journal's order is the clicks'
    refusals: list[Refusal] = field(default_factory=list)  # every request refused (the first MAX_REFUSALS kept)


#: How many refused requests a session keeps (a page hammering the server cannot grow its memory)
MAX_REFUSALS = 1000

#: The headers every answer carries: no framing, no reading from another origin, no caching, no sniffing
SECURITY_HEADERS = {
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": (
        "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; connect-src 'self'; "
        "frame-ancestors 'none'; form-action 'none'; base-uri 'none'"
    ),
    "Cross-Origin-Resource-Policy": "same-origin",
    "Cross-Origin-Opener-Policy": "same-origin",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "Cache-Control": "no-store",
}


@dataclass(frozen=True)
class Refusal:
    """A request the server refused: its method, path (the token cut out) and why."""

    method: str
    path: str
    why: str


def refusals_text(refusals: list[Refusal]) -> str:
    """The server's refusals in one line: how many, and why (another page, a client without the token), the most
    frequent reason first."""
    reasons: dict[str, int] = {}
    for r in refusals:
        reasons[r.why] = reasons.get(r.why, 0) + 1
    said = "; ".join(f"{n} {why}" for why, n in sorted(reasons.items(), key=lambda item: -item[1]))
    return f"verify: refused {len(refusals)} request{'s' * (len(refusals) != 1)} not from this page ({said})"


def make_server(review, port: int = 0, mode: str = "review", on_start_done=None, argv: list[str] | None = None) -> ThreadingHTTPServer:
    """A server for ``review`` on 127.0.0.1:``port`` (0: a free one). ``mode`` "start" asks for the first frame's
    vents only and calls ``on_start_done(vents)`` once both are clicked; "fix" serves a
    :class:`~drogue.verify.fix.FixSession` (any frame, the tracker's points shown, marks saved, re-track)."""
    session = _Session(review, secrets.token_urlsafe(24), mode, on_start_done, argv)
    server = ThreadingHTTPServer(("127.0.0.1", port), type("Handler", (_Handler,), {"session": session}))
    server.token = session.token
    server.refusals = session.refusals
    return server


class _Handler(BaseHTTPRequestHandler):
    """The page's requests, refused unless they are its own (the module's docstring)."""

    server_version = "drogue-verify"
    session: _Session

    def _refused(self, post: bool) -> str:
        """Why this request is not the page's own ("" if it is)."""
        port = self.server.server_address[1]
        own = (f"http://127.0.0.1:{port}", f"http://localhost:{port}")
        if self.headers.get("Host", "") not in (f"127.0.0.1:{port}", f"localhost:{port}"):
            return "foreign Host"
        site = self.headers.get("Sec-Fetch-Site")
        if site is not None and site not in ("same-origin", "none"):
            return f"from another page (Sec-Fetch-Site: {site})"
        origin = self.headers.get("Origin")
        if origin is not None and origin not in own:
            return "foreign Origin"
        referer = self.headers.get("Referer")
        if referer is not None and not any(referer == o or referer.startswith(o + "/") for o in own):
            return "foreign Referer"
        if post and self.headers.get_content_type() != "application/json":
            return "not application/json"
        given = parse_qs(urlparse(self.path).query).get("token", [""])[0] or self.headers.get("X-Drogue-Token", "")
        if not given:
            cookie = SimpleCookie(self.headers.get("Cookie", ""))
            given = cookie[_cookie_name(port)].value if _cookie_name(port) in cookie else ""
        return "" if hmac.compare_digest(given.encode(), self.session.token.encode()) else "no valid token"

    def _forbid(self, why: str) -> None:
        refusals = self.session.refusals
        if len(refusals) < MAX_REFUSALS:
            refusals.append(Refusal(self.command, urlparse(self.path).path, why))
        self._send(HTTPStatus.FORBIDDEN, f"403 Forbidden: {why} (open the URL `drogue verify` printed)".encode(), "text/plain; charset=utf-8")

    def log_message(self, format: str, *args) -> None:  # noqa: A002 (the base class's name)
        return  # the command prints what matters; no request log on the terminal

    def _send(self, status: int, body: bytes, content_type: str) -> None:
        self.send_response(status)
        if status < 400 and "token=" in self.path:  # the page's first request: the token kept in a cookie from then on
            port = self.server.server_address[1]
            self.send_header("Set-Cookie", f"{_cookie_name(port)}={self.session.token}; HttpOnly; SameSite=Strict; Path=/")
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        for name, value in SECURITY_HEADERS.items():
            self.send_header(name, value)
        self.end_headers()
        self.wfile.write(body)

    def _json(self, data, status: int = 200) -> None:
        self._send(status, json.dumps(jsonable(data), allow_nan=False).encode(), "application/json")

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        url = urlparse(self.path)
        why = self._refused(post=False)
        if why:
            return self._forbid(why)
        review = self.session.review
        try:
            if url.path == "/favicon.ico":
                self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon")
            elif url.path in STATIC:
                name, content_type = STATIC[url.path]
                self._send(200, (files("drogue.verify") / "static" / name).read_bytes(), content_type)
            elif url.path == "/api/session":
                self._json(session_info(review, self.session.mode))
            elif url.path.startswith("/api/frame/"):
                self._json(review.frame_view(int(url.path.rsplit("/", 1)[1])))
            elif url.path.startswith("/frames/") and url.path.endswith(".jpg"):
                view = parse_qs(url.query).get("view", ["undistorted"])[0]
                self._send(200, review.jpeg(int(url.path[len("/frames/") : -4]), view), "image/jpeg")
            else:
                self._json({"error": f"no such page: {url.path}"}, HTTPStatus.NOT_FOUND)
        except (DrogueError, ValueError) as exc:
            self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)

    def do_OPTIONS(self) -> None:  # noqa: N802 (a CORS preflight: only another page sends one)
        self._forbid(self._refused(post=False) or "a cross-origin preflight")

    def do_POST(self) -> None:  # noqa: N802
        url = urlparse(self.path)
        why = self._refused(post=True)
        if why:
            return self._forbid(why)
        try:
            length = int(self.headers.get("Content-Length", "0"))
            body = json.loads(self.rfile.read(length) or b"{}")
            if url.path == "/api/click":
                self._click(body)
            elif url.path == "/api/retrack" and self.session.mode == "fix":
                with self.session.lock:
                    self._json(self.session.review.retrack(self.session.argv))
            elif url.path == "/api/finish":
                self._finish(body)
            else:
                self._json({"error": f"no such action: {url.path}"}, HTTPStatus.NOT_FOUND)
        except (DrogueError, ValueError, json.JSONDecodeError) as exc:
            self._json({"error": str(exc).splitlines()[0]}, HTTPStatus.BAD_REQUEST)

    def _click(self, body: dict) -> None:
        """A click journaled (in the clicks' order), answered with the frame as it now stands."""
        session = self.session
        with session.lock:
            event = session.review.click(body)
            view = session.review.frame_view(event["frame"])
        if session.mode == "start" and view["done"] and session.on_start_done is not None:
            session.on_start_done(view)
        self._json({"event": event, "frame": view})

    def _finish(self, body: dict) -> None:
        """The manual topics written into the run file, once the page has confirmed when frames are still unmarked."""
        review = self.session.review
        marked, sampled = review.marked_count()
        if marked < sampled and not body.get("confirm"):  # asked first: the page confirms, then posts again
            self._json({"question": f"{marked} of {sampled} frames marked: write them into the run file now?", "marked": marked, "frames": sampled})
            return
        with self.session.lock:
            results = review.write_manual_topics()
        self._json(
            {
                "agreement": results["agreement"],
                "methods_difference": results["methods_difference"],
                "pixel_rms_px": results["pixel_rms_px"],
                "run": str(review.run_path),
                "marked": marked,
                "frames": sampled,
            }
        )


def server_url(server: ThreadingHTTPServer) -> str:
    """The page's address with its token: what the command prints and ``--open`` opens."""
    return f"http://127.0.0.1:{server.server_address[1]}/?token={server.token}"


def _cookie_name(port: int) -> str:
    return f"drogue_verify_{port}"  # a cookie is the host's, whatever the port: one name per server


def session_info(review, mode: str) -> dict:
    """What the page needs of the session; ``camera`` lets it show undistorted pixels as the film's (the loupe)."""
    c = review.camera
    extra = {}
    if mode == "fix":
        extra = session_fields(review)
    return extra | {
        "film": str(review.film),
        "run": str(review.run_path),
        "journal": str(review.journal.path) if mode != "fix" else str(review.marks_path),
        "frames": review.frames,
        "chutes": list(review.chutes),
        "width_px": review.camera.width_px,
        "height_px": review.camera.height_px,
        "resume_frame": review.resume_frame(),
        "mode": mode,
        "clicked": [f for f in review.frames if review.done(f)],
        "camera": {
            "fx_px": c.fx_px,
            "fy_px": c.fy_px,
            "cx_px": c.cx_px,
            "cy_px": c.cy_px,
            "k1": c.k1,
            "k2": c.k2,
            "p1": c.p1,
            "p2": c.p2,
            "k3": c.k3,
        },
    }
