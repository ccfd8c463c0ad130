"""Screenshots of each shipped config's recording in Rerun's web viewer, in headless Chromium.

For each config: run it headless (or take a run folder given with --run), write the recording
``sparsectl view --web`` serves (:func:`sparsectl.view.write_review`: the run's layout first,
then its data), serve it with the web viewer bundled in rerun-sdk on 127.0.0.1
(:func:`sparsectl.view.serve_web`) and open it in Debian's ``chromium`` (headless, software
rendering, every host name but 127.0.0.1 unresolvable: the viewer's font, update and
telemetry requests never leave the machine), driven over the DevTools protocol. With
--compare CONFIG, two runs of it (seeds 1 and 2) open side by side in one recording.

What is timed: Chromium is started first, outside the timer, on an empty page of the set
viewport (default 1280 x 800). The clock starts when the page is navigated to the viewer's URL
and stops at the first frame the page draws in which every view of the run's layout passes the
pixel checks below: the viewer downloaded and started, fetched the recording, applied its
layout and drew its content. Frames come from DevTools' screencast (the frames the
compositor produces, as PNGs stamped with the time they were drawn), so the figure is the
browser's own and does not include the time taken to check it. The screencast skips the frames
drawn while the previous one waits for its acknowledgement, and sends none while the page
draws nothing new: when none came for PROBE_S the page is captured instead, stamped with the
time it was asked for (later than it was drawn: never in the figure's favour); ``captures``
counts them. Reported per opening: ``page_s`` (the viewer's page loaded), ``wasm_s`` (its
43 MB of WebAssembly fetched), ``viewer_s`` (the viewer started: it asks for the recording),
``first_frame_s`` and ``loaded_s`` (the time panel stopped changing: the whole recording is
in), and ``cpu_to_first_frame_s``, the CPU time Chromium's processes used until the first
frame reached the script (a figure the machine's other load inflates less than the wall
time); with --repeat N the same URL is opened N times and the medians reported, with the
load average around them.

The checks, per view of the layout (where each lands: :meth:`Layout.regions`): the share of
pixels that differ from the view's background (the most common colour) and of coloured ones
(not an empty panel, not the welcome page), and for 3-D views that the content is framed
(inside the view, not touching its edges, not a speck). The screenshot kept (a PNG, once the
recording is in) goes to --images.

    python benchmarks/screenshots.py [--configs quickstart semg_hand ...] [--compare quickstart]
        [--repeat 5] [--images DIR]

Exit code 0 when every config passes, 1 when one fails, 2 for bad input (no chromium).
"""

from __future__ import annotations

import argparse
import base64
import collections
import io
import json
import os
import select
import shutil
import socket
import statistics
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
    "bionic_arm_grasp",
    "semg_stereo_bionic_arm",
    "leap_aubo_mapping",
    "leap_aubo_pick_place",
    "embedders_pca_rss2007",
)
"""The configs screenshotted by default (with :data:`GUI_CONFIGS`): the shipped configs that
run here, one or more per kind of run."""
GUI_CONFIGS = ("dlr_hand_mouse",)
"""Configs that need a display (a Tk window, real time): run under ``xvfb-run`` for
:data:`GUI_DURATION_S` with the PyBullet GUI off (the recording, hence the layout, is the
same; nobody moves the mouse, so the cursor stays put)."""
GUI_DURATION_S = 8.0
WIDTH, HEIGHT = 1280, 800
TOP_PX, BOTTOM_PX = 36, 34
"""Rows of the viewer's top bar and collapsed time panel, in CSS pixels (measured on its
screenshots); the views share the rest."""
SETTLE_S, SETTLE_FRAMES, IDLE_S = 3.0, 3, 20.0
"""The recording counts as in when the time panel has not changed for SETTLE_S over at least
SETTLE_FRAMES frames (on a busy machine a frame can take longer than SETTLE_S), or when no
frame changed it for IDLE_S (the page draws nothing new: nothing changes)."""
PROBE_S = 5.0
"""With no screencast frame for this long, the page is captured (see :func:`open_timed`)."""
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
    # only loopback: the viewer also asks for Google fonts, GitHub releases and telemetry
    "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
]


# ---------------------------------------------------------------- DevTools over a WebSocket


class DevTools:
    """A minimal DevTools-protocol client (RFC 6455 text frames over a plain socket); the
    events that arrive while waiting for an answer are kept for :meth:`event`."""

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
        self.events: collections.deque[dict[str, Any]] = collections.deque()

    def _recv_exact(self, n: int) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            part = self.sock.recv(n - len(buf))
            if not part:
                raise ConnectionError("DevTools closed the connection")
            buf += part
        return bytes(buf)

    def _recv_message(self) -> dict[str, Any]:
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
                return dict(json.loads(data.decode()))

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
        while True:  # events arrive in between: keep them, skip to our answer
            msg = self._recv_message()
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return dict(msg.get("result", {}))
            if "method" in msg:
                self.events.append(msg)

    def event(self, timeout_s: float) -> dict[str, Any] | None:
        """The next event, waiting at most ``timeout_s``; None when none came."""
        if self.events:
            return self.events.popleft()
        ready, _, _ = select.select([self.sock], [], [], max(timeout_s, 0.0))
        if not ready:
            return None
        msg = self._recv_message()
        return msg if "method" in msg else None

    def close(self) -> None:
        self.sock.close()


class Browser:
    """Headless Chromium with one page of ``width`` x ``height`` CSS pixels, driven over
    DevTools; ended by its pid."""

    def __init__(self, exe: str, width: int = WIDTH, height: int = HEIGHT) -> None:
        self.profile = tempfile.mkdtemp(prefix="sparsectl-chromium-")
        self.size = (width, height)
        self.proc = subprocess.Popen(
            [exe, *CHROMIUM_FLAGS, f"--window-size={width},{height}"]
            + [f"--user-data-dir={self.profile}", "about:blank"],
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
        self.tools.call("Network.enable")
        # the page's own size, whatever the window's chrome takes (--window-size is the window)
        w, h = self.size
        metrics = {"width": w, "height": h, "deviceScaleFactor": 1, "mobile": False}
        self.tools.call("Emulation.setDeviceMetricsOverride", **metrics)

    def blank(self) -> None:
        """An empty page (between openings: nothing of the previous one keeps running)."""
        self.tools.call("Page.navigate", url="about:blank")
        time.sleep(0.5)
        self.tools.events.clear()

    def attached(self, method: str, **params: Any) -> dict[str, Any]:
        """A page call that waits out the moments a navigation swaps the page's renderer
        (DevTools answers "Not attached to an active page" then)."""
        for _ in range(100):
            try:
                return self.tools.call(method, **params)
            except RuntimeError as exc:
                if "Not attached" not in str(exc):
                    raise
                time.sleep(0.1)
        raise RuntimeError(f"{method}: the page never got attached")

    def screenshot(self) -> np.ndarray:
        """A PNG capture of the page (slow under software rendering: for the kept image)."""
        from PIL import Image

        png = base64.b64decode(self.attached("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def cpu_s(self) -> float:
        """CPU time (user + system, s) used so far by Chromium's processes (its process
        group), those that ended included (in their parent's children's times)."""
        tick = os.sysconf("SC_CLK_TCK")
        total = 0
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:  # the process ended meanwhile
                continue
            if int(fields[3]) == self.proc.pid:  # fields[3]: the process group, = session here
                total += sum(int(f) for f in fields[11:15])  # utime stime cutime cstime
        return total / tick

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
    colour), of coloured ones, and for 3-D views whether the content is framed."""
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
        check: dict[str, Any] = {"view": r["title"], "kind": r["kind"]}
        if "run" in r:
            check["run"] = r["run"]
        if crop.size == 0:
            out.append({**check, "content": 0.0, "coloured": 0.0, "ok": False})
            continue
        # the background: the most common colour, quantised to 4 levels
        q = crop // 4
        codes = (q[..., 0] << 12) | (q[..., 1] << 6) | q[..., 2]
        code = int(np.bincount(codes.ravel()).argmax())
        bg = np.array([code >> 12, (code >> 6) & 63, code & 63]) * 4
        differs = np.abs(crop - bg).sum(axis=2) > 30
        saturated = (crop.max(axis=2) - crop.min(axis=2)) > 60
        check["content"] = round(float(differs.mean()), 4)
        check["coloured"] = round(float((differs & saturated).mean()), 4)
        need_colour = r["kind"] in ("3d", "2d", "series", "image")
        check["ok"] = check["content"] > 0.002 and (not need_colour or check["coloured"] > 0.0005)
        if r["kind"] == "series":
            # the legend sits in the plot's top-right corner and is coloured too: the plotted
            # marks must show beyond it (a series runs along the time axis, a sparse one is
            # drawn as points), or an empty plot with a legend would pass
            ch, cw = differs.shape
            marks = differs & saturated
            marks[: ch // 2, cw // 2 :] = False
            check["plotted"] = round(float(marks.mean()), 4)
            check["ok"] = check["ok"] and check["plotted"] > 0.0002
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


# ---------------------------------------------------------------- one opening, timed


def _decode(data: str) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))


def open_timed(
    browser: Browser, url: str, regions: list[dict[str, Any]], timeout_s: float
) -> dict[str, Any]:
    """Open ``url`` on a blank page and follow its frames (see the module docstring): the
    timings, in seconds from the navigation, and the number of frames drawn."""
    tools = browser.tools
    browser.blank()
    w, h = browser.size
    # PNG, not JPEG: JPEG's halved chroma resolution fades a plot's 1-pixel coloured lines
    # below the checks' threshold
    browser.attached("Page.startScreencast", format="png", maxWidth=w, maxHeight=h)
    cpu0 = browser.cpu_s()
    t0 = time.time()  # the frames' and the network's wall-clock stamps are on this clock
    tools.call("Page.navigate", url=url)
    marks: dict[str, float] = {}
    mono_to_wall: float | None = None
    frames = 0
    strip: np.ndarray | None = None
    changed_at: float | None = None
    unchanged = 0  # frames since the time panel last changed
    last_frame = 0.0
    captured = 0
    wasm_id = ""

    def seen(img: np.ndarray, at: float) -> None:
        nonlocal strip, changed_at, unchanged
        if "first_frame_s" not in marks and all(c["ok"] for c in view_checks(img, regions)):
            marks["first_frame_s"] = at
            # when it reached us, a little after it was drawn: an upper bound
            marks["cpu_to_first_frame_s"] = browser.cpu_s() - cpu0
        if strip is None or not np.array_equal(strip, img[-BOTTOM_PX:]):
            strip, changed_at, unchanged = img[-BOTTOM_PX:], at, 0
        else:
            unchanged += 1

    try:
        while time.time() - t0 < timeout_s:
            now = time.time() - t0
            if changed_at is not None and "first_frame_s" in marks:
                quiet = now - changed_at
                if (unchanged >= SETTLE_FRAMES and quiet > SETTLE_S) or quiet > IDLE_S:
                    break
            if frames and now - last_frame > PROBE_S and "viewer_s" in marks:
                # the screencast skips the frames drawn before the last one is acknowledged,
                # and sends nothing while the page draws nothing new: a page gone still after
                # a skipped frame is captured instead, stamped when asked for (an upper bound)
                shot = browser.attached("Page.captureScreenshot", format="png")
                seen(_decode(shot["data"]), now)
                captured += 1
                last_frame = now
            msg = tools.event(0.5)
            if msg is None:
                continue
            method, p = msg["method"], msg.get("params", {})
            if method == "Page.screencastFrame":
                tools.call("Page.screencastFrameAck", sessionId=p["sessionId"])  # the next one
                at = float(p["metadata"]["timestamp"]) - t0
                frames += 1
                last_frame = time.time() - t0
                seen(_decode(p["data"]), at)
            elif method == "Network.requestWillBeSent":
                mono_to_wall = p["wallTime"] - p["timestamp"]
                req = p["request"]["url"]
                if req.endswith(".wasm"):
                    wasm_id = p["requestId"]
                elif "ReadMessages" in req or req.endswith(".rrd"):
                    marks.setdefault("viewer_s", p["wallTime"] - t0)
            elif method == "Network.loadingFinished" and mono_to_wall is not None:
                if p["requestId"] == wasm_id:
                    marks["wasm_s"] = p["timestamp"] + mono_to_wall - t0
            elif method == "Page.loadEventFired" and mono_to_wall is not None:
                marks.setdefault("page_s", p["timestamp"] + mono_to_wall - t0)
    finally:
        browser.attached("Page.stopScreencast")
    if changed_at is not None and "first_frame_s" in marks:  # all in, and all drawn
        marks["loaded_s"] = max(changed_at, marks["first_frame_s"])
    order = ("page_s", "wasm_s", "viewer_s", "first_frame_s", "loaded_s", "cpu_to_first_frame_s")
    out: dict[str, Any] = {k: round(marks[k], 2) if k in marks else None for k in order}
    out["frames"] = frames
    out["captures"] = captured
    return out


def shoot(
    browser: Browser,
    run_dirs: Path | list[Path],
    image: Path | None,
    timeout_s: float,
    repeat: int = 1,
    compact: bool = True,
) -> dict[str, Any]:
    """Open one run (or several side by side) ``repeat`` times as ``sparsectl view --web``
    serves it, then check and keep the settled page."""
    from sparsectl.view import find_runs, serve_web, write_review

    dirs = [run_dirs] if isinstance(run_dirs, Path) else list(run_dirs)
    runs = find_runs([str(d) for d in dirs])
    work = Path(tempfile.mkdtemp(prefix="sparsectl-shot-"))
    try:
        t = time.perf_counter()
        regions = write_review(runs, work / "review.rrd", compact=compact)
        write_s = time.perf_counter() - t
        viewer = serve_web([work / "review.rrd"])
        try:
            load_before = os.getloadavg()
            openings = [open_timed(browser, viewer.url, regions, timeout_s) for _ in range(repeat)]
            load_after = os.getloadavg()
            img = browser.screenshot()  # settled: the last opening's recording is all in
        finally:
            viewer.stop()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    checks = view_checks(img, regions)
    if image is not None:
        from PIL import Image

        image.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(img).save(image)
    firsts = [o["first_frame_s"] for o in openings]
    median: dict[str, float | None] = {}
    for key in (
        "page_s",
        "wasm_s",
        "viewer_s",
        "first_frame_s",
        "loaded_s",
        "cpu_to_first_frame_s",
    ):
        values = [o[key] for o in openings if o[key] is not None]
        median[key] = round(statistics.median(values), 2) if len(values) == len(openings) else None
    return {
        "config": " + ".join(r.name for r in runs),
        "ok": all(c["ok"] for c in checks) and None not in firsts,
        "viewport": list(browser.size),
        "first_frame_s": median["first_frame_s"],
        "median": median,
        "openings": openings,
        "write_review_s": round(write_s, 2),
        "compact": compact,
        "load_avg_before": [round(x, 2) for x in load_before],
        "load_avg_after": [round(x, 2) for x in load_after],
        "views": checks,
        "image": str(image) if image else None,
    }


# ---------------------------------------------------------------- main


def run_config(name: str, out: Path, extra: list[str]) -> Path:
    """Run ``configs/<name>.yaml`` headless into ``out`` (a GUI config under xvfb-run)."""
    cmd = [sys.executable, "-m", "sparsectl", "run", str(ROOT / "configs" / f"{name}.yaml")]
    cmd += ["--out", str(out), *extra]
    if name in GUI_CONFIGS:
        xvfb = shutil.which("xvfb-run")
        if xvfb is None:
            raise SystemExit("screenshots: error: xvfb-run is needed for " + name)
        cmd = [xvfb, "-a", *cmd, "--set", "robot.gui=false"]
        if "--duration" not in extra:
            cmd += ["--duration", str(GUI_DURATION_S)]
    subprocess.run(cmd, check=True, capture_output=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--configs", nargs="*", default=[*CONFIGS, *GUI_CONFIGS], help="names in configs/"
    )
    p.add_argument("--run", action="append", default=[], help="a run folder to use as is")
    p.add_argument("--compare", metavar="CONFIG", help="also: two seeds of CONFIG side by side")
    p.add_argument("--images", default=str(ROOT / "docs" / "images"), help="PNG folder ('' none)")
    p.add_argument("--timeout", type=float, default=180.0, help="seconds per opening")
    p.add_argument("--repeat", type=int, default=1, help="openings per config (medians)")
    p.add_argument("--width", type=int, default=WIDTH)
    p.add_argument("--height", type=int, default=HEIGHT)
    p.add_argument("--duration", type=float, help="override loop.duration_s of each run")
    p.add_argument(
        "--no-compact",
        action="store_true",
        help="serve the recorder's chunks as they are (to measure what compaction buys)",
    )
    args = p.parse_args(argv)
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        print("screenshots: error: no chromium on PATH (apt-get install chromium)", file=sys.stderr)
        return 2
    names = [] if args.run else list(args.configs)
    for name in names + ([args.compare] if args.compare else []):
        if not (ROOT / "configs" / f"{name}.yaml").is_file():
            print(f"screenshots: error: no config configs/{name}.yaml", file=sys.stderr)
            return 2
    extra = ["--duration", str(args.duration)] if args.duration is not None else []
    work = Path(tempfile.mkdtemp(prefix="sparsectl-shots-"))
    jobs: list[tuple[str, list[Path]]] = [(Path(r).name, [Path(r)]) for r in args.run]
    jobs += [(n, [run_config(n, work / n, extra)]) for n in names]
    if args.compare:
        pair = [
            run_config(args.compare, work / f"seed-{s}", [*extra, "--seed", str(s)]) for s in (1, 2)
        ]
        jobs.append((f"compare-{args.compare}", pair))
    browser = Browser(exe, args.width, args.height)
    results = []
    try:
        for label, dirs in jobs:
            image = Path(args.images) / f"review-{label}.png" if args.images else None
            compact = not args.no_compact
            results.append(shoot(browser, dirs, image, args.timeout, args.repeat, compact))
    finally:
        browser.stop()
        shutil.rmtree(work, ignore_errors=True)
    print(json.dumps(results, indent=2))
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
