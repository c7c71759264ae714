"""A throwaway PostgreSQL cluster for tests: initdb, start on loopback, a database per test.

The cluster listens on 127.0.0.1 only, on a free port, with its unix socket in its
own temporary directory, and is stopped (``pg_ctl stop -m immediate``) and deleted
at the end. PostgreSQL refuses to run as root, so as root the server binaries run
as the ``postgres`` user on a directory handed to it. Without PostgreSQL's binaries
(or without the psycopg driver) the tests that need it are skipped, saying why.
"""

from __future__ import annotations

import glob
import itertools
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

START_TIMEOUT_S = 60
"""Longest wait for the cluster to accept connections (a loaded machine is slow)."""
COMMAND_TIMEOUT_S = 120
"""Longest any one PostgreSQL command (initdb, createdb, pg_ctl) may run."""
SUPERUSER = "postgres"


def find_bindir() -> Path | None:
    """PostgreSQL's server binaries: ``pg_config --bindir``, else the newest Debian install."""
    candidates: list[str] = []
    if pg_config := shutil.which("pg_config"):
        try:
            out = subprocess.run(
                [pg_config, "--bindir"], capture_output=True, text=True, timeout=10, check=True
            )
            candidates.append(out.stdout.strip())
        except (OSError, subprocess.SubprocessError):
            pass
    candidates += sorted(
        glob.glob("/usr/lib/postgresql/*/bin"), key=lambda p: int(p.split("/")[-2]), reverse=True
    )
    for directory in candidates:
        if (Path(directory) / "initdb").is_file() and (Path(directory) / "pg_ctl").is_file():
            return Path(directory)
    return None


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PostgresCluster:
    """One running cluster; :meth:`new_database` gives each test a database of its own."""

    def __init__(self, bindir: Path, root: Path) -> None:
        self.bindir = bindir
        self.root = root
        self.data = root / "data"
        self.socket_dir = root / "socket"
        self.port = 0
        self._names = itertools.count(1)
        self._as_owner = ["runuser", "-u", SUPERUSER, "--"] if os.geteuid() == 0 else []

    def _run(self, tool: str, *args: str, as_owner: bool = True) -> str:
        command = [*(self._as_owner if as_owner else []), str(self.bindir / tool), *args]
        try:
            done = subprocess.run(
                command, capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S, cwd=self.root
            )
        except subprocess.TimeoutExpired as exc:
            raise RuntimeError(f"{tool} did not finish in {COMMAND_TIMEOUT_S} s") from exc
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} exited {done.returncode}: {done.stderr}")
        return done.stdout

    def start(self) -> None:
        """initdb, then start listening on 127.0.0.1 at a free port; bounded waits."""
        self.socket_dir.mkdir()
        if self._as_owner:
            shutil.chown(self.root, SUPERUSER)
            shutil.chown(self.socket_dir, SUPERUSER)
        self._run(
            "initdb", "-D", str(self.data), "-U", SUPERUSER, "--auth=trust",
            "--encoding=UTF8", "--no-sync",
        )  # fmt: skip
        self.port = _free_tcp_port()
        # fsync off: this cluster is thrown away; the tests restart the Store, not the host.
        options = f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.socket_dir} -c fsync=off"
        self._run(
            "pg_ctl", "start", "-D", str(self.data), "-l", str(self.root / "server.log"),
            "-w", "-t", str(START_TIMEOUT_S), "-o", options,
        )  # fmt: skip
        self._wait_ready()

    def _wait_ready(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            ready = subprocess.run(
                [str(self.bindir / "pg_isready"), "-h", "127.0.0.1", "-p", str(self.port),
                 "-t", "2"],
                capture_output=True, timeout=10,
            )  # fmt: skip
            if ready.returncode == 0:
                return
            time.sleep(0.2)
        raise RuntimeError(f"PostgreSQL on 127.0.0.1:{self.port} not ready in {START_TIMEOUT_S} s")

    def new_database(self) -> str:
        """A fresh, empty database; returns its SQLAlchemy URL."""
        name = f"swarmlink_{next(self._names)}"
        self._run(
            "createdb", "-h", "127.0.0.1", "-p", str(self.port), "-U", SUPERUSER, name,
            as_owner=False,
        )  # fmt: skip
        return f"postgresql+psycopg://{SUPERUSER}@127.0.0.1:{self.port}/{name}"

    def stop(self) -> None:
        """Stop the server if one runs on the data directory (also after a failed start)."""
        if (self.data / "postmaster.pid").exists():
            self._run("pg_ctl", "stop", "-D", str(self.data), "-m", "immediate", "-t", "30")


@contextmanager
def postgres_cluster() -> Iterator[PostgresCluster]:
    """A started cluster, stopped and deleted on exit; skips when PostgreSQL is missing."""
    pytest.importorskip("psycopg", reason="the psycopg driver is not installed (.[postgres])")
    bindir = find_bindir()
    if bindir is None:
        pytest.skip("no PostgreSQL server binaries (pg_config --bindir, /usr/lib/postgresql/*)")
    # Not pytest's tmp_path: its parents are private to this user, and as root the
    # cluster runs as the postgres user, who must reach its directory.
    root = Path(tempfile.mkdtemp(prefix="swarmlink-pg-"))
    cluster = PostgresCluster(bindir, root)
    try:
        cluster.start()
        yield cluster
    finally:
        try:
            cluster.stop()
        finally:
            shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def postgres() -> Iterator[PostgresCluster]:
    """One cluster for a test module."""
    with postgres_cluster() as cluster:
        yield cluster


@pytest.fixture
def postgres_url(postgres: PostgresCluster) -> str:
    """The URL of a fresh database on the module's cluster."""
    return postgres.new_database()
