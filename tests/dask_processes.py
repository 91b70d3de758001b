"""A real Dask cluster for the tests: ``dask scheduler`` and ``dask worker`` processes (the
CLIs of the ``distributed`` package), run as a user of their own who cannot read the
client's files, each in its own working folder.

The user is created here (``useradd``; the tests run as root) and removed at the end,
with every process, even when a test fails. When the Python interpreter lies where the
new user cannot go (a ``/root/.pyenv``), each process runs in a private mount namespace
(``unshare -m``) in which ``/root`` is an empty tmpfs holding only that interpreter
folder: the same paths, nothing else of root's.
"""

from __future__ import annotations

import contextlib
import json
import os
import pwd
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import gpi_cosim

#: The folder on sys.path that holds the gpi_cosim under test.
PACKAGE_ROOT = str(Path(gpi_cosim.__file__).resolve().parents[1])


def missing_requirement() -> str | None:
    """Why a cluster of another user cannot be started here, or None."""
    if os.geteuid() != 0:
        return "creating the Dask workers' own user needs root (useradd)"
    for tool in ("useradd", "userdel", "runuser"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed"
    return None


def _hidden_tops() -> list[Path]:
    """The folders under /root that hold the interpreter: its environment (a virtualenv's
    prefix) and the interpreter itself (a virtualenv's python links to pyenv's, which CI
    and this machine keep under /root)."""
    tops = []
    for place in (sys.prefix, sys.base_prefix, sys.executable):
        path = Path(place).resolve()
        if path.parts[:2] == ("/", "root") and len(path.parts) > 2:
            top = Path("/root") / path.parts[2]
            if top not in tops:
                tops.append(top)
    return tops


@dataclass
class Cluster:
    """A scheduler and its workers, as ``user``, under ``base``."""

    user: str
    base: Path
    scheduler_file: Path
    processes: dict[str, subprocess.Popen] = field(default_factory=dict)

    @property
    def address(self) -> str:
        return json.loads(self.scheduler_file.read_text())["address"]

    def _command(self, name: str, arguments: list[str]) -> list[str]:
        folder = self.base / name
        env = {"HOME": str(folder), "TMPDIR": str(folder), "PATH": os.environ["PATH"],
               "PYTHONPATH": PACKAGE_ROOT, "GPI_COSIM_TEST_CACHE": str(folder / "no-fmus"),
               "DASK_TEMPORARY_DIRECTORY": str(folder), "PYTHONDONTWRITEBYTECODE": "1"}
        run = ["runuser", "-u", self.user, "--", "env", "-i",
               *(f"{k}={v}" for k, v in env.items()), sys.executable, "-m", "dask",
               *arguments]
        tops = _hidden_tops()
        if not tops:
            return run
        stashes = [self.base / f".interpreter{i}" for i in range(len(tops))]
        for stash in stashes:
            stash.mkdir(exist_ok=True)
        keep = " && ".join(f"mount --bind {top} {stash}" for top, stash in zip(tops, stashes,
                                                                               strict=True))
        back = " && ".join(f"mkdir {top} && mount --bind {stash} {top}"
                           for top, stash in zip(tops, stashes, strict=True))
        script = (f"{keep} && mount -t tmpfs -o mode=755 tmpfs /root && {back} && "
                  "exec \"$@\"")
        return ["unshare", "-m", "--propagation", "private", "sh", "-c", script, "sh", *run]

    def start(self, name: str, arguments: list[str]) -> subprocess.Popen:
        """Start ``dask ARGUMENTS`` as the user in ``base/name`` (its own process group)."""
        folder = self.base / name
        folder.mkdir()
        shutil.chown(folder, self.user, self.user)
        log = open(self.base / f"{name}.log", "wb")
        process = subprocess.Popen(self._command(name, arguments), cwd=folder, stdout=log,
                                   stderr=subprocess.STDOUT, start_new_session=True)
        log.close()
        self.processes[name] = process
        return process

    def log(self, name: str) -> str:
        return (self.base / f"{name}.log").read_text(errors="replace")[-3000:]

    def kill(self, name: str) -> None:
        """SIGKILL a process and everything in its group (its isolated children)."""
        process = self.processes[name]
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=30)

    def close(self) -> None:
        for name in list(self.processes):
            self.kill(name)


def _wait(condition, seconds: float, what: str, cluster: Cluster, name: str) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline or cluster.processes[name].poll() is not None:
            raise RuntimeError(f"{what} did not come up:\n{cluster.log(name)}")
        time.sleep(0.2)


@contextlib.contextmanager
def dask_cluster(workers: int = 2):
    """A running cluster of ``workers`` single-threaded workers without a nanny.

    Yields
    ------
    Cluster
    """
    from distributed import Client

    user = f"gpidask{os.getpid() % 100000}"
    _remove_user(user)  # left by a run killed mid-way
    subprocess.run(["useradd", "--system", "--no-create-home", "--shell",
                    "/usr/sbin/nologin", "--user-group", user], check=True,
                   capture_output=True)
    base = Path(tempfile.mkdtemp(prefix="gpi-cosim-cluster-"))
    base.chmod(0o755)
    cluster = Cluster(user, base, base / "scheduler" / "scheduler.json")
    try:
        assert pwd.getpwnam(user).pw_uid != 0
        cluster.start("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                    "--no-dashboard", "--scheduler-file",
                                    str(cluster.scheduler_file)])
        _wait(cluster.scheduler_file.exists, 60, "the scheduler", cluster, "scheduler")
        for index in range(workers):
            name = f"worker-{index}"
            cluster.start(name, ["worker", cluster.address, "--nthreads", "1", "--no-nanny",
                                 "--name", name, "--no-dashboard", "--local-directory",
                                 str(base / name)])
        with Client(cluster.address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=120)
        yield cluster
    finally:
        cluster.close()
        _remove_user(user)
        shutil.rmtree(base, ignore_errors=True)


def _remove_user(user: str) -> None:
    """``userdel``, again until the user's last process (a killed worker's child) is gone."""
    deadline = time.monotonic() + 30
    while subprocess.run(["userdel", user], capture_output=True).returncode == 8 and \
            time.monotonic() < deadline:  # 8: the user is logged in / has processes
        for pid in subprocess.run(["pgrep", "-u", user], capture_output=True,
                                  text=True).stdout.split():
            with contextlib.suppress(ProcessLookupError):
                os.kill(int(pid), signal.SIGKILL)
        time.sleep(0.2)
