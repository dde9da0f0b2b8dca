"""The rig from Python: load a scenario, change it, run it, read the result.

>>> from rig.api import Scenario, run
>>> sc = Scenario("paper").replace({"run.duration": 2.0})
>>> result = run(sc, mode="offline")
>>> result.passed, result.theta.shape
(False, (2000, 2))

``run`` runs offline (``rig.simulate``'s closed loop), lock-step on any python-can bus
(deterministic: the offline trace byte for byte) or in real time, against the Python
firmware model (`PythonFirmware`), a firmware process it starts (`FirmwareCommand`,
`sil_node`) or a board on a named bus (`Board`). ``python -m rig.run`` and
``python -m rig.simulate`` are command lines over the same calls; the pytest plugin
(`rig.api.pytest_plugin`, fixture ``tlfm_rig``) turns a failed expectation into a
failed test.

Errors: `SetupError` is what the command lines report as bad input (exit 2), nothing
written; `RunFailedError` a run that could not complete (exit 3). A failed expectation
is not an error: ``result.passed`` is False and ``result.failures`` names each one.
"""

from rig.api.firmware import Board, FirmwareCommand, FirmwareEnd, PythonFirmware, sil_node
from rig.api.result import RunResult
from rig.api.runner import MODES, RunFailedError, run
from rig.api.scenario import Scenario, SetupError, shipped_scenarios

__all__ = [
    "MODES",
    "Board",
    "FirmwareCommand",
    "FirmwareEnd",
    "PythonFirmware",
    "RunFailedError",
    "RunResult",
    "Scenario",
    "SetupError",
    "run",
    "shipped_scenarios",
    "sil_node",
]
