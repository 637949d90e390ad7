"""Headless Chromium for the view tests, driven by Selenium's WebDriver with the system's Chromium and chromedriver
(Debian's chromium, chromium-driver; .ci/run installs them). Nothing is downloaded at run time: both paths are given
to Selenium and Selenium Manager runs offline."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from proc_helpers import PATIENCE

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--window-size=1400,900"]  # fmt: skip
WIDTH, HEIGHT = 1400, 900  # the page's viewport (screenshots have this size)


def chromium_path() -> str | None:
    """The system Chromium, or None; None too when its WebDriver (chromedriver) or Selenium is missing."""
    if chromedriver_path() is None:
        return None
    try:
        import selenium  # noqa: F401
    except ImportError:
        return None
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def chromedriver_path() -> str | None:
    return shutil.which("chromedriver") or next((p for p in ("/usr/bin/chromedriver",) if os.path.exists(p)), None)


class Browser:
    """``with Browser(url) as b: b.evaluate("document.title")``; ``b.wait_for(expr, timeout)``, ``b.screenshot(path)``.

    A fresh profile (``--user-data-dir``) per browser, deleted at close."""

    def __init__(self, url: str, timeout: float = 60.0) -> None:
        os.environ.setdefault("SE_OFFLINE", "true")  # Selenium Manager: never fetch a driver or a browser
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        exe, driver = chromium_path(), chromedriver_path()
        if exe is None or driver is None:
            raise FileNotFoundError("chromium or chromedriver not found (apt-get install chromium chromium-driver)")
        self.profile = tempfile.mkdtemp(prefix="flycam_chromium_")
        options = webdriver.ChromeOptions()
        options.binary_location = exe
        for flag in (*FLAGS, f"--user-data-dir={self.profile}"):
            options.add_argument(flag)
        try:
            self.driver = webdriver.Chrome(options=options, service=Service(executable_path=driver))
        except Exception:
            shutil.rmtree(self.profile, ignore_errors=True)
            raise
        self.driver.set_page_load_timeout(timeout)
        self.driver.set_script_timeout(timeout)
        # the viewport exactly WIDTH x HEIGHT, whatever the window around it
        metrics = {"width": WIDTH, "height": HEIGHT, "deviceScaleFactor": 1, "mobile": False}
        self.driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", metrics)
        self.driver.get(url)

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression (a Promise is awaited); RuntimeError if it throws."""
        from selenium.common.exceptions import WebDriverException

        try:
            return self.driver.execute_script(f"return ({expression});")
        except WebDriverException as exc:
            raise RuntimeError(f"{expression}: {exc.msg}") from None

    def evaluate_async(self, expression: str) -> Any:
        """Evaluate an expression that yields a Promise and return what it resolves to."""
        return self.evaluate(expression)

    def wait_for(self, expression: str, timeout: float, period: float = 0.25) -> Any:
        """Poll ``expression`` until it is truthy; returns its value (raises AssertionError after ``PATIENCE *
        timeout`` s: a bound on a hang, proc_helpers.PATIENCE)."""
        timeout = PATIENCE * timeout
        from selenium.common.exceptions import TimeoutException
        from selenium.webdriver.support.ui import WebDriverWait

        last: list[Any] = [None]

        def truthy(_driver: Any) -> Any:
            try:
                last[0] = self.evaluate(expression)
            except RuntimeError as exc:  # e.g. the page is still loading: its elements do not exist yet
                last[0] = exc
                return False
            return last[0]

        try:
            return WebDriverWait(self.driver, timeout, poll_frequency=period).until(truthy)
        except TimeoutException:
            what = f"page never satisfied {expression!r} in {timeout:g} s (last value {last[0]!r})"
            raise AssertionError(what) from None

    def screenshot(self, path: Path) -> Path:
        self.driver.save_screenshot(str(path))
        return path

    def close(self) -> None:
        driver = getattr(self, "driver", None)
        if driver is not None:
            driver.quit()  # ends chromedriver and its Chromium
            self.driver = None
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
