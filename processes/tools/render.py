"""A picture of a recording as Rerun's web viewer shows it: `python -m zenav.processes.tools.render
RUN_DIR [--out PNG]` serves the `rerun` CLI's web viewer and the run's .rrd files on loopback, opens
the viewer on those files in headless Chromium (software WebGL) and saves a screenshot taken through
the DevTools protocol once the data has arrived (Chromium's own --screenshot fires before it does).
The files are merged into one of few large chunks and go over plain HTTP: as they are, or streamed
through the viewer's gRPC proxy, they load far slower.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import functools
import http.server
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import urllib.request
from pathlib import Path

from zenav.common.runtime.spawn import free_port

CHROMIUM = ("chromium", "chromium-browser", "google-chrome")
CHROMIUM_FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--hide-scrollbars"]


MIN_WAIT_S = 20.0  # [s] wall: before the first shot, the viewer starts loading
SETTLE_EVERY_S = 10.0  # [s] wall: between shots while it still changes
# shots in a row alike before the picture counts as done: while the viewer decodes a large file it
# draws nothing new for a while, so two alike are not yet the end
SETTLED_SHOTS = 3


class RenderError(Exception):
    """What stopped the picture, in one line."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m zenav.processes.tools.render",
                                description="Screenshot a run in Rerun's web viewer (headless Chromium).")
    p.add_argument("run", type=Path, help="a run folder (its *.rrd) or one .rrd file")
    p.add_argument("--out", type=Path, default=Path("run.png"), help="PNG to write (default %(default)s)")
    p.add_argument("--wait-s", type=float, default=240.0,
                   help="at most this many seconds for the viewer to load and draw: the shot is taken "
                        "once the picture stops changing (default %(default)s)")
    p.add_argument("--size", default="1600,1000", help="window size W,H in pixels (default %(default)s)")
    return p


def rrd_files(run: Path) -> list[Path]:
    files = [run] if run.suffix == ".rrd" else sorted(run.glob("*.rrd"))
    files = [f for f in files if f.is_file() and not f.name.endswith(".partial.rrd")]
    if not files:
        raise RenderError(f"no .rrd recording in {run}")
    return files


def executable(names, what: str) -> str:
    here = Path(sys.executable).parent
    for name in names:
        exe = shutil.which(name, path=str(here)) or shutil.which(name)
        if exe:
            return exe
    raise RenderError(f"{what} not found (looked for {', '.join(names)})")


def viewer_url(web_port: int, files_port: int, files: list[Path]) -> str:
    """The web viewer's address, told to open each .rrd from the loopback file server."""
    sources = "&".join("url=" + urllib.parse.quote(f"http://127.0.0.1:{files_port}/{f.name}", safe="")
                       for f in files)
    return f"http://127.0.0.1:{web_port}/?{sources}&renderer=webgl"


class _Files(http.server.SimpleHTTPRequestHandler):
    """The run folder over HTTP to the viewer's page, which is served from another port."""

    def end_headers(self):
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args):
        pass


def serve_files(folder: Path) -> http.server.ThreadingHTTPServer:
    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(_Files, directory=str(folder)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def optimize(rerun_exe: str, files: list[Path], out: Path) -> None:
    """The files merged into one recording of few, large chunks (`rerun rrd optimize`): the web
    viewer loads a run's many small flushed chunks far slower, and draws little while it does."""
    done = subprocess.run([rerun_exe, "rrd", "optimize", *map(str, files), "-o", str(out)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines()
        raise RenderError(f"rerun rrd optimize failed: {lines[-1] if lines else done.returncode}")


def launch(cmd: list[str]) -> subprocess.Popen:
    """A helper program in its own process group (the `rerun` entry point and Chromium both start
    children), quiet."""
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


def end(proc: subprocess.Popen) -> None:
    """SIGTERM to the helper's whole process group, SIGKILL after 10 s."""
    for sig, wait_s in ((signal.SIGTERM, 10), (signal.SIGKILL, None)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def wait_http(url: str, timeout_s: float, proc: subprocess.Popen, what: str) -> bytes:
    """The body at url once it answers; RenderError when proc exits or timeout_s passes first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RenderError(f"{what} exited with code {proc.returncode} before it served {url}")
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return r.read()
        except OSError:
            time.sleep(0.2)
    raise RenderError(f"{what} did not serve {url} within {timeout_s:.0f} s")


async def _call(ws, call_id: int, method: str, params: dict) -> dict:
    """One DevTools protocol call's result (events in between are skipped)."""
    await ws.send(json.dumps({"id": call_id, "method": method, "params": params}))
    while True:
        reply = json.loads(await ws.recv())
        if reply.get("id") == call_id:
            if "error" in reply:
                raise RenderError(f"{method} failed: {reply['error'].get('message')}")
            return reply["result"]


async def _shoot(ws_url: str, width: int, height: int, wait_s: float) -> bytes:
    """Make the page's viewport width x height (the window's includes what headless keeps for its
    frame), then capture it every SETTLE_EVERY_S once MIN_WAIT_S have passed, until SETTLED_SHOTS in
    a row are the same (the viewer has all the data and its cursor is at the end) or wait_s pass."""
    import websockets

    async with websockets.connect(ws_url, max_size=64 * 2**20) as ws:
        await _call(ws, 1, "Emulation.setDeviceMetricsOverride",
                    {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
        deadline = time.monotonic() + wait_s
        await asyncio.sleep(min(MIN_WAIT_S, wait_s))
        last, alike, call_id = None, 0, 2
        while True:
            shot = base64.b64decode((await _call(ws, call_id, "Page.captureScreenshot",
                                                 {"format": "png"}))["data"])
            alike = alike + 1 if shot == last else 1
            if alike >= SETTLED_SHOTS or time.monotonic() >= deadline:
                return shot
            last, call_id = shot, call_id + 1
            await asyncio.sleep(SETTLE_EVERY_S)


def render(files: list[Path], out: Path, wait_s: float, width: int, height: int) -> None:
    """The files (all in one folder) as the web viewer draws them, saved to out as a PNG."""
    rerun_exe = executable(("rerun",), "the rerun CLI")
    chromium = executable(CHROMIUM, "Chromium (apt-get install chromium)")
    grpc_port, web_port, cdp_port = free_port(), free_port(), free_port()
    procs = []
    with tempfile.TemporaryDirectory(prefix="zenav-render-") as tmp:
        profile, merged = Path(tmp) / "profile", Path(tmp) / "run.rrd"
        optimize(rerun_exe, files, merged)
        files_server = serve_files(merged.parent)
        try:
            procs.append(launch([rerun_exe, "--serve-web", "--web-viewer-port", str(web_port),
                                 "--port", str(grpc_port)]))
            wait_http(f"http://127.0.0.1:{web_port}/", 30, procs[-1], "rerun --serve-web")
            url = viewer_url(web_port, files_server.server_address[1], [merged])
            procs.append(launch([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                 f"--remote-debugging-port={cdp_port}", f"--window-size={width},{height}",
                                 url]))
            pages = json.loads(wait_http(f"http://127.0.0.1:{cdp_port}/json", 30, procs[-1], "Chromium"))
            page = next((p for p in pages if p.get("type") == "page"), None)
            if page is None:
                raise RenderError("Chromium opened no page")
            png = asyncio.run(_shoot(page["webSocketDebuggerUrl"], width, height, wait_s))
        finally:
            for p in reversed(procs):
                end(p)
            files_server.shutdown()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(png)


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        width, height = (int(v) for v in args.size.split(","))
        render(rrd_files(args.run), args.out, args.wait_s, width, height)
    except ValueError:
        print(f"render: --size {args.size!r}: expected W,H, e.g. 1600,1000", file=sys.stderr)
        return 2
    except (RenderError, OSError) as exc:
        print(f"render: {exc}", file=sys.stderr)
        return 1
    print(f"{args.out}: {len(rrd_files(args.run))} recording(s) as the web viewer shows them")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
