"""The rerun web viewer as the browser gets it: offline, from a small HTTP server of ours.

``rerun --serve-web`` serves the viewer (``index.html``, ``re_viewer.js``, the 43 MB
``re_viewer_bg.wasm``) from inside its binary, and that page reaches outside by itself
(``backend/viz/rerun_server.py`` lists what). ``ViewerFront`` listens on the web viewer port
and, for each request:

- ``/`` and ``/index.html``: the child's page, rewritten — the Google Fonts ``<link>``\\ s
  removed (the page falls back to the system's sans-serif), the welcome screen hidden, the
  update check off (``check_for_updates_on_startup``), the examples manifest pointed here, and
  on a software rasterizer a lower drawing resolution (``_RENDER_SCALE``);
- ``/examples_manifest.json``: an empty list (the welcome screen's examples);
- any other plain path: passed through to the child, streamed.

Every answer carries a Content-Security-Policy that lets the page connect to its own origin
and the gRPC port only: what the wasm still tries on its own (its analytics have no off
switch in the browser build) is refused inside the browser, so no request leaves the machine.
Only GET and HEAD are answered; anything else, and paths that are not plain, get a clear
error status, never a traceback.
"""

from __future__ import annotations

import http.client
import http.server
import logging
import re
import socket
import threading
from typing import Any

log = logging.getLogger(__name__)

_CHUNK = 1 << 16
_PASSED_HEADERS = ("content-type", "content-encoding", "rerun-final-length", "cache-control")
_PATH = re.compile(r"^/[A-Za-z0-9_.\-/]*$")
_FONT_LINKS = re.compile(r"<link\b[^>]*fonts\.(?:googleapis|gstatic)\.com[^>]*>\s*", re.S)
# (what the page says, what it should say): the options the page hands to the viewer.
_OPTIONS = (
    ('hide_welcome_screen: query.has("hide_welcome_screen"),',
     "hide_welcome_screen: true,\n          check_for_updates_on_startup: false,"),
    ('manifest_url: query.get("manifest_url"),',
     'manifest_url: location.origin + "/examples_manifest.json",'),
)


# Run before the viewer starts: on a software rasterizer (no GPU: SwiftShader, llvmpipe) the
# viewer draws at SOFTWARE_RENDER_SCALE of the page's resolution (the same layout, in fewer
# pixels, stretched by the browser). Its frames there cost in proportion to the pixels
# (bench/bench_rerun.py: 0.1-0.2 frames/s at 1280x800, 0.7-0.8 at 640x400 under load), and it
# takes in data only between frames. ``?render_scale=`` (0.25-1) overrides it; a GPU: 1.
SOFTWARE_RENDER_SCALE = 0.5
_RENDER_SCALE = """<script>
(() => {
  const asked = parseFloat(new URLSearchParams(location.search).get("render_scale") || "");
  let scale = asked >= 0.25 && asked <= 1 ? asked : 1;
  if (!(asked >= 0.25 && asked <= 1)) {
    try {
      const gl = document.createElement("canvas").getContext("webgl2")
        || document.createElement("canvas").getContext("webgl");
      const info = gl && gl.getExtension("WEBGL_debug_renderer_info");
      const name = gl ? String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL
                                                    : gl.RENDERER)) : "";
      if (/swiftshader|llvmpipe|softpipe|software/i.test(name)) scale = SCALE;
    } catch (e) { /* no WebGL here: leave the resolution alone */ }
  }
  if (scale !== 1) {
    // A canvas of scale x the page, stretched back to the page (the browser's own scaling),
    // and a viewer told its pixels are that much larger: the same layout in fewer pixels.
    const native = window.devicePixelRatio || 1;
    Object.defineProperty(window, "devicePixelRatio",
                          {get: () => native * scale, configurable: true});
    const style = document.createElement("style");
    style.textContent = `canvas#the_canvas_id { width: ${100 * scale}% !important;
      height: ${100 * scale}% !important; transform: scale(${1 / scale});
      transform-origin: 0 0; }`;
    document.head.appendChild(style);
  }
  window.gaitwiseRenderScale = scale;
})();
</script>
""".replace("SCALE", repr(SOFTWARE_RENDER_SCALE))


def rewrite_index(html: str) -> tuple[str, list[str]]:
    """The viewer's page without outside fetches, drawing at a lower resolution on a
    software rasterizer (``_RENDER_SCALE``); and what could not be rewritten (a rerun whose
    page changed: the Content-Security-Policy still stops those requests)."""
    missing: list[str] = []
    html, n = _FONT_LINKS.subn("", html)
    if not n:
        missing.append("font links")
    html, n = re.subn(r"<head\b[^>]*>", lambda m: m.group(0) + "\n" + _RENDER_SCALE, html,
                      count=1)
    if not n:
        missing.append("head")
    for old, new in _OPTIONS:
        if old in html:
            html = html.replace(old, new)
        else:
            missing.append(old.split(":")[0])
    return html, missing


def content_security_policy(grpc_port: int) -> str:
    """Own origin, plus the gRPC proxy's port on whichever host the page was reached by."""
    grpc = f"http://*:{grpc_port} ws://*:{grpc_port}"
    return ("default-src 'self'; "
            "script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; "
            "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
            f"worker-src 'self' blob:; connect-src 'self' data: blob: {grpc}; "
            "frame-ancestors *; form-action 'none'; base-uri 'self'")


class ViewerFront:
    """An HTTP server on ``host:port`` fronting the child's web viewer at ``upstream_port``.

    Threads of its own (daemon); ``stop()`` closes the socket at once.
    """

    def __init__(self, host: str, port: int, *, upstream_port: int, grpc_port: int) -> None:
        self.host = host
        self.upstream = ("127.0.0.1" if host in ("0.0.0.0", "", "::") else host, upstream_port)
        self.csp = content_security_policy(grpc_port)
        self._index: bytes | None = None
        self._lock = threading.Lock()
        front = self

        class Handler(http.server.BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def do_GET(self) -> None:  # noqa: N802 (http.server's naming)
                front._answer(self, head=False)

            def do_HEAD(self) -> None:  # noqa: N802
                front._answer(self, head=True)

            def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
                log.debug("rerun front: " + format, *args)

        family_host = host if host else "0.0.0.0"
        server_cls = http.server.ThreadingHTTPServer
        if ":" in family_host:
            class _V6(http.server.ThreadingHTTPServer):
                address_family = socket.AF_INET6

            server_cls = _V6
        self._server = server_cls((family_host, port), Handler)
        self._server.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return int(self._server.server_address[1])

    def start(self) -> ViewerFront:
        self._thread = threading.Thread(target=self._server.serve_forever,
                                        kwargs={"poll_interval": 0.2},
                                        name="rerun-front", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    # -- answers ---------------------------------------------------------------------------

    def _answer(self, req: http.server.BaseHTTPRequestHandler, *, head: bool) -> None:
        path = req.path.split("?", 1)[0].split("#", 1)[0]
        try:
            if not _PATH.match(path) or ".." in path:
                self._send(req, 400, b"bad path: only plain file paths are served\n",
                           "text/plain; charset=utf-8", head=head)
            elif path in ("/", "/index.html"):
                self._send(req, 200, self._index_page(), "text/html; charset=utf-8", head=head)
            elif path == "/examples_manifest.json":
                self._send(req, 200, b"[]", "application/json", head=head)
            else:
                self._pass(req, path, head=head)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the browser went away mid-answer
        except OSError as exc:
            log.warning("rerun front: %s %s failed: %s", req.command, path, exc)
            try:
                self._send(req, 502, f"rerun viewer unavailable: {exc}\n".encode(),
                           "text/plain; charset=utf-8", head=head)
            except OSError:
                pass

    def _index_page(self) -> bytes:
        with self._lock:
            if self._index is None:
                status, _, body = self._fetch("/index.html")
                if status != 200:
                    raise OSError(f"the viewer's index.html answered {status}")
                html, missing = rewrite_index(body.decode("utf-8", "replace"))
                if missing:
                    log.warning("rerun viewer page: could not rewrite %s (a newer rerun?); "
                                "its Content-Security-Policy still keeps it offline",
                                ", ".join(missing))
                self._index = html.encode()
            return self._index

    def _fetch(self, path: str) -> tuple[int, dict[str, str], bytes]:
        conn = http.client.HTTPConnection(*self.upstream, timeout=10)
        try:
            conn.request("GET", path)
            r = conn.getresponse()
            return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
        finally:
            conn.close()

    def _send(self, req: http.server.BaseHTTPRequestHandler, status: int, body: bytes,
              ctype: str, *, head: bool) -> None:
        req.send_response(status)
        req.send_header("Content-Type", ctype)
        req.send_header("Content-Length", str(len(body)))
        req.send_header("Content-Security-Policy", self.csp)
        req.send_header("Cache-Control", "no-store")
        req.end_headers()
        if not head:
            req.wfile.write(body)

    def _pass(self, req: http.server.BaseHTTPRequestHandler, path: str, *, head: bool) -> None:
        conn = http.client.HTTPConnection(*self.upstream, timeout=30)
        try:
            conn.request("GET", path)
            r = conn.getresponse()
            req.send_response(r.status)
            for key, value in r.getheaders():
                if key.lower() in _PASSED_HEADERS:
                    req.send_header(key, value)
            req.send_header("Content-Security-Policy", self.csp)
            length = r.getheader("content-length")
            if length is not None:
                req.send_header("Content-Length", length)
            else:
                req.send_header("Transfer-Encoding", "chunked")
            req.end_headers()
            if head:
                return
            while chunk := r.read(_CHUNK):
                if length is not None:
                    req.wfile.write(chunk)
                else:
                    req.wfile.write(b"%x\r\n%s\r\n" % (len(chunk), chunk))
            if length is None:
                req.wfile.write(b"0\r\n\r\n")
        finally:
            conn.close()
