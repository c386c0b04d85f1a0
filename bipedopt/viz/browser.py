"""Screenshots of HTML pages with headless Chromium (for tests and the docs figures).

Needs a ``chromium`` (Debian: ``apt-get install chromium``) or ``google-chrome``
executable; WebGL runs on the SwiftShader software renderer, so no GPU or
display is needed.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

from bipedopt.viz.meshcat_player import ViewerError

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable (``$BIPEDOPT_CHROMIUM`` first), or None."""
    env = os.environ.get("BIPEDOPT_CHROMIUM")
    if env and shutil.which(env):
        return shutil.which(env)
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot(url: str | Path, png: str | Path, *, width: int = 800, height: int = 600,
               budget_ms: int = 5000, timeout: float = 180.0) -> Path:
    """Render ``url`` (a URL or an HTML file) in headless Chromium and save a PNG.

    Args:
        url: ``http://...``, ``file://...`` (a ``#t=...`` fragment is kept) or a path.
        png: the image to write.
        width: window width [px].
        height: window height [px].
        budget_ms: virtual time the page gets before the screenshot [ms].
        timeout: wall-clock limit [s].

    Returns:
        The PNG path.

    Raises:
        ViewerError: no browser is installed, or it failed or wrote no image.
    """
    exe = find_chromium()
    if exe is None:
        raise ViewerError("no Chromium executable found",
                          "Install it (Debian: apt-get install chromium) or set "
                          "BIPEDOPT_CHROMIUM to its path.")
    if isinstance(url, Path) or "://" not in str(url):
        url = Path(url).resolve().as_uri()
    png = Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    png.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="bipedopt-chromium-") as profile:
        args = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
                "--enable-unsafe-swiftshader", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run",
                "--hide-scrollbars", f"--user-data-dir={profile}",
                f"--window-size={width},{height}", f"--virtual-time-budget={budget_ms}",
                f"--screenshot={png}", str(url)]
        # Own process group, so that a hung browser is stopped with all its helpers.
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)
        try:
            _, stderr = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired as err:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            raise ViewerError(f"{exe} did not finish within {timeout:.0f} s") from err
    if not png.is_file():
        tail = (stderr or "").strip().splitlines()[-1:] or [""]
        raise ViewerError(f"{exe} wrote no screenshot (exit code {proc.returncode}): "
                          f"{tail[0]}")
    return png
