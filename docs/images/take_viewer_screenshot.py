"""Take the README's screenshot of the viewer: `selftof view --serve` opened in headless Chromium.

Usage (Chromium installed, e.g. Debian's `chromium` package):

    python docs/images/take_viewer_screenshot.py out.mcap docs/images/viewer.png [VIEW OPTIONS]

It serves the log with `selftof view LOG --serve` on free ports, opens the web viewer in headless
Chromium (WebGL through ANGLE's SwiftShader software renderer: no GPU, no display), waits for the
recording to load, captures the page through the DevTools protocol (Chromium's own --screenshot
does not wait for the viewer's WebAssembly to start) and writes the PNG. Extra arguments go to
`selftof view` (e.g. --stride 3). Standard library only, besides selftof's own dependencies.
"""

from __future__ import annotations

import argparse
import base64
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
from typing import Any

WINDOW = (1600, 900)
# WebSocket frame opcodes and flags (RFC 6455).
_FIN_TEXT = 0x81
_MASKED = 0x80
_LEN16, _LEN64 = 126, 127


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _DevTools:
    """The smallest Chrome DevTools Protocol client: one page, text frames, no extensions."""

    def __init__(self, ws_url: str) -> None:
        host, path = ws_url.removeprefix("ws://").split("/", 1)
        name, port = host.split(":")
        self.sock = socket.create_connection((name, int(port)))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            f"GET /{path} HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n".encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(4096)
        self.buffer = bytearray(head.split(b"\r\n\r\n", 1)[1])
        self.next_id = 0
        self.console: list[str] = []

    def _read(self, n: int) -> bytes:
        while len(self.buffer) < n:
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                raise EOFError("DevTools connection closed")
            self.buffer.extend(chunk)
        data = bytes(self.buffer[:n])
        del self.buffer[:n]
        return data

    def _receive(self) -> dict[str, Any]:
        message = b""
        while True:
            flags, length = self._read(2)
            size = length & 0x7F
            if size == _LEN16:
                size = struct.unpack(">H", self._read(2))[0]
            elif size == _LEN64:
                size = struct.unpack(">Q", self._read(8))[0]
            message += self._read(size)
            if flags & 0x80:
                event: dict[str, Any] = json.loads(message)
                return event

    def _send(self, payload: dict[str, Any]) -> None:
        data = json.dumps(payload).encode()
        mask = os.urandom(4)
        if len(data) < _LEN16:
            head = bytes([_FIN_TEXT, _MASKED | len(data)])
        elif len(data) < 1 << 16:
            head = bytes([_FIN_TEXT, _MASKED | _LEN16]) + struct.pack(">H", len(data))
        else:
            head = bytes([_FIN_TEXT, _MASKED | _LEN64]) + struct.pack(">Q", len(data))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def _note(self, event: dict[str, Any]) -> None:
        if event.get("method") == "Runtime.exceptionThrown":
            self.console.append(str(event["params"]["exceptionDetails"].get("text")))

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        self._send({"id": self.next_id, "method": method, "params": params})
        while True:
            event = self._receive()
            if event.get("id") == self.next_id:
                return event
            self._note(event)

    def idle(self, seconds: float) -> None:
        """Keep reading events (the page runs meanwhile) for `seconds`."""
        end = time.monotonic() + seconds
        self.sock.settimeout(0.5)
        try:
            while time.monotonic() < end:
                try:
                    self._note(self._receive())
                except TimeoutError:
                    continue
        finally:
            self.sock.settimeout(None)


def _serve(log: Path, view_args: list[str]) -> tuple[subprocess.Popen[str], str]:
    """Start `selftof view LOG --serve` and return the process and the web viewer's URL."""
    cmd = [sys.executable, "-m", "selftof_cli", "view", str(log), "--serve"]
    cmd += ["--grpc-port", str(_free_port()), "--web-port", str(_free_port()), *view_args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    url = ""
    for line in proc.stdout:
        found = re.search(r"http://\S+", line)
        if found:
            url = found.group(0)
        if line.startswith("serving;"):  # everything is logged and buffered in the server
            return proc, url
    proc.wait()
    raise SystemExit(f"selftof view exited with {proc.returncode} before serving")


def _write_small_png(png: bytes, out: Path, bits: int) -> None:
    """Write the screenshot with each channel cut to `bits` bits, so the PNG stays small (the
    README's image is kept under 500 KB); the change is invisible at 5 bits."""
    import cv2
    import numpy as np

    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    step = 1 << (8 - bits)
    image = (image // step) * step + step // 2
    ok, data = cv2.imencode(".png", image.astype(np.uint8), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise SystemExit("PNG encoding failed")
    out.write_bytes(data.tobytes())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--wait", type=float, default=60.0, help="seconds to let it load")
    parser.add_argument("--bits", type=int, default=5, help="bits kept per colour channel")
    args, view_args = parser.parse_known_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("Chromium is not installed (Debian: apt-get install chromium)")
    server, url = _serve(args.log, view_args)
    port = _free_port()
    with tempfile.TemporaryDirectory() as profile:
        browser = subprocess.Popen(
            [
                chromium,
                "--headless",
                "--no-sandbox",
                "--use-gl=angle",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                f"--user-data-dir={profile}",
                f"--window-size={WINDOW[0]},{WINDOW[1]}",
                f"--remote-debugging-port={port}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            tabs: list[dict[str, Any]] = []
            for _ in range(100):
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list") as r:
                        tabs = json.load(r)
                    break
                except OSError:
                    time.sleep(0.2)
            page = next(t for t in tabs if t.get("type") == "page")
            tools = _DevTools(page["webSocketDebuggerUrl"])
            tools.call("Runtime.enable")
            tools.call(
                "Emulation.setDeviceMetricsOverride",
                width=WINDOW[0],
                height=WINDOW[1],
                deviceScaleFactor=1,
                mobile=False,
            )
            tools.call("Page.navigate", url=url)
            tools.idle(args.wait)
            shot = tools.call("Page.captureScreenshot", format="png")
            _write_small_png(base64.b64decode(shot["result"]["data"]), args.out, args.bits)
            print(f"wrote {args.out} ({args.out.stat().st_size // 1024} KiB) from {url}")
            for line in tools.console:
                print(f"page error: {line}")
        finally:
            browser.terminate()
            browser.wait(timeout=30)
            server.terminate()
            server.wait(timeout=30)


if __name__ == "__main__":
    main()
