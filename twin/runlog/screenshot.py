"""Screenshots of a run log in Rerun's web viewer, taken with headless Chromium, timed, with its memory.

Usage::

    python -m twin.runlog.screenshot LOG.mcap --view --out DIR [--wait 60]   # twin view LOG --web, every tab
    python -m twin.runlog.screenshot LOG.mcap --out shot.png                 # the MCAP opened directly
    python -m twin.runlog.screenshot LOG.rrd --out shot.png                  # a twin replay recording

``--view`` does what ``twin view LOG --web`` does (same code, :mod:`twin.runlog.viewer`),
opens the printed address in headless Chromium (Debian's ``chromium``), waits until
the page is stable (two equal screenshots in a row), then makes each tab active in
turn and saves its PNG. Without ``--view`` it serves Rerun's web viewer
(``rerun --serve-web``) and the file's directory over HTTP (with a CORS header) and
opens ``?url=<file>`` (plus ``<LOG.rbl>``), so the viewer's own importer reads the
file exactly as a user opening it would. Both print a JSON report: seconds to a
stable page and the browser's peak memory (PSS of all its processes). The
DevTools protocol is spoken by a minimal websocket client from the standard
library. Rendering is software (SwiftShader). Every process it starts is stopped
by its pid at the end.
"""
from __future__ import annotations

import argparse
import base64
import functools
import http.server
import json
import os
import shutil
import signal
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


def _children(root: int) -> list[int]:
    """``root`` and every process below it (from ``/proc``)."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    parent[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += [c for c, pp in parent.items() if pp == p]
    return out


def _stop_tree(proc: subprocess.Popen) -> None:
    """Stop ``proc`` and the processes it started (``.venv/bin/rerun`` runs the viewer binary as a child), by pid."""
    pids = _children(proc.pid) if proc.poll() is None else []
    for pid in reversed(pids):
        try:
            os.kill(pid, signal.SIGTERM)
        except OSError:
            pass
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


def tree_memory_mb(root: int) -> float:
    """Proportional set size (MB) of process ``root`` and its children: the memory they use, shared pages split."""
    total = 0
    for pid in _children(root):
        try:
            with open(f"/proc/{pid}/smaps_rollup") as f:
                for line in f:
                    if line.startswith("Pss:"):
                        total += int(line.split()[1])
                        break
        except OSError:
            pass
    return total / 1024


def tree_cpu_s(root: int) -> float:
    """CPU seconds (user + system) used so far by process ``root`` and its living children."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for pid in _children(root):
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15 of stat)
        except (OSError, IndexError, ValueError):
            pass
    return total / tick


class Browser:
    """Headless Chromium driven through the DevTools protocol; stopped (by pid) on ``close``."""

    def __init__(self, *, width: int = 1600, height: int = 1000, chromium: str = "chromium"):
        self.profile = tempfile.mkdtemp(prefix="twin-chromium-")
        cdp_port = _free_port()
        self.proc = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={self.profile}",
                                      f"--remote-debugging-port={cdp_port}", f"--window-size={width},{height}",
                                      "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.peak_mb = 0.0
        try:
            targets = json.loads(_wait_http(f"http://127.0.0.1:{cdp_port}/json/list", 60))
            page = next(t for t in targets if t.get("type") == "page")
            self.ws = _WebSocket(page["webSocketDebuggerUrl"])
            self.ws.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1,
                         mobile=False)
        except BaseException:
            self.close()
            raise

    def navigate(self, url: str) -> None:
        self.ws.call("Page.navigate", url=url)

    def memory_mb(self) -> float:
        """Memory of the browser now (PSS of all its processes, MB); the peak is kept in ``peak_mb``."""
        mb = tree_memory_mb(self.proc.pid)
        self.peak_mb = max(self.peak_mb, mb)
        return mb

    def cpu_s(self) -> float:
        """CPU seconds the browser has used (a figure that does not depend on the machine's other load)."""
        return tree_cpu_s(self.proc.pid)

    def png(self) -> bytes:
        data = base64.b64decode(self.ws.call("Page.captureScreenshot", format="png")["data"])
        self.memory_mb()
        return data

    def wait_stable(self, timeout_s: float, *, every_s: float = 2.0, min_s: float = 4.0) -> tuple[bytes, float, bool]:
        """Wait until two screenshots in a row are equal (the viewer has drawn everything it has).

        Returns the last PNG, the seconds waited and whether it became stable within ``timeout_s``.
        """
        t0 = time.perf_counter()
        time.sleep(min(min_s, timeout_s))
        last = self.png()
        while time.perf_counter() - t0 < timeout_s:
            time.sleep(every_s)
            now = self.png()
            if now == last:
                return now, time.perf_counter() - t0, True
            last = now
        return last, time.perf_counter() - t0, False

    def close(self) -> None:
        try:
            self.ws.call("Browser.close")
        except Exception:  # the browser may close the socket first, or never have opened it
            pass
        _stop_tree(self.proc)
        shutil.rmtree(self.profile, ignore_errors=True)


def check_view(log: Path, out_dir: Path, *, budget_s: float = 60.0, width: int = 1600, height: int = 1000,
               chromium: str = "chromium", t_from: float | None = None, t_to: float | None = None) -> dict:
    """The ``twin view LOG --web`` check: load the view layer in headless Chromium, screenshot every tab.

    Times from the start of ``twin view`` (building the view layer first if the
    log has none, timed separately). Returns a report: seconds to the first
    stable page, per tab, in all, and the browser's peak memory (MB).
    """
    import rerun as rr

    from twin.runlog.viewer import open_view, view_layer_for, web_address

    log = Path(log).resolve()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_build = time.perf_counter()
    view_layer_for(log)
    report = {"log": str(log), "build_s": time.perf_counter() - t_build}
    t0 = time.perf_counter()
    session = open_view(log, sink="web", grpc_port=_free_port(), t_from=t_from, t_to=t_to)
    web_port = _free_port()
    rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=session.grpc_uri)
    report["address"] = web_address(web_port, session.grpc_uri)
    browser = Browser(width=width, height=height, chromium=chromium)
    try:
        browser.navigate(report["address"] + "&renderer=webgl")
        cpu0 = browser.cpu_s()
        png, waited, stable = browser.wait_stable(budget_s)
        report["ready_s"] = time.perf_counter() - t0
        report["ready_stable"] = stable
        report["ready_browser_cpu_s"] = browser.cpu_s() - cpu0
        tabs = []
        for i, name in enumerate(session.tab_names()):
            if i:
                session.show_tab(i)
                session.rec.flush()
                png, waited, stable = browser.wait_stable(budget_s, every_s=1.5, min_s=1.0)
            shot = out_dir / f"{log.stem}.tab{i}_{name.replace(' ', '_')}.png"
            shot.write_bytes(png)
            tabs.append({"tab": name, "png": str(shot), "stable": stable, "s": waited})
        report["tabs"] = tabs
        report["all_tabs_s"] = time.perf_counter() - t0
        report["all_tabs_browser_cpu_s"] = browser.cpu_s() - cpu0
        report["load_average"] = os.getloadavg()[0]
        cpu1 = browser.cpu_s()
        time.sleep(10.0)
        report["idle_browser_cpu_per_s"] = (browser.cpu_s() - cpu1) / 10.0  # redraws with nothing to do
        report["browser_peak_mb"] = browser.peak_mb
        report["browser_end_mb"] = browser.memory_mb()
    finally:
        browser.close()
        session.rec.disconnect()
    return report


def check_file(path: Path, out: Path, *, wait_s: float = 60.0, width: int = 1600, height: int = 1000,
               chromium: str = "chromium", rerun: str | None = None) -> dict:
    """Open a file (``.mcap`` with its ``.rbl``, or an ``.rrd``) in the web viewer as a user would; one PNG.

    Serves Rerun's web viewer (``rerun --serve-web``) and the file's directory over
    HTTP; the viewer's own importer reads the file from ``?url=``. Returns the
    seconds to a stable page (or ``wait_s``), the browser's peak memory (MB) and the PNG.
    """
    if rerun is None:
        from twin.runlog import rerun_cli
        rerun = rerun_cli()
    log = Path(path).resolve()
    rbl = log.with_suffix(".rbl")
    # an .rrd (e.g. from twin replay) carries its own blueprint
    files = [log.name] + ([rbl.name] if log.suffix == ".mcap" and rbl.exists() else [])
    web_port, grpc_port = _free_port(), _free_port()
    files_http = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(_CorsHandler, directory=str(log.parent)))
    threading.Thread(target=files_http.serve_forever, daemon=True).start()
    viewer = subprocess.Popen([rerun, "--serve-web", "--web-viewer-port", str(web_port), "--port", str(grpc_port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    browser = None
    try:
        _wait_http(f"http://127.0.0.1:{web_port}/", 60)
        browser = Browser(width=width, height=height, chromium=chromium)
        base = f"http://127.0.0.1:{files_http.server_address[1]}/"
        query = "&".join("url=" + urllib.parse.quote(base + urllib.parse.quote(f), safe="") for f in files)
        t0 = time.perf_counter()
        browser.navigate(f"http://127.0.0.1:{web_port}/?{query}&renderer=webgl")
        cpu0 = browser.cpu_s()
        png, waited, stable = browser.wait_stable(wait_s, every_s=5.0)
        cpu = browser.cpu_s() - cpu0
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(png)
        return {"file": str(log), "ready_s": time.perf_counter() - t0, "stable": stable, "browser_cpu_s": cpu,
                "browser_peak_mb": browser.peak_mb, "load_average": os.getloadavg()[0], "png": str(out)}
    finally:
        if browser is not None:
            browser.close()
        files_http.shutdown()
        _stop_tree(viewer)


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("log", type=Path, help="run log (.mcap) or recording (.rrd)")
    p.add_argument("--view", action="store_true",
                   help="check `twin view LOG --web`: every tab of the view layer, timed, with the browser's memory")
    p.add_argument("--out", type=Path, default=Path("shot.png"),
                   help="PNG to write (default shot.png); with --view the directory of the PNGs")
    p.add_argument("--wait", type=float, default=60.0, help="seconds allowed for the viewer to load (default 60)")
    p.add_argument("--size", default="1600x1000", help="viewport WIDTHxHEIGHT (default 1600x1000)")
    p.add_argument("--from", dest="t_from", type=float, default=None, help="with --view: full-rate window start (s)")
    p.add_argument("--to", dest="t_to", type=float, default=None, help="with --view: full-rate window end (s)")
    args = p.parse_args(argv)
    if not args.log.exists():
        print(f"error: {args.log}: file does not exist", file=sys.stderr)
        return 2
    w, h = (int(v) for v in args.size.lower().split("x"))
    if args.view:
        report = check_view(args.log, args.out, budget_s=args.wait, width=w, height=h, t_from=args.t_from,
                            t_to=args.t_to)
    else:
        report = check_file(args.log, args.out, wait_s=args.wait, width=w, height=h)
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
