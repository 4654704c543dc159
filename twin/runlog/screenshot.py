"""Screenshot of a run log in Rerun's web viewer, taken with headless Chromium.

Usage::

    python -m twin.runlog.screenshot LOG.mcap --out shot.png [--wait 30] [--size 1600x1000]

Serves Rerun's web viewer (``rerun --serve-web``) and the log's directory over
HTTP (with a CORS header), opens the viewer in headless Chromium (Debian's
``chromium``) with ``?url=<LOG.mcap>&url=<LOG.rbl>``, so the viewer's own MCAP
importer reads the file exactly as a user opening it would, and saves a PNG
after ``--wait`` seconds through the DevTools protocol (a minimal websocket
client from the standard library, no extra dependency). A check for a person
to run: look at the PNG to see the plots are there. Rendering is software
(SwiftShader), so allow a minute or more on a busy machine. Every process it
starts is stopped by its pid at the end.
"""
from __future__ import annotations

import argparse
import base64
import functools
import http.server
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import urllib.request
from pathlib import Path

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  # WebGL through the software rasterizer (there is no GPU)
                  "--enable-unsafe-swiftshader", "--use-angle=swiftshader"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_http(url: str, timeout_s: float) -> str:
    t0 = time.time()
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return r.read().decode()
        except OSError:
            if time.time() - t0 > timeout_s:
                raise TimeoutError(f"{url} did not answer within {timeout_s} s")
            time.sleep(0.2)


class _WebSocket:
    """Just enough of RFC 6455 for the DevTools protocol: text frames, client masking."""

    def __init__(self, url: str):
        u = urllib.parse.urlparse(url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=240)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                          .encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise ConnectionError(f"websocket handshake failed: {head[:200]!r}")
        self._id = 0

    def _recv_exact(self, n: int) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            part = self.sock.recv(n - len(buf))
            if not part:
                raise ConnectionError("websocket closed")
            buf.extend(part)
        return bytes(buf)

    def send(self, text: str) -> None:
        data = text.encode()
        head = bytearray([0x81])
        n = len(data)
        if n < 126:
            head.append(0x80 | n)
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        head += mask
        self.sock.sendall(bytes(head) + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def recv(self) -> str:
        parts = []
        while True:
            b0, b1 = self._recv_exact(2)
            n = b1 & 0x7F
            if n == 126:
                (n,) = struct.unpack(">H", self._recv_exact(2))
            elif n == 127:
                (n,) = struct.unpack(">Q", self._recv_exact(8))
            payload = self._recv_exact(n)
            if b0 & 0x0F == 0x9:  # ping
                continue
            parts.append(payload)
            if b0 & 0x80:
                return b"".join(parts).decode()

    def call(self, method: str, **params) -> dict:
        """Send one DevTools command and return its result (events in between are skipped)."""
        self._id += 1
        self.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.recv())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})


class _CorsHandler(http.server.SimpleHTTPRequestHandler):
    def end_headers(self):
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args):
        pass


def screenshot(log: Path, out: Path, *, wait_s: float = 60.0, width: int = 1600, height: int = 1000,
               chromium: str = "chromium", rerun: str | None = None) -> Path:
    """Save a PNG of ``log`` (and its ``.rbl``) in Rerun's web viewer; return ``out``."""
    if rerun is None:
        from twin.runlog import rerun_cli
        rerun = rerun_cli()
    log = Path(log).resolve()
    rbl = log.with_suffix(".rbl")
    # an .rrd (e.g. from twin replay) carries its own blueprint
    files = [log.name] + ([rbl.name] if log.suffix == ".mcap" and rbl.exists() else [])
    web_port, grpc_port, cdp_port = _free_port(), _free_port(), _free_port()
    procs: list[subprocess.Popen] = []
    profile = tempfile.mkdtemp(prefix="twin-chromium-")
    files_http = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(_CorsHandler, directory=str(log.parent)))
    threading.Thread(target=files_http.serve_forever, daemon=True).start()
    try:
        procs.append(subprocess.Popen([rerun, "--serve-web", "--web-viewer-port", str(web_port),
                                       "--port", str(grpc_port)], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        _wait_http(f"http://127.0.0.1:{web_port}/", 60)
        procs.append(subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                       f"--remote-debugging-port={cdp_port}", f"--window-size={width},{height}",
                                       "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        targets = json.loads(_wait_http(f"http://127.0.0.1:{cdp_port}/json/list", 60))
        page = next(t for t in targets if t.get("type") == "page")
        ws = _WebSocket(page["webSocketDebuggerUrl"])
        ws.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        base = f"http://127.0.0.1:{files_http.server_address[1]}/"
        query = "&".join("url=" + urllib.parse.quote(base + urllib.parse.quote(f), safe="") for f in files)
        ws.call("Page.navigate", url=f"http://127.0.0.1:{web_port}/?{query}&renderer=webgl")
        time.sleep(wait_s)
        png = base64.b64decode(ws.call("Page.captureScreenshot", format="png")["data"])
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(png)
        try:
            ws.call("Browser.close")
        except Exception:  # the browser may close the socket first
            pass
        return out
    finally:
        files_http.shutdown()
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
        shutil.rmtree(profile, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("log", type=Path, help="run log (.mcap) or recording (.rrd)")
    p.add_argument("--out", type=Path, default=Path("shot.png"), help="PNG to write (default shot.png)")
    p.add_argument("--wait", type=float, default=60.0, help="seconds to let the viewer load (default 60)")
    p.add_argument("--size", default="1600x1000", help="viewport WIDTHxHEIGHT (default 1600x1000)")
    args = p.parse_args(argv)
    if not args.log.exists():
        print(f"error: {args.log}: file does not exist", file=sys.stderr)
        return 2
    w, h = (int(v) for v in args.size.lower().split("x"))
    out = screenshot(args.log, args.out, wait_s=args.wait, width=w, height=h)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
