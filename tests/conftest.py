"""Hypothesis profiles for the test suite.

The profile is chosen by the `HYPOTHESIS_PROFILE` environment variable:

- unset (local runs): hypothesis' `default` profile, random examples and a local example
  database, for exploring on a developer's machine.
- `ci`: derandomized, so that every run on a fresh clone draws the same examples and a
  failure reproduces; no deadline and no too-slow health check, because CI shares a few noisy
  cores with other jobs and wall-clock limits there measure the machine, not the code; no
  example database (nothing to replay on a fresh clone); the reproduction blob of a failing
  example is printed, so that `@reproduce_failure` replays it locally.

    HYPOTHESIS_PROFILE=ci python -m pytest tests

Per-test `@settings(...)` (e.g. `max_examples`) still apply on top of the chosen profile.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    derandomize=True,
    deadline=None,
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
if "HYPOTHESIS_PROFILE" in os.environ:
    settings.load_profile(os.environ["HYPOTHESIS_PROFILE"])
