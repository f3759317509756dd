"""Screenshots of the recordings in rerun's web viewer under headless Chromium.

``make viewer-shots`` (or ``python -m analysis.viewer_shots --out outputs/viewer-shots``)
runs a damping sweep of the spring-mass-damper (a multirun of 31 values of
``system.zeta``, given out of order) and one single run into a scratch store, serves
rerun's web viewer (``rerun --serve-web``) and each recording (over HTTP) on loopback
ports, opens the recording in the web viewer under headless Chromium, waits until the
picture stops changing, and writes ``sweep.png`` and ``run.png`` to the output folder. It is how the views of
:mod:`pipeline.io.recording` are checked by eye: the sweep's curves coloured by
``system.zeta`` in numeric order with no legend over them, the first point in "One
point"; the run's primitives in distinct colours, its states on one view per unit.

Needs a Chromium (or Chrome) executable: on Debian or Ubuntu ``apt-get install
chromium``; elsewhere set ``CHROMIUM=/path/to/chrome``. Without one the script exits
with one line saying so, and writes nothing. The viewer is the ``rerun`` executable
beside this interpreter (the rerun-sdk of the environment, so the viewer's version is
the recordings' own). Chromium draws the viewer with its software renderer
(SwiftShader); no display is needed.

Chromium is driven through its DevTools protocol over a websocket; the small client
here uses the standard library only, so the script needs nothing beyond the project.
"""

from __future__ import annotations

import argparse
import base64
import http.server
import json
import os
import re
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from urllib.parse import quote, urlparse

ROOT = Path(__file__).resolve().parent.parent

#: The sweep: 31 damping ratios, deliberately not in order (0.9 before 0.15 as text).
SWEEP_ZETAS = (0.9, 0.15, 0.05, 0.5, *(round(0.2 + 0.01 * i, 2) for i in range(27)))

WINDOW = (1600, 1000)


class ShotError(RuntimeError):
    """Something the screenshots need is missing or failed (one line)."""


def find_chromium() -> str:
    """The Chromium executable (``CHROMIUM``, else the usual names on PATH)."""
    named = os.environ.get("CHROMIUM")
    if named:
        if shutil.which(named):
            return shutil.which(named)
        raise ShotError(f"viewer-shots: CHROMIUM={named} is not an executable")
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    raise ShotError("viewer-shots: no Chromium found (install it: apt-get install chromium; or set "
                    "CHROMIUM=/path/to/chrome)")


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_listening(port: int, *, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.2)
    raise ShotError(f"viewer-shots: nothing listened on 127.0.0.1:{port} within {timeout_s:g} s")


class DevTools:
    """A minimal client of Chromium's DevTools protocol: one websocket, one call at a time."""

    def __init__(self, url: str):
        parsed = urlparse(url)
        # Generous: under load, SwiftShader can take minutes over one picture of the viewer.
        self.sock = socket.create_connection((parsed.hostname, parsed.port), timeout=300)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {parsed.path} HTTP/1.1\r\nHost: {parsed.hostname}:{parsed.port}\r\n"
                           f"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           f"Sec-WebSocket-Version: 13\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ShotError("viewer-shots: Chromium closed the DevTools connection")
            head += chunk
        head, self.buffer = head.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ShotError(f"viewer-shots: DevTools refused the websocket: {head.splitlines()[0]!r}")
        self.next_id = 0

    def _exact(self, n: int) -> bytes:
        while len(self.buffer) < n:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise ShotError("viewer-shots: Chromium closed the DevTools connection")
            self.buffer += chunk
        out, self.buffer = self.buffer[:n], self.buffer[n:]
        return out

    def _send(self, opcode: int, payload: bytes) -> None:
        # Client frames are masked (RFC 6455, 5.3).
        mask = os.urandom(4)
        n = len(payload)
        length = bytes([0x80 | n]) if n < 126 else (bytes([0x80 | 126]) + struct.pack(">H", n) if n < 1 << 16
                                                    else bytes([0x80 | 127]) + struct.pack(">Q", n))
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(bytes([0x80 | opcode]) + length + mask + masked)

    def _message(self) -> str:
        parts = []
        while True:
            first, second = self._exact(2)
            n = second & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._exact(8))[0]
            payload = self._exact(n)
            opcode = first & 0x0F
            if opcode == 9:  # ping
                self._send(10, payload)
                continue
            if opcode == 8:
                raise ShotError("viewer-shots: Chromium closed the DevTools connection")
            parts.append(payload)
            if first & 0x80:
                return b"".join(parts).decode()

    def call(self, method: str, **params):
        self.next_id += 1
        self._send(1, json.dumps({"id": self.next_id, "method": method, "params": params}).encode())
        while True:
            message = json.loads(self._message())
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise ShotError(f"viewer-shots: {method}: {message['error'].get('message')}")
                return message.get("result", {})

    def close(self) -> None:
        self.sock.close()


def _stop_group(proc: subprocess.Popen) -> None:
    """End ``proc`` and the processes it started (its own session's group, by its id)."""
    import signal

    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)


def screenshot(*, chromium: str, url: str, out: Path, settle_s: float = 8.0, same: int = 3, least_s: float = 40.0,
               timeout_s: float = 300.0) -> None:
    """Open ``url`` in headless Chromium and write a PNG of it once ``same`` pictures
    taken ``settle_s`` apart are the same and ``least_s`` have passed (the viewer has
    loaded and drawn; under load SwiftShader can leave two frames alike while it is
    still reading), or at ``timeout_s``."""
    port = free_port()
    with tempfile.TemporaryDirectory(prefix="viewer-shots-chromium-") as profile:
        browser = subprocess.Popen(
            [chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             "--hide-scrollbars", "--no-first-run", "--no-default-browser-check", f"--user-data-dir={profile}",
             f"--window-size={WINDOW[0]},{WINDOW[1]}", f"--remote-debugging-port={port}", url],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            wait_listening(port)
            pages = []
            deadline = time.monotonic() + 30
            while not pages and time.monotonic() < deadline:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as answer:
                    pages = [p for p in json.load(answer) if p.get("type") == "page"]
                time.sleep(0.2)
            if not pages:
                raise ShotError("viewer-shots: Chromium opened no page")
            tools = DevTools(pages[0]["webSocketDebuggerUrl"])
            try:
                tools.call("Emulation.setDeviceMetricsOverride", width=WINDOW[0], height=WINDOW[1],
                           deviceScaleFactor=1, mobile=False)
                previous, alike, start = None, 1, time.monotonic()
                while True:
                    time.sleep(settle_s)
                    picture = tools.call("Page.captureScreenshot", format="png")["data"]
                    alike = alike + 1 if picture == previous else 1
                    elapsed = time.monotonic() - start
                    if (alike >= same and elapsed >= least_s) or elapsed > timeout_s:
                        break
                    previous = picture
                out.write_bytes(base64.b64decode(picture))
            finally:
                tools.close()
        finally:
            _stop_group(browser)


class _FileHandler(http.server.SimpleHTTPRequestHandler):
    """Serves one folder, with the CORS header the web viewer's fetch needs (it is on
    another port), quietly."""

    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args) -> None:  # no line per request
        pass


def serve_and_shoot(*, recording: Path, chromium: str, out: Path) -> None:
    """Serve rerun's web viewer and ``recording`` on loopback and take a screenshot.

    The viewer fetches the whole file over HTTP (``?url=http://.../name.rrd``) rather
    than from rerun's gRPC proxy: the proxy streams it, and under load the picture was
    taken while the stream lagged minutes behind (half a sweep drawn)."""
    import functools
    import threading

    rerun = Path(sys.executable).parent / "rerun"
    if not rerun.is_file():
        rerun = shutil.which("rerun")
        if rerun is None:
            raise ShotError("viewer-shots: no 'rerun' executable beside the interpreter or on PATH")
    web, grpc = free_port(), free_port()
    files = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                            functools.partial(_FileHandler, directory=str(recording.parent)))
    threading.Thread(target=files.serve_forever, name="viewer-shots-files", daemon=True).start()
    # --serve-web with no recording: the web viewer alone (and an idle gRPC proxy).
    # In a session of its own: the ``rerun`` entry point runs the viewer's binary as a
    # child, which outlived a terminate of the entry point alone.
    server = subprocess.Popen([str(rerun), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web),
                               "--port", str(grpc)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_listening(web)
        source = quote(f"http://127.0.0.1:{files.server_address[1]}/{recording.name}", safe="")
        screenshot(chromium=chromium, url=f"http://127.0.0.1:{web}/?url={source}", out=out)
    finally:
        _stop_group(server)
        files.shutdown()
        files.server_close()


def _cli(args: list[str], *, cwd: Path) -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=900)
    if proc.returncode != 0:
        raise ShotError(f"viewer-shots: python -m pipeline {' '.join(args)} failed: "
                        f"{(proc.stderr.strip().splitlines() or ['?'])[-1]}")
    return proc.stdout


def _recording_of(stdout: str) -> Path:
    found = re.findall(r"recording: (\S+\.rrd)", stdout)
    if not found:
        raise ShotError("viewer-shots: the run named no recording (are recordings off? RERUN=off)")
    return Path(found[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "outputs" / "viewer-shots", help="folder of the PNGs")
    args = parser.parse_args(argv)
    try:
        chromium = find_chromium()
        args.out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix="viewer-shots-") as scratch:
            scratch = Path(scratch)
            store = scratch / "store"
            zetas = ",".join(str(z) for z in SWEEP_ZETAS)
            sweep = _cli(["-m", "system=smd", f"system.zeta={zetas}", "sim.samples=401", f"store.root={store}",
                          f"hydra.sweep.dir={scratch / 'multirun'}"], cwd=scratch)
            single = _cli(["system=smd", "sim.samples=1001", f"store.root={store}", f"hydra.run.dir={scratch / 'run'}"],
                          cwd=scratch)
            for name, stdout in (("sweep", sweep), ("run", single)):
                out = args.out / f"{name}.png"
                serve_and_shoot(recording=_recording_of(stdout), chromium=chromium, out=out)
                print(f"viewer-shots: {out}")
    except ShotError as exc:
        print(exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
