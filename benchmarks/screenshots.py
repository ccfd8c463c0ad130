"""Screenshots of each shipped config's recording in Rerun's web viewer, in headless Chromium.

For each config: run it headless (or take a run folder given with --run), serve its recording
with the web viewer bundled in rerun-sdk on 127.0.0.1 (:func:`sparsectl.view.serve_web`), load
it in Debian's ``chromium`` (headless, software rendering) driven over the DevTools protocol,
and take screenshots until every view of the run's layout shows content. Reports JSON per
config: time to the first frame (navigation to the first screenshot in which every view has
content), time until the recording has loaded (the time panel stops moving: the screenshot
kept), per-view pixel checks, and whether the 3-D scene's content is framed (inside the
view, not touching its edges, not a speck). Writes the screenshots to --images.

    python benchmarks/screenshots.py [--configs quickstart semg_hand ...] [--images DIR]

Exit code 0 when every config passes, 1 when one fails, 2 for bad input (no chromium).
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = (
    "quickstart",
    "robots_hand_bottle",
    "semg_hand",
    "semg_bionic_arm",
    "embedders_pca_rss2007",
)
"""The configs screenshotted by default: one per kind of run that runs headless here."""
WIDTH, HEIGHT = 1600, 1000
TOP_PX, BOTTOM_PX = 36, 34
"""Rows of the viewer's top bar and collapsed time panel (measured on its screenshots at this
window size); the views share the rest."""
CHROMIUM_FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
    f"--window-size={WIDTH},{HEIGHT}",
]


# ---------------------------------------------------------------- DevTools over a WebSocket


class DevTools:
    """A minimal DevTools-protocol client (RFC 6455 text frames over a plain socket)."""

    def __init__(self, ws_url: str) -> None:
        from urllib.parse import urlparse

        u = urlparse(ws_url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=60)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n".encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise RuntimeError(f"DevTools refused the WebSocket: {head[:80]!r}")
        self.next_id = 0

    def _recv_exact(self, n: int) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            part = self.sock.recv(n - len(buf))
            if not part:
                raise ConnectionError("DevTools closed the connection")
            buf += part
        return bytes(buf)

    def _recv_message(self) -> str:
        data = bytearray()
        while True:
            b0, b1 = self._recv_exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._recv_exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._recv_exact(8))[0]
            data += self._recv_exact(n)
            if b0 & 0x80:  # FIN: the last fragment
                return data.decode()

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        payload = json.dumps({"id": self.next_id, "method": method, "params": params}).encode()
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x81]) + (
            bytes([0x80 | n])
            if n < 126
            else bytes([0x80 | 126]) + struct.pack(">H", n)
            if n < 65536
            else bytes([0x80 | 127]) + struct.pack(">Q", n)
        )
        body = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(head + mask + body)
        while True:  # events arrive in between: skip to our answer
            msg = json.loads(self._recv_message())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return dict(msg.get("result", {}))

    def close(self) -> None:
        self.sock.close()


class Browser:
    """Headless Chromium with one page, driven over DevTools; ended by its pid."""

    def __init__(self, exe: str) -> None:
        self.profile = tempfile.mkdtemp(prefix="sparsectl-chromium-")
        self.proc = subprocess.Popen(
            [exe, *CHROMIUM_FLAGS, f"--user-data-dir={self.profile}", "about:blank"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        port_file = Path(self.profile) / "DevToolsActivePort"
        end = time.monotonic() + 60
        while not port_file.is_file() or len(port_file.read_text().split()) < 2:
            if time.monotonic() > end or self.proc.poll() is not None:
                self.stop()
                raise RuntimeError("chromium did not open its DevTools port")
            time.sleep(0.1)
        try:
            self._attach(int(port_file.read_text().split()[0]))
        except Exception:
            self.stop()
            raise

    def _attach(self, port: int) -> None:
        with socket.create_connection(("127.0.0.1", port)) as s:
            s.sendall(f"GET /json/list HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode())
            raw = b""
            while not raw.rstrip().endswith(b"]"):
                raw += s.recv(65536)
        pages = json.loads(raw.split(b"\r\n\r\n", 1)[1])
        page = next(p for p in pages if p.get("type") == "page")
        self.tools = DevTools(page["webSocketDebuggerUrl"])
        self.tools.call("Page.enable")

    def open(self, url: str) -> None:
        self.tools.call("Page.navigate", url=url)

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        for _ in range(100):  # while a navigation swaps the page's renderer, it has no frame
            try:
                shot = self.tools.call("Page.captureScreenshot", format="png")
                break
            except RuntimeError as exc:
                if "Not attached" not in str(exc):
                    raise
                time.sleep(0.1)
        else:
            raise RuntimeError("the page never got a frame to capture")
        png = base64.b64decode(shot["data"])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def stop(self) -> None:
        tools = getattr(self, "tools", None)
        if tools is not None:
            tools.close()
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, 15)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, 9)
                self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)


# ---------------------------------------------------------------- pixel checks


def view_checks(img: np.ndarray, regions: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per view: the share of pixels that differ from its background (the most common
    colour), of coloured ones, and for the 3-D view whether the content is framed."""
    h, w = img.shape[:2]
    top, bottom = TOP_PX, h - BOTTOM_PX
    out = []
    for r in regions:
        x0, y0, x1, y1 = r["box"]
        # inside the view, below its title bar, away from the borders
        px0, px1 = int(x0 * w) + 8, int(x1 * w) - 8
        py0 = int(top + y0 * (bottom - top)) + 40
        py1 = int(top + y1 * (bottom - top)) - 8
        crop = img[py0:py1, px0:px1].astype(int)
        flat = crop.reshape(-1, 3)
        colours, counts = np.unique(flat // 4, axis=0, return_counts=True)
        bg = colours[counts.argmax()] * 4
        differs = np.abs(crop - bg).sum(axis=2) > 30
        saturated = (crop.max(axis=2) - crop.min(axis=2)) > 60
        check: dict[str, Any] = {
            "view": r["title"],
            "kind": r["kind"],
            "content": round(float(differs.mean()), 4),
            "coloured": round(float((differs & saturated).mean()), 4),
        }
        need_colour = r["kind"] in ("3d", "2d", "series", "image")
        check["ok"] = check["content"] > 0.002 and (not need_colour or check["coloured"] > 0.0005)
        if r["kind"] == "3d":
            ys, xs = np.nonzero(differs)
            if len(xs):
                ch, cw = differs.shape
                margin = [xs.min() / cw, 1 - xs.max() / cw, ys.min() / ch, 1 - ys.max() / ch]
                area = (xs.max() - xs.min()) * (ys.max() - ys.min()) / (cw * ch)
                check["margins"] = [round(float(m), 3) for m in margin]
                check["bbox_area"] = round(float(area), 3)
                check["framed"] = bool(min(margin) > 0.01 and area > 0.1)
            else:
                check["framed"] = False
            check["ok"] = check["ok"] and check["framed"]
        out.append(check)
    return out


# ---------------------------------------------------------------- one config


def shoot(browser: Browser, run_dir: Path, image: Path | None, timeout_s: float) -> dict[str, Any]:
    from sparsectl import config as cfg
    from sparsectl.blueprint import Layout
    from sparsectl.view import read_recorded, serve_web

    run = cfg.load(run_dir / "config.yaml")
    recorded, _ = read_recorded(run_dir / "recording.rrd")
    regions = Layout.for_run(run).regions(recorded)
    viewer = serve_web([run_dir / "recording.rrd"])
    try:
        t0 = time.perf_counter()
        browser.open(viewer.url)
        shots = 0
        while True:
            img = browser.screenshot()
            shots += 1
            checks = view_checks(img, regions)
            elapsed = time.perf_counter() - t0
            if all(c["ok"] for c in checks) or elapsed > timeout_s:
                break
            time.sleep(0.25)
        # then until the time panel stops moving: the whole recording has arrived (what the
        # reviewer sees once the viewer has settled)
        strip = img[-BOTTOM_PX:]
        while time.perf_counter() - t0 < timeout_s:
            time.sleep(1.0)
            img = browser.screenshot()
            if np.array_equal(img[-BOTTOM_PX:], strip):
                break
            strip = img[-BOTTOM_PX:]
        loaded = time.perf_counter() - t0
        checks = view_checks(img, regions)
    finally:
        viewer.stop()
    if image is not None:
        from PIL import Image

        image.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(img).save(image)
    ok = all(c["ok"] for c in checks)
    return {
        "config": run.name,
        "ok": ok,
        "first_frame_s": round(elapsed, 2) if elapsed <= timeout_s else None,
        "loaded_s": round(loaded, 2),
        "screenshots": shots,
        "views": checks,
        "image": str(image) if image else None,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--configs", nargs="*", default=list(CONFIGS), help="names in configs/")
    p.add_argument("--run", action="append", default=[], help="a run folder to use as is")
    p.add_argument("--images", default=str(ROOT / "docs" / "images"), help="PNG folder")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds per config")
    p.add_argument("--duration", type=float, help="override loop.duration_s of each run")
    args = p.parse_args(argv)
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        print("screenshots: error: no chromium on PATH (apt-get install chromium)", file=sys.stderr)
        return 2
    runs = [Path(r) for r in args.run]
    work = Path(tempfile.mkdtemp(prefix="sparsectl-shots-"))
    for name in args.configs if not runs else []:
        path = ROOT / "configs" / f"{name}.yaml"
        if not path.is_file():
            print(f"screenshots: error: no config {path}", file=sys.stderr)
            return 2
        cmd = [sys.executable, "-m", "sparsectl", "run", str(path), "--out", str(work / name)]
        if args.duration is not None:
            cmd += ["--duration", str(args.duration)]
        subprocess.run(cmd, check=True, capture_output=True)
        runs.append(work / name)
    browser = Browser(exe)
    results = []
    try:
        for run_dir in runs:
            image = Path(args.images) / f"review-{run_dir.name}.png" if args.images else None
            results.append(shoot(browser, run_dir, image, args.timeout))
    finally:
        browser.stop()
        shutil.rmtree(work, ignore_errors=True)
    print(json.dumps(results, indent=2))
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
