"""Shared test set-up: hypothesis profiles, the C-kernel skip, the Panda, the Chromium skip.

The hypothesis profile is chosen by the `HYPOTHESIS_PROFILE` environment variable:

- unset (local runs): hypothesis' `default` profile, random examples and a local example
  database, for exploring on a developer's machine.
- `ci`: derandomized, so that every run on a fresh clone draws the same examples and a
  failure reproduces; no deadline and no too-slow health check, because CI shares a few noisy
  cores with other jobs and wall-clock limits there measure the machine, not the code; no
  example database (nothing to replay on a fresh clone); the reproduction blob of a failing
  example is printed, so that `@reproduce_failure` replays it locally.

    HYPOTHESIS_PROFILE=ci python -m pytest tests

Per-test `@settings(...)` (e.g. `max_examples`) still apply on top of the chosen profile.

Shared by several test files:

- `@pytest.mark.needs_kernel("safety")` / `("follower")`: skips a test (or a `pytest.param`)
  without that C extension (not built, or `SANDBOX_PURE_PYTHON` set);
- `panda`: a Panda alone in a PyBullet DIRECT client, module-scoped;
- `chromium`: skips a browser test on a machine without Chromium (fails it in CI).
"""

from __future__ import annotations

import importlib
import os

import pytest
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


# --- the C kernels -------------------------------------------------------------------------

#: What `needs_kernel` takes: the module whose `KERNEL_AVAILABLE` says the extension is there.
KERNEL_MODULES = {"safety": "sandbox.safety.kernel", "follower": "sandbox.follower.kernel"}


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "needs_kernel(name): skip unless the C extension sandbox.<name>._kernel is built and "
        "SANDBOX_PURE_PYTHON is unset; name: " + " or ".join(KERNEL_MODULES),
    )


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    """Skip a `needs_kernel` test before its fixtures are made (a C model among them)."""
    for mark in item.iter_markers("needs_kernel"):
        (name,) = mark.args
        if not importlib.import_module(KERNEL_MODULES[name]).KERNEL_AVAILABLE:
            pytest.skip(
                f"needs the C extension sandbox.{name}._kernel (compared with the Python "
                "one): not built, or SANDBOX_PURE_PYTHON is set"
            )


# --- the Panda -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def panda():
    """A Panda alone in a DIRECT client, fixed base at the origin, under the world's gravity:
    (client, body id, (lower, upper, speed) limits of its movable joints, numpy arrays).

    Gravity matters to the dynamics tests (PyBullet's inverse dynamics includes it); the
    kinematics tests reset joint states and read link states, which gravity does not enter.
    """
    import numpy as np
    import pybullet_data

    from sandbox.sim.bullet import connect
    from sandbox.sim.world import GRAVITY

    client = connect()
    client.setGravity(0.0, 0.0, GRAVITY)
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    body = client.loadURDF("franka_panda/panda.urdf", [0.0, 0.0, 0.0], useFixedBase=True)
    movable = [j for j in range(client.getNumJoints(body)) if client.getJointInfo(body, j)[2] != 4]
    infos = [client.getJointInfo(body, j) for j in movable]
    lower, upper, speed = (np.array([info[i] for info in infos]) for i in (8, 9, 11))
    yield client, body, (lower, upper, speed)
    client.disconnect()


# --- the browser ---------------------------------------------------------------------------


@pytest.fixture(scope="session")
def chromium() -> str:
    """The Chromium the browser tests drive (`pytest.mark.usefixtures("chromium")`): skips
    without one, fails in CI (which must install it). Session-scoped, so that a test skips
    before its module's servers start."""
    from sandbox.ui.chromium import chromium_path

    path = chromium_path()
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install Debian's chromium for the browser test")
        pytest.skip("no chromium on this machine (apt-get install chromium)")
    return path
