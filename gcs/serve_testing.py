"""Test and benchmark support for ``gcs serve``: the server as a process, and Debian's headless Chromium.

``ServeProcess`` starts ``python -m gcs.cli serve`` on an ephemeral port, reads
the URL it prints, and always stops it. ``chromium`` opens Debian's
``/usr/bin/chromium`` through ``/usr/bin/chromedriver`` with the flags that
keep it from reaching for the network (this machine has none to offer) and a
fresh profile; ``MissingBrowser`` says what to install when it is absent.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-dev-shm-usage", "--window-size=1500,950")
URL = re.compile(r"live map at (http://\S+)")
TOKEN = re.compile(r"every request must carry this token: (\S+)")


class MissingBrowser(RuntimeError):
    """Chromium or its driver is not installed (``make setup`` installs both as root)."""


class ServeProcess:
    """``gcs serve`` as a child process; ``url`` once it listens, ``generated_token`` if it printed one."""

    def __init__(self, argv: list[str], log_path: Path, *, start_timeout: float = 30.0) -> None:
        self.argv = [sys.executable, "-m", "gcs.cli", "serve", *argv]
        self.log_path, self.err_path = log_path, log_path.with_suffix(".err")
        self.start_timeout = start_timeout
        self.proc: subprocess.Popen[bytes] | None = None
        self.url = ""
        self.generated_token: str | None = None

    def __enter__(self) -> ServeProcess:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        with open(self.log_path, "wb") as out, open(self.err_path, "wb") as err:
            self.proc = subprocess.Popen(self.argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=env,
                                         start_new_session=True)
        deadline = time.monotonic() + self.start_timeout
        while time.monotonic() < deadline:
            if m := URL.search(self.log_path.read_text(errors="replace")):
                self.url = m.group(1)
                if t := TOKEN.search(self.err_path.read_text(errors="replace")):
                    self.generated_token = t.group(1)
                return self
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"gcs serve did not start: {self.log_path.read_text()} {self.err_path.read_text()}")

    @property
    def base(self) -> str:
        """The URL without its query (the token)."""
        return self.url.split("?")[0]

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM (a clean stop), then kill if it will not go; the exit code."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5.0)
        return self.proc.returncode

    def __exit__(self, *exc: object) -> None:
        self.stop()


def chromium(profile_dir: Path | None = None) -> Any:
    """A headless Chromium WebDriver on a fresh profile; the caller quits it."""
    if not (Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists()):
        raise MissingBrowser(f"{CHROMIUM} and {CHROMEDRIVER} are needed: apt-get install chromium chromium-driver")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    options.page_load_strategy = "eager"  # DOM ready is enough: the live page never stops working, callers poll it
    profile = profile_dir or Path(tempfile.mkdtemp(prefix="gcs-serve-chromium-"))
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={profile}"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    driver.set_page_load_timeout(30)
    driver.set_script_timeout(30)
    if profile_dir is None:
        driver._gcs_profile = profile  # removed by quit()
    return driver


def open_page(driver: Any, url: str) -> None:
    """Navigate to ``url``; a busy renderer that times out the navigation is not an error (the caller polls the DOM)."""
    from selenium.common.exceptions import TimeoutException

    try:
        driver.get(url)
    except TimeoutException:  # chromedriver's 'timed out receiving message from renderer' on a loaded machine
        pass


def quit_browser(driver: Any) -> None:
    """Quit and remove a profile that :func:`chromium` made up."""
    profile = getattr(driver, "_gcs_profile", None)
    driver.quit()
    if profile is not None:
        shutil.rmtree(profile, ignore_errors=True)
