"""Open recordings in headless Chromium (through selenium): screenshots and page queries.

Used by the browser test and to make the README picture. Needs Debian's ``chromium`` and
``chromium-driver`` (``apt-get install -y chromium chromium-driver``; ``.ci/run`` does it)
and ``selenium`` (in the ``test`` extra). Paths can be overridden with ``IKT_CHROMIUM``
and ``IKT_CHROMEDRIVER``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

INSTALL_HINT = ("install Chromium and its driver: `apt-get install -y chromium chromium-driver` "
                "(Debian/Ubuntu, as root; .ci/run does this), then `pip install selenium`")

# Headless flags that keep Chromium quiet on a machine without network or GPU; WebGL then
# runs on SwiftShader, which Chromium only allows when asked.
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader", "--hide-scrollbars")


class BrowserMissing(RuntimeError):
    """Chromium, its driver or selenium is not installed."""


def find_chromium() -> tuple[str, str]:
    """Paths of the Chromium binary and of chromedriver; BrowserMissing says how to install them."""
    browser = os.environ.get("IKT_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    driver = os.environ.get("IKT_CHROMEDRIVER") or shutil.which("chromedriver")
    missing = [name for name, path in (("chromium", browser), ("chromedriver", driver)) if not path]
    if missing:
        raise BrowserMissing(f"{' and '.join(missing)} not found; {INSTALL_HINT}")
    return browser, driver


@contextmanager
def chromium(width: int = 1200, height: int = 800, log_network: bool = False):
    """A selenium driver for headless Chromium with a fresh profile; closed on exit."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError as exc:
        raise BrowserMissing(f"selenium is not installed; {INSTALL_HINT}") from exc
    browser, driver_path = find_chromium()
    with tempfile.TemporaryDirectory(prefix="ikt-chromium-") as profile:
        options = webdriver.ChromeOptions()
        options.binary_location = browser
        for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}"):
            options.add_argument(flag)
        if log_network:
            options.set_capability("goog:loggingPrefs", {"performance": "ALL"})
        driver = webdriver.Chrome(service=Service(driver_path), options=options)
        try:
            # --window-size sizes the window, not the page: fix the viewport (and one pixel per
            # CSS pixel) so that a screenshot is width x height
            driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                                   {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
            yield driver
        finally:
            driver.quit()


def load_recording(driver, path: str | Path, timeout: float = 90.0) -> dict:
    """Open a recording and wait until its scene is replayed; returns the page's status.

    Raises RuntimeError if the page reports an error.
    """
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(Path(path).resolve().as_uri())
    WebDriverWait(driver, timeout).until(
        lambda d: d.execute_script("return document.body.dataset.iktReady || document.body.dataset.iktError"))
    status = driver.execute_script("return Object.assign({}, document.body.dataset)")
    if "iktError" in status:
        raise RuntimeError(f"recording failed to open in Chromium: {status['iktError']}")
    wait_rendered(driver)
    return status


def wait_rendered(driver) -> None:
    """Mark the scene dirty and return after two animation frames, i.e. once it is drawn."""
    driver.execute_async_script(
        "const done = arguments[arguments.length - 1]; viewer.set_dirty();"
        "requestAnimationFrame(() => requestAnimationFrame(() => done(true)));")


def seek(driver, t: float) -> None:
    """Pause the animation and show time `t` (s)."""
    driver.execute_script("viewer.animator.pause(); viewer.animator.seek(arguments[0]);"
                          "viewer.animator.display_progress(arguments[0]);", float(t))
    wait_rendered(driver)


def screenshot(recording: str | Path, png: str | Path, t: float | None = None,
               width: int = 1200, height: int = 800) -> Path:
    """Render `recording` (at time `t`, else where it starts) to the PNG file `png`."""
    from ..files import as_path, write_bytes

    png = as_path(png, "png")
    with chromium(width, height) as driver:
        load_recording(driver, recording)
        if t is not None:
            seek(driver, t)
        image = driver.get_screenshot_as_png()
    return write_bytes(png, image, "png")  # a temporary file renamed: an interrupted write keeps the old file
