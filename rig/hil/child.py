"""The firmware child process: started with the parent's whole configuration, watched
while the run goes, and tied to its parent's life.

The parent (`FirmwareChild`) starts ``python -m rig.run --child-config JSON``, waits for
its "ready" line on a pipe, and a watcher thread sets the run's stop event the moment the
child dies, so a lock-step plant does not wait out its answer timeout tick after tick.
The child's stderr goes to a file, never a pipe (a pipe whose reader falls behind would
block the child mid-run); the parent copies it to its own stderr when the child ends and
keeps its last line for the report.

The child (`tie_to_parent`) asks the kernel for SIGTERM when its parent dies
(``PR_SET_PDEATHSIG``), and checks that the parent it was started by is still its
parent (the parent may have died before the request was made).
"""

__all__ = ["PARENT_PID_ENV", "FirmwareChild", "tie_to_parent"]

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import tempfile
import threading
from typing import IO

PARENT_PID_ENV = "TLFM_RIG_PARENT_PID"
_PR_SET_PDEATHSIG = 1
WATCH_S = 0.05  # how often the watcher asks whether the child is alive


def tie_to_parent() -> None:
    """In the child: end (SIGTERM, handled as an interrupt) when the parent dies."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    want = os.environ.get(PARENT_PID_ENV)
    if want is not None and want.isdigit() and os.getppid() != int(want):
        os.kill(os.getpid(), signal.SIGTERM)  # the parent is already gone


class FirmwareChild:
    """A running firmware child process, as its parent sees it."""

    def __init__(self, config_json: str, stop: threading.Event) -> None:
        r, w = os.pipe()
        cmd = [sys.executable, "-m", "rig.run", "--child-config", config_json]
        env = {**os.environ, PARENT_PID_ENV: str(os.getpid())}
        self._err: IO[bytes] = tempfile.TemporaryFile()  # noqa: SIM115 (closed by finish)
        self.proc = subprocess.Popen(
            [*cmd, "--ready-fd", str(w)], pass_fds=(w,), stderr=self._err, env=env
        )
        os.close(w)
        self.last_line = ""
        self.died = False  # the child ended before the parent asked it to
        self._stop = stop
        self._done = threading.Event()
        self._ready = self._read_ready(r)
        self._watch = threading.Thread(target=self._watcher, daemon=True)
        self._watch.start()

    @staticmethod
    def _read_ready(fd: int) -> bool:
        with os.fdopen(fd, "rb") as ready:
            return ready.readline() == b"ready\n"

    @property
    def ready(self) -> bool:
        return self._ready

    def _forward(self) -> None:
        """Copy what the child wrote to stderr to ours, once, keeping its last line."""
        if self._err.closed:
            return
        self._err.seek(0)
        text = self._err.read().decode(errors="replace")
        self._err.close()
        lines = [line for line in text.splitlines() if line.strip()]
        if lines:
            self.last_line = lines[-1].rstrip()
            sys.stderr.write(text if text.endswith("\n") else text + "\n")
            sys.stderr.flush()

    def _watcher(self) -> None:
        while not self._done.wait(WATCH_S):
            if self.proc.poll() is not None:
                self.died = True
                self._stop.set()
                return

    def expect_end(self) -> None:
        """From now on the child's end is expected (the parent is sending STOP)."""
        self._done.set()

    def finish(self, timeout: float) -> int | None:
        """Stop watching and wait for the child to end (kill it after ``timeout`` s)."""
        self._done.set()
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._forward()
        return self.proc.returncode

    def describe_end(self) -> str | None:
        """Why the child's end is a failure of the run, or None if it ended cleanly."""
        rc = self.proc.poll()
        if rc == 0 and not self.died:
            return None
        if rc is None:
            how = "did not stop and was killed"
        elif rc < 0:
            how = f"was killed by {signal.Signals(-rc).name}"
        elif rc == 0:
            how = "ended before the run did"
        else:
            how = f"exited with code {rc}"
        last = f": {self.last_line}" if self.last_line else ""
        return f"the firmware process {how}{last}"
