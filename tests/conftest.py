"""Shared test set-up: hypothesis profiles and the socketcan marker's skip rule.

Profiles: ``default`` (quick, for every run) and ``ci`` (many more examples,
selected with ``HYPOTHESIS_PROFILE=ci``, as ``.ci/run`` does).
"""

import os

from hypothesis import HealthCheck, settings

settings.register_profile("default", max_examples=200, deadline=None)
settings.register_profile(
    "ci", max_examples=10_000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
