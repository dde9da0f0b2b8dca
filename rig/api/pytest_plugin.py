"""The pytest plugin: a ``tlfm_rig`` fixture that runs a scenario and fails the test
with the verdict's summary when an expectation does not hold.

Registered through the ``pytest11`` entry point of the package, so a project that
installs ``tlfm-hil`` has the fixture without a conftest::

    def test_paper_holds(tlfm_rig):
        result = tlfm_rig.run("paper", mode="lockstep")
        assert result.metrics["theta1_final"] < 0.02

Which firmware: the Python model by default; ``tlfm_rig.sil()`` the C SIL node on
SocketCAN (mark such tests ``socketcan``); ``tlfm_rig.command(...)`` a firmware
process the test names; ``tlfm_rig.board(interface, channel)`` a firmware already on
a bus. ``pytest --tlfm-board INTERFACE:CHANNEL`` makes a board the default target, so
the same tests run against the hardware.
"""

__all__ = ["TlfmRig", "pytest_addoption", "tlfm_rig"]

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from rig.api.firmware import Board, FirmwareCommand, PythonFirmware, Target, sil_node
from rig.api.result import RunResult
from rig.api.runner import RunFailedError, run
from rig.api.scenario import Scenario, SetupError

BOARD_OPTION = "--tlfm-board"


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("tlfm_rig", "tlfm-hil rig (fixture tlfm_rig)")
    group.addoption(
        BOARD_OPTION,
        metavar="INTERFACE:CHANNEL",
        help="run tlfm_rig's scenarios against a firmware on this python-can bus "
        "(e.g. socketcan:can0) instead of the Python model",
    )


def _board(text: str | None) -> Target | None:
    if not text:
        return None
    interface, sep, channel = text.partition(":")
    if not sep or not interface or not channel:
        raise pytest.UsageError(
            f"{BOARD_OPTION} {text!r}: give INTERFACE:CHANNEL, e.g. socketcan:can0"
        )
    return Board(interface, channel)


class TlfmRig:
    """What the ``tlfm_rig`` fixture gives a test: `run`, and the firmware targets.

    Parameters
    ----------
    default_firmware : Target or None
        What `run` runs against when the test names nothing (``--tlfm-board``, else the
        Python firmware model).
    """

    def __init__(self, default_firmware: Target | None = None) -> None:
        self.default_firmware = default_firmware or PythonFirmware()
        self.results: list[RunResult] = []

    def run(
        self,
        scenario: Scenario | str | Path | None = "paper",
        changes: Mapping[str, Any] | None = None,
        *,
        mode: str | None = None,
        firmware: Target | None = None,
        expect: tuple[str, ...] | list[str] = (),
        check: bool = True,
    ) -> RunResult:
        """Run ``scenario`` with ``changes`` (settings by name, ``{"run.duration": 1.0}``)
        and ``expect`` laid over it
        (`rig.api.Scenario.replace`) and return the result.

        A failed expectation fails the test with the verdict's summary (``check=False``:
        return the result instead); a scenario that cannot run, or a run that could not
        complete, fails it with the one-line reason.
        """
        try:
            sc = scenario if isinstance(scenario, Scenario) else Scenario(scenario)
            sc = sc.replace(changes)
            if expect:
                sc = sc.expect(*expect)
            result = run(sc, mode=mode, firmware=firmware or self.default_firmware)
        except SetupError as e:
            pytest.fail(f"tlfm_rig: the scenario cannot run: {e}", pytrace=False)
        except RunFailedError as e:
            pytest.fail(f"tlfm_rig: the run failed: {e}", pytrace=False)
        self.results.append(result)
        if check and not result.passed:
            pytest.fail(f"tlfm_rig: {sc.source or 'scenario'}\n{result.summary()}", pytrace=False)
        return result

    @staticmethod
    def python() -> PythonFirmware:
        """The Python firmware model (in this process on the virtual bus)."""
        return PythonFirmware()

    @staticmethod
    def sil(channel: str = "vcan0") -> FirmwareCommand:
        """The C SIL node on SocketCAN ``channel``, built on first use; skips the test
        where it cannot be built or ``channel`` does not exist."""
        if not Path(f"/sys/class/net/{channel}").exists():
            pytest.skip(f"no SocketCAN {channel} here (the SIL node speaks SocketCAN)")
        try:
            return sil_node(channel)
        except SetupError as e:
            pytest.skip(f"the SIL node cannot be built here: {e}")

    @staticmethod
    def command(
        *argv: str,
        interface: str | None = None,
        channel: str | None = None,
        ready_line: str | None = "ready",
    ) -> FirmwareCommand:
        """A firmware process the run starts and stops (`rig.api.FirmwareCommand`)."""
        return FirmwareCommand(tuple(argv), interface, channel, ready_line)

    @staticmethod
    def board(interface: str, channel: str, bitrate: int | None = None) -> Board:
        """A firmware already on the bus ``interface`` ``channel``; the rig is the plant."""
        return Board(interface, channel, bitrate)


@pytest.fixture
def tlfm_rig(request: pytest.FixtureRequest) -> TlfmRig:
    """Runs scenarios against the firmware: ``tlfm_rig.run("paper", mode="lockstep")``.

    A failed expectation fails the test with the verdict's summary (`TlfmRig.run`).
    """
    return TlfmRig(_board(request.config.getoption(BOARD_OPTION)))
