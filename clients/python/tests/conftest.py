"""Process harness for the client's tests: the real `articulate` binary over real iceoryx2.

Each test gets its own temp dir and service names (test name, pid, counter), so nothing is
shared with other tests or daemons; processes are synchronised on readiness lines and exits,
never on sleeps; WATCHDOG only turns a hang into a failure.
"""

import itertools
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

WATCHDOG = 120.0
ROOT = Path(__file__).resolve().parents[3]
CLIENT = ROOT / "clients" / "python"
BUNDLED_CSV = ROOT / "examples" / "data" / "synthetic_units.csv"
DEMO_TOML = ROOT / "examples" / "data" / "demo.toml"
_COUNTER = itertools.count()


def articulate_bin() -> str:
    """The binary under test: $ARTICULATE_BIN (set by ci.sh and the cargo test that runs it)."""
    path = os.environ.get("ARTICULATE_BIN")
    if not path or not os.access(path, os.X_OK):
        pytest.fail(f"ARTICULATE_BIN must name the articulate binary, got {path!r}")
    return path


class Env:
    """Temp dir, unique service names and a daemon config (demo.toml's keys + these)."""

    def __init__(self, tmp_path: Path, test: str, daemon_extra: str = "", demo: bool = False):
        base = f"articulate-py/{test}/{os.getpid()}/{next(_COUNTER)}"
        tmp_path.mkdir(parents=True, exist_ok=True)
        self.dir = tmp_path
        self.frames = f"{base}/frames"
        self.events = f"{base}/events"
        self.stats = tmp_path / "stats.json"
        self.config = tmp_path / "config.toml"
        # demo.toml has only a [daemon] section: its keys join ours there.
        demo_keys = ""
        if demo:
            demo_keys = "\n".join(
                l for l in DEMO_TOML.read_text().splitlines() if l.strip() != "[daemon]"
            )
        self.config.write_text(
            f'[ipc]\nframes_service = "{self.frames}"\nevents_service = "{self.events}"\n'
            f'[daemon]\nstats_file = "{self.stats}"\nstats_interval_s = 3600.0\n'
            f"{daemon_extra}\n{demo_keys}\n"
        )

    def final_stats(self) -> dict:
        s = json.loads(self.stats.read_text())
        assert s["final_record"], "the stats file is not the final record"
        return s


class Proc:
    """A child process whose stderr (and optionally stdout) lines arrive on queues."""

    def __init__(self, args, capture_stdout=False, env=None):
        self.args = [str(a) for a in args]
        self.child = subprocess.Popen(
            self.args,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE if capture_stdout else subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "ARTICULATE_LOG": "info", **(env or {})},
        )
        self.stderr = self._lines(self.child.stderr)
        self.stdout = self._lines(self.child.stdout) if capture_stdout else None
        self.stderr_seen = []

    @staticmethod
    def _lines(stream) -> "queue.Queue":
        q = queue.Queue()

        def pump():
            for line in stream:
                q.put(line.rstrip("\n"))
            q.put(None)

        threading.Thread(target=pump, daemon=True).start()
        return q

    @classmethod
    def daemon(cls, env: Env) -> "Proc":
        p = cls([articulate_bin(), "daemon", "--config", env.config])
        p.wait_stderr("daemon ready")
        return p

    @classmethod
    def listen(cls, env: Env) -> "Proc":
        p = cls([articulate_bin(), "listen", "--json", "--config", env.config], True)
        p.wait_stderr("listening on")
        return p

    def wait_stderr(self, pattern: str) -> str:
        """Blocks until a stderr line contains `pattern`; fails on EOF or the watchdog."""
        deadline = time.monotonic() + WATCHDOG
        while True:
            try:
                line = self.stderr.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                line = None
            if line is None:
                pytest.fail(f"waiting for {pattern!r} from {self.args}; stderr:\n"
                            + "\n".join(self.stderr_seen))
            self.stderr_seen.append(line)
            if pattern in line:
                return line

    def wait_exit(self) -> int:
        """The exit code (under the watchdog), with the rest of stderr collected."""
        try:
            code = self.child.wait(timeout=WATCHDOG)
        except subprocess.TimeoutExpired:
            self.child.kill()
            pytest.fail(f"{self.args} did not exit; stderr:\n" + "\n".join(self.stderr_seen))
        while (line := self.stderr.get(timeout=WATCHDOG)) is not None:
            self.stderr_seen.append(line)
        return code

    def terminate(self) -> None:
        """SIGTERM, then asserts a clean exit."""
        self.child.send_signal(signal.SIGTERM)
        code = self.wait_exit()
        assert code == 0, f"{self.args} exited {code}:\n" + "\n".join(self.stderr_seen)

    def stdout_lines(self) -> list:
        out = []
        while (line := self.stdout.get(timeout=WATCHDOG)) is not None:
            out.append(line)
        return out

    def stderr_count(self, pattern: str) -> int:
        return sum(pattern in l for l in self.stderr_seen)

    def kill(self) -> None:
        if self.child.poll() is None:
            self.child.kill()
            self.child.wait()


@pytest.fixture
def procs():
    """Processes a test starts; any still running at its end are killed."""
    started = []
    yield started
    for p in started:
        p.kill()


def python_example(name: str, *args, capture_stdout=True) -> Proc:
    """`python examples/NAME ARGS...` with the test's interpreter (the venv's)."""
    return Proc([sys.executable, CLIENT / "examples" / name, *args], capture_stdout)
