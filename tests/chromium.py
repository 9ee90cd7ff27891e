"""Headless Chromium driven over the DevTools protocol: what a user's browser fetches from a page.

Small on purpose: launch, open a URL, watch the network for a while, take a screenshot.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--window-size=1400,900"]


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


@dataclass
class PageVisit:
    requests: dict[str, str] = field(default_factory=dict)  # request id -> URL
    received: dict[str, int] = field(default_factory=dict)  # request id -> bytes

    def bytes_from(self, port: int) -> int:
        return sum(n for rid, n in self.received.items() if f":{port}/" in self.requests.get(rid, ""))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def visit(url: str, seconds: float, screenshot: Path | None = None,
          until: Callable[[PageVisit], bool] | None = None, after_load_s: float | None = None) -> PageVisit:
    """Open `url` in a fresh headless Chromium, recording every response's bytes, until `until(visit)` holds,
    `after_load_s` after the page's load event, or at the latest after `seconds`; then the screenshot."""
    with _browser() as ws:
        return asyncio.run(_drive(ws, url, seconds, screenshot, until, after_load_s))


@contextlib.contextmanager
def _browser() -> Iterator[str]:
    """A fresh headless Chromium on about:blank; its page's DevTools socket. It goes, renderers and all."""
    port = _free_port()
    with tempfile.TemporaryDirectory(prefix="footprobe-chromium-", ignore_cleanup_errors=True) as profile:
        # its own process group: the renderers and the GPU process go with it
        proc = subprocess.Popen([chromium(), *FLAGS, f"--user-data-dir={profile}", f"--remote-debugging-port={port}",
                                 "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        try:
            yield _page_socket(port)
        finally:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def _page_socket(port: int, timeout_s: float = 30.0) -> str:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                pages = [t for t in json.load(r) if t["type"] == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise TimeoutError("chromium did not open its DevTools port")
        time.sleep(0.2)


async def _drive(ws_url: str, url: str, seconds: float, screenshot: Path | None,
                 until: Callable[[PageVisit], bool] | None, after_load_s: float | None) -> PageVisit:
    import websockets

    seen = PageVisit()
    async with websockets.connect(ws_url, max_size=None) as ws:
        ids = iter(range(1, 1_000_000))

        async def call(method: str, **params: object) -> int:
            n = next(ids)
            await ws.send(json.dumps({"id": n, "method": method, "params": params}))
            return n

        await call("Network.enable")
        await call("Page.enable")
        await call("Page.navigate", url=url)
        shot_id = None
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            if left <= 0 and shot_id is None:
                if screenshot is None:
                    break
                shot_id = await call("Page.captureScreenshot", format="png")
                left = 30.0
            try:
                msg = json.loads(await asyncio.wait_for(ws.recv(), timeout=max(left, 0.1)))
            except TimeoutError:
                if shot_id is None:
                    continue
                break
            params = msg.get("params", {})
            if msg.get("method") == "Page.loadEventFired" and after_load_s is not None:
                deadline = min(deadline, time.monotonic() + after_load_s)
            if msg.get("method") == "Network.requestWillBeSent":
                seen.requests[params["requestId"]] = params["request"]["url"]
            elif msg.get("method") == "Network.dataReceived":
                rid = params["requestId"]
                seen.received[rid] = seen.received.get(rid, 0) + params["dataLength"]
                if until is not None and shot_id is None and until(seen):
                    deadline = time.monotonic()  # what was waited for has arrived
            elif shot_id is not None and msg.get("id") == shot_id:
                screenshot.write_bytes(base64.b64decode(msg["result"]["data"]))  # type: ignore[union-attr]
                break
    return seen


@dataclass
class Settled:
    frames: list[tuple[float, bytes]]  # (seconds since navigation, PNG) of every picture taken
    still: bool  # the picture stopped changing before the timeout

    def populated_at(self, box: tuple[int, int, int, int], tolerance: float = 0.005) -> float | None:
        """When the region `box` (left, top, right, bottom) first came within `tolerance` (a fraction of its
        pixels) of its final picture, and stayed there: every panel drawn with its data, short of a few pixels'
        detail (the header's and side panels' notifications are outside `box`)."""
        import io

        import numpy as np
        from PIL import Image

        if not self.still:
            return None
        crops = [np.asarray(Image.open(io.BytesIO(png)).convert("RGB").crop(box)) for _, png in self.frames]
        off = [float(np.any(c != crops[-1], axis=-1).mean()) for c in crops]
        k = len(off) - 1
        while k > 0 and off[k - 1] <= tolerance:
            k -= 1
        return self.frames[k][0]


def settle(url: str, timeout_s: float, still_s: float = 5.0, every_s: float = 0.5) -> Settled:
    """Open `url` and screenshot it every `every_s` (a busy page answers later), until the picture has not
    changed for `still_s`, or `timeout_s`."""
    with _browser() as ws:
        return asyncio.run(_settle(ws, url, timeout_s, still_s, every_s))


async def _settle(ws_url: str, url: str, timeout_s: float, still_s: float, every_s: float) -> Settled:
    import websockets

    async with websockets.connect(ws_url, max_size=None) as ws:
        ids = iter(range(1, 1_000_000))
        loaded = False

        async def call(method: str, **params: object) -> dict | None:
            nonlocal loaded
            n = next(ids)
            await ws.send(json.dumps({"id": n, "method": method, "params": params}))
            while True:
                msg = json.loads(await ws.recv())
                loaded = loaded or msg.get("method") == "Page.loadEventFired"
                if msg.get("id") == n:
                    return msg.get("result")  # None: an error (no page to capture until it has loaded)

        await call("Page.enable")
        start = time.monotonic()
        await call("Page.navigate", url=url)
        frames: list[tuple[float, bytes]] = []
        changed = start
        while time.monotonic() - start < timeout_s:
            shot = await call("Page.captureScreenshot", format="png")
            if shot is not None and loaded:
                png = base64.b64decode(shot["data"])
                now = time.monotonic()
                if not frames or png != frames[-1][1]:
                    changed = now
                elif now - changed >= still_s:
                    frames.append((now - start, png))
                    return Settled(frames, True)
                frames.append((now - start, png))
            await asyncio.sleep(every_s)
        return Settled(frames, False)
