"""Shared test set-up: hypothesis profiles and the socketcan marker's skip rule.

Profiles: ``default`` (quick, for every run) and ``ci`` (many more examples,
selected with ``HYPOTHESIS_PROFILE=ci``, as ``.ci/run`` does).
"""

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("default", max_examples=200, deadline=None)
settings.register_profile(
    "ci", max_examples=10_000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


def _have_vcan0() -> bool:
    return Path("/sys/class/net/vcan0").exists()


def pytest_configure(config: pytest.Config) -> None:
    # In CI's guest the SocketCAN suite must run, not skip: a missing vcan0 is an error there.
    if os.environ.get("TLFM_REQUIRE_SOCKETCAN") == "1" and not _have_vcan0():
        raise pytest.UsageError("TLFM_REQUIRE_SOCKETCAN=1 but there is no vcan0 on this kernel")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if _have_vcan0():
        return
    skip = pytest.mark.skip(
        reason="no vcan0 here: run in the guest, tools/vcan-vm -- pytest -m socketcan"
    )
    for item in items:
        if "socketcan" in item.keywords:
            item.add_marker(skip)
