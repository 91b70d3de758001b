"""Debian's Chromium and chromedriver for the headless-browser test, installed once.

Installing them (``apt-get``, as root) takes a minute or more, mostly download and
unpacking. :func:`start_install` starts it in a background thread when the test is
collected, so it overlaps the rest of the suite; :func:`chromium` waits for it. A lock
file makes concurrent pytest workers (and runs) install once: the others wait and find
the binaries.
"""

from __future__ import annotations

import fcntl
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import pytest

#: The apt command, run only when chromium or chromedriver is missing.
INSTALL = "apt-get update -qq && apt-get install -y -qq chromium chromium-driver"
#: Held while one process checks for and installs the packages.
LOCK = Path(tempfile.gettempdir()) / "gpi-cosim-tests-chromium.lock"

_started: dict[str, threading.Thread] = {}
_outcome: dict[str, str] = {}  # "why" -> the reason the browser is missing, if it is


def installed() -> bool:
    """Whether both chromium and chromedriver are on PATH."""
    return bool(shutil.which("chromium") and shutil.which("chromedriver"))


def _install() -> None:
    """Install the packages under :data:`LOCK` unless present; note why if that failed."""
    if installed():
        return
    if shutil.which("apt-get") is None:
        _outcome["why"] = "Chromium is not installed and this machine has no apt-get"
        return
    with open(LOCK, "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)  # another worker may be installing: wait
        try:
            if installed():
                return
            done = subprocess.run(["sh", "-c", INSTALL], capture_output=True, text=True,
                                  env={"DEBIAN_FRONTEND": "noninteractive",
                                       "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"})
            if done.returncode != 0:
                _outcome["why"] = ("Chromium could not be installed: "
                                   f"{done.stderr.strip()[-200:]}")
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def start_install() -> None:
    """Start :func:`_install` in a background thread, once per process, if needed."""
    if not installed() and "thread" not in _started:
        _started["thread"] = threading.Thread(target=_install, daemon=True,
                                              name="install-chromium")
        _started["thread"].start()


def chromium() -> tuple[str, str]:
    """Paths of chromium and chromedriver, waiting for (or running) their install.

    Skips the calling test when they cannot be had (no apt-get, or the install failed).
    """
    thread = _started.get("thread")
    if thread is not None:
        thread.join()
    else:
        _install()
    if not installed():
        pytest.skip(_outcome.get("why", "Chromium is not installed"))
    return shutil.which("chromium"), shutil.which("chromedriver")
