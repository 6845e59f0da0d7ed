"""Where a run's Rerun data also goes while it runs: a viewer at a gRPC address, or one started here.

`--viewer ADDRESS` names a running viewer or server (`rerun`, `rerun --serve-web`, `rr.serve_grpc`)
by its gRPC URL `rerun+http://HOST:PORT/proxy` (HOST:PORT or PORT alone stand for that URL);
`--viewer` alone uses the viewer on Rerun's default port, starting one when none answers there.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from urllib.parse import urlsplit

from zenav.common.errors import ZenavError

DEFAULT_PORT = 9876  # Rerun's own default for a viewer's gRPC server
START_TIMEOUT_S = 20.0  # [s] wall: a viewer started here binds its port by then
REACH_TIMEOUT_S = 5.0  # [s] wall: a named viewer answers by then
_URL = re.compile(r"^rerun\+https?://[^/:]+:\d+/proxy$")


def viewer_url(address: str) -> str:
    """The gRPC URL of a viewer named as a URL, HOST:PORT or PORT; ZenavError when none of these."""
    if re.fullmatch(r"\d+", address):
        address = f"127.0.0.1:{address}"
    if re.fullmatch(r"[^/:]+:\d+", address):
        address = f"rerun+http://{address}/proxy"
    if not _URL.match(address):
        raise ZenavError(f"--viewer {address!r}: expected a Rerun gRPC URL such as "
                         f"rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy (or HOST:PORT)")
    return address


def reachable(url: str, timeout_s: float) -> bool:
    """Whether something accepts TCP connections at the URL's host and port within timeout_s."""
    parts = urlsplit(url)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((parts.hostname, parts.port), timeout=1.0):
                return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.1)


def resolve_viewer(flag: str | None, no_record: bool = False, log=None) -> str | None:
    """The viewer URL of a --viewer flag (None: no flag; "": the default viewer, started if need
    be). ZenavError, in one line, when there is no viewer to stream to; given a log (a process the
    supervisor started, which found the viewer there), a viewer gone since is a warning and None:
    the recording goes on without the live stream."""
    if flag is None:
        return None
    if no_record:
        raise ZenavError("--viewer streams what is recorded: it does not go with --no-record")
    if flag:
        url = viewer_url(flag)
        if not reachable(url, REACH_TIMEOUT_S):
            if log is not None:
                log.warning("no Rerun viewer answers at %s: recording without the live stream", url)
                return None
            raise ZenavError(f"--viewer: nothing answers at {url}; start a viewer there (rerun, or "
                             f"rerun --serve-web) or give --viewer alone to start one here")
        return url
    url = viewer_url(str(DEFAULT_PORT))
    if reachable(url, 0.0):
        return url  # a viewer already runs on the default port: the run joins it
    start_viewer(DEFAULT_PORT)
    return url


def start_viewer(port: int) -> None:
    """A native Rerun viewer on this display, listening on port, outliving the run."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ZenavError("--viewer: no display to open a Rerun viewer on (DISPLAY and WAYLAND_DISPLAY "
                         "are unset); run one where there is (rerun, or rerun --serve-web for a "
                         "browser) and give its address: --viewer rerun+http://HOST:9876/proxy")
    exe = shutil.which("rerun", path=str(os.path.dirname(sys.executable))) or shutil.which("rerun")
    if exe is None:
        raise ZenavError("--viewer: the rerun viewer executable is not installed (pip install rerun-sdk)")
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen([exe, "--port", str(port)], stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True, env={**os.environ, "RERUN_APP_ONLY": "true"})
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                err.seek(0)
                lines = err.read().decode(errors="replace").strip().splitlines()
                why = _plain(lines[-1]) if lines else "no message"
                raise ZenavError(f"--viewer: the Rerun viewer exited at start (code {proc.returncode}): {why}")
            if reachable(viewer_url(str(port)), 0.0):
                time.sleep(1.0)  # its server binds before its window opens, which may still fail
                if proc.poll() is None:
                    return
                continue
            time.sleep(0.2)
    raise ZenavError(f"--viewer: the Rerun viewer did not listen on port {port} within "
                     f"{START_TIMEOUT_S:.0f} s")


def _plain(line: str) -> str:
    """A log line without its terminal colour codes."""
    return re.sub(r"\x1b\[[0-9;]*m", "", line).strip()
