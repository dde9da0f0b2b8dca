"""What a run gives back: its metrics, its verdict and its trace as numpy arrays."""

__all__ = ["RunResult"]

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rig.analysis.trace import Trace
from rig.analysis.verdict import failures
from rig.api.firmware import FirmwareEnd
from rig.cli import EXIT_FAILED_EXPECTATION, EXIT_OK, EXIT_RUN_FAILED
from rig.hil.config import RunConfig
from rig.hil.histogram import UsHistogram
from rig.hil.metrics import verdict_lines
from rig.hil.outputs import OutputError


@dataclass
class RunResult:
    """One run of a scenario.

    Attributes
    ----------
    config : RunConfig
        The configuration that ran (`Scenario.config`).
    mode : str
        ``"offline"``, ``"lockstep"`` or ``"realtime"``.
    metrics : dict
        The metrics JSON's content (docs/api/metrics.rst), with ``scenario`` (the effective
        scenario document) and ``verdict`` (every check, measured against wanted).
    trace : Trace or None
        The plant's trace (None for a firmware-only run, or a run that recorded no tick).
    error : str or None
        Why the run could not complete (``rig.run`` exits 3 on it), else None.
    write_error : OutputError or None
        The output file that could not be written, if any.
    firmware_end : FirmwareEnd or None
        How a firmware process the run started (`FirmwareCommand`) ended.
    timing : dict of str to UsHistogram
        Real time: each schedule's lateness, us (``plant``, ``firmware``).
    transitions : list of (int, int) or None
        The in-process firmware's state changes, (tick, state).
    """

    config: RunConfig
    mode: str
    metrics: dict[str, Any]
    trace: Trace | None
    error: str | None = None
    write_error: OutputError | None = None
    firmware_end: FirmwareEnd | None = None
    timing: dict[str, UsHistogram] = field(default_factory=dict)
    transitions: list[tuple[int, int]] | None = None

    @property
    def verdict(self) -> dict[str, Any]:
        """``{"passed": bool, "checks": [...]}``; no checks when nothing was expected."""
        v: dict[str, Any] = self.metrics.get("verdict", {"passed": True, "checks": []})
        return v

    @property
    def passed(self) -> bool:
        """The run completed and every expectation held."""
        return self.error is None and self.write_error is None and bool(self.verdict["passed"])

    @property
    def failures(self) -> list[str]:
        """Each failed check as one line, measured and wanted."""
        return failures(self.verdict)

    @property
    def exit_code(self) -> int:
        """What ``rig.run`` exits with, signals aside: 0, 1 (a failed expectation) or 3
        (the run failed)."""
        if self.error is not None or self.write_error is not None:
            return EXIT_RUN_FAILED
        return EXIT_FAILED_EXPECTATION if self.failures else EXIT_OK

    def summary(self) -> str:
        """The verdict as ``rig.run`` prints it (a line a check), and the error if any."""
        lines = verdict_lines(self.verdict)
        if self.error is not None:
            lines.insert(0, f"run failed: {self.error}")
        if self.write_error is not None:
            lines.insert(0, f"output failed: {self.write_error}")
        return "\n".join(lines) if lines else "verdict: no checks"

    def _trace(self) -> Trace:
        if self.trace is None:
            raise ValueError(f"this {self.mode} run recorded no plant trace")
        return self.trace

    @property
    def t(self) -> np.ndarray:
        """Time at the end of each tick, s, shape (n,)."""
        tr = self._trace()
        return np.arange(1, tr.ticks + 1) * tr.dt

    @property
    def x(self) -> np.ndarray:
        """The plant state after each tick, shape (n, 8), order
        ``rig.plant.physics.STATE_NAMES`` (rad, rad/s)."""
        return self._trace().x

    @property
    def theta(self) -> np.ndarray:
        """Hub angles theta1, theta2, rad, shape (n, 2)."""
        return self.x[:, [0, 4]]

    @property
    def theta_dot(self) -> np.ndarray:
        """Hub rates, rad/s, shape (n, 2)."""
        return self.x[:, [1, 5]]

    @property
    def phi(self) -> np.ndarray:
        """Link deflections phi1, phi2, rad, shape (n, 2)."""
        return self.x[:, [2, 6]]

    @property
    def phi_dot(self) -> np.ndarray:
        """Deflection rates, rad/s, shape (n, 2)."""
        return self.x[:, [3, 7]]

    @property
    def u(self) -> np.ndarray:
        """Torque held over each tick, N m, shape (n, 2)."""
        return self._trace().u

    @property
    def raw(self) -> np.ndarray | None:
        """q15 runs: the raw sensor values and raw torques of each tick, shape (n, 8)
        (``rig.analysis.trace.RAW_COLUMNS``); None for the f64 controller."""
        return self._trace().raw
