"""The Haption leader's ctypes binding against a stand-in VirtuoseAPI library built here.

The stand-in (tests/virtuose_stub.c) exports the same functions with the prototypes of
VirtuoseAPI.h and logs the arguments the C side received, so a wrong ctypes signature (a
double for a float, a truncated context pointer) shows up in the log.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sandbox.leader.haption import HaptionLeader, VirtuoseLibraryError, library_path
from sandbox.run.runner import run_scene
from sandbox.scene import scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
MISSING = (
    "leader.kind 'haption' needs Haption's VirtuoseAPI library and none is given. It comes "
    "with the Haption SDK (libvirtuose.so on Linux, virtuoseDLL.dll on Windows): install the "
    "SDK, then give the library's path as leader.library in the scene or in the "
    "SANDBOX_VIRTUOSE_LIB environment variable"
)
CONFIGURE = [
    "virtOpen(10.0.0.7#5000)",
    "virtSetIndexingMode(VC, 0)",
    "virtSetForceFactor(VC, 1)",
    "virtSetSpeedFactor(VC, 1)",
    "virtSetTimeStep(VC, 0.002)",
    "virtSetBaseFrame(VC, [0 0 0 0 0 0 1])",
    "virtSetObservationFrame(VC, [0 0 0 0 0 0 1])",
    "virtSetCommandType(VC, 3)",
    "virtSetPowerOn(VC, 1)",
]


@pytest.fixture(scope="module")
def stub(tmp_path_factory) -> tuple[str, ctypes.CDLL]:
    """(path, handle) of the stand-in library, compiled with the machine's gcc."""
    if shutil.which("gcc") is None:
        pytest.fail("gcc is needed to build the VirtuoseAPI stand-in")
    path = tmp_path_factory.mktemp("virtuose") / "libvirtuose.so"
    subprocess.run(
        [
            "gcc",
            "-shared",
            "-fPIC",
            "-O2",
            "-Wall",
            "-Werror",
            "-o",
            str(path),
            str(ROOT / "tests" / "virtuose_stub.c"),
        ],
        check=True,
    )
    lib = ctypes.CDLL(str(path))  # the same handle the binding gets: shared state
    lib.stub_log.restype = ctypes.c_char_p
    lib.stub_set_pose.argtypes = (ctypes.c_float,) * 3
    return str(path), lib


def log_lines(lib: ctypes.CDLL) -> list[str]:
    return lib.stub_log().decode().splitlines()


def wait_for(condition, timeout: float = 2.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_the_error_without_the_library_says_what_to_install_and_where_to_point(monkeypatch):
    monkeypatch.delenv("SANDBOX_VIRTUOSE_LIB", raising=False)
    with pytest.raises(VirtuoseLibraryError) as info:
        library_path(None)
    assert str(info.value) == MISSING
    monkeypatch.setenv("SANDBOX_VIRTUOSE_LIB", "/opt/haption/libvirtuose.so")
    assert library_path(None) == "/opt/haption/libvirtuose.so"
    assert library_path("/elsewhere/libvirtuose.so") == "/elsewhere/libvirtuose.so"


def test_the_cli_exits_2_with_that_message(tmp_path):
    scene = tmp_path / "haption.yaml"
    scene.write_text("version: 1\nname: h\nrobot: point2d\nleader: {kind: haption}\n")
    env = {k: v for k, v in os.environ.items() if k != "SANDBOX_VIRTUOSE_LIB"}
    result = subprocess.run(
        [sys.executable, "-m", "sandbox", "run", str(scene)],
        cwd=ROOT,
        env={**env, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr == f"error: {MISSING}\n"


def test_a_library_that_is_not_the_virtuose_api_is_named(tmp_path):
    libm = ctypes.util.find_library("m")
    with pytest.raises(VirtuoseLibraryError) as info:
        HaptionLeader(library=libm, address="x", start=(0, 0, 0), time_step=0.002)
    assert str(info.value) == (
        f"{libm} is not Haption's VirtuoseAPI library: it has no function virtOpen. It comes "
        + MISSING.partition(". It comes ")[2]
    )
    junk = tmp_path / "libvirtuose.so"
    junk.write_text("not a library")
    with pytest.raises(VirtuoseLibraryError) as info:
        HaptionLeader(library=str(junk), address="x", start=(0, 0, 0), time_step=0.002)
    assert str(info.value).startswith(f"cannot load Haption's VirtuoseAPI library {junk} (")


def test_binding_reads_the_pose_and_button_and_writes_the_force(stub):
    path, lib = stub
    lib.stub_clear_log()
    lib.stub_fail(0, 0)
    lib.stub_set_pose(0.01, -0.02, 0.03)
    lib.stub_set_button(1, 1)
    leader = HaptionLeader(
        library=path,
        address="10.0.0.7#5000",
        start=(0.4, 0.0, 0.2),
        time_step=0.002,
        scale=2.0,
        offset=(0.4, 0.0, 0.2),
    )
    assert leader.sample(0.0).stale  # nothing read yet: the start is held
    leader.start()
    try:
        wait_for(lambda: not leader.sample(0.0).stale)
        assert log_lines(lib) == CONFIGURE
        sample = leader.sample(1.0)
        np.testing.assert_allclose(sample.position, [0.42, -0.04, 0.26], atol=1e-6)  # float32
        assert sample.gripper_closed and sample.t is not None and sample.t <= 1.0
        leader.send_force(np.array([1.0, -2.5, 3.25]))
        wait_for(
            lambda: "virtSetForce(VC, [1.000 -2.500 3.250 0.000 0.000 0.000])" in log_lines(lib)
        )
        calls = lib.stub_position_calls()
        time.sleep(0.2)
        assert 40 <= lib.stub_position_calls() - calls <= 110  # every time step, 2 ms
        assert lib.stub_button_calls() >= lib.stub_position_calls() - 1

        lib.stub_fail(1, 1)  # the controller goes away: reads and reopening fail
        wait_for(lambda: leader.faults()["disconnects"] == 1)
        wait_for(lambda: leader.sample(2.0).stale)
        np.testing.assert_allclose(leader.sample(2.0).position, [0.42, -0.04, 0.26], atol=1e-6)
        lib.stub_set_pose(0.0, 0.0, 0.0)
        lib.stub_fail(0, 0)  # it comes back
        wait_for(lambda: leader.faults()["reconnects"] == 1)
        wait_for(lambda: not leader.sample(3.0).stale)
        np.testing.assert_allclose(leader.sample(3.0).position, [0.4, 0.0, 0.2], atol=1e-6)
    finally:
        leader.close()
    assert log_lines(lib)[-3:] == [
        "virtSetForce(VC, [0.000 0.000 0.000 0.000 0.000 0.000])",
        "virtSetPowerOn(VC, 0)",
        "virtClose(VC)",
    ]
    assert log_lines(lib).count("virtOpen(10.0.0.7#5000)") >= 3  # first, failed, reopened
    assert "BAD_CONTEXT" not in lib.stub_log().decode()


def test_headless_run_follows_the_device_and_pushes_back_at_a_boundary(stub):
    """The device holds its handle 0.3 m ahead, through a boundary: the proxy stops at it and
    the feedback force pushes the operator's hand back."""
    path, lib = stub
    lib.stub_clear_log()
    lib.stub_fail(0, 0)
    lib.stub_set_button(1, 0)
    lib.stub_set_pose(0.3, 0.0, 0.0)
    scene = scene_from_dict(
        {
            "version": 1,
            "name": "haption",
            "robot": "point2d",
            "duration_s": 1.5,
            "safety": {"method": "cbf"},
            "leader": {
                "kind": "haption",
                "library": path,
                "address": "10.0.0.7#5000",
                "waypoints": [{"t": 0, "p": [0.0, 0.0, 0.0]}],
                "feedback_scale": 0.5,
                "feedback_limit": 4.0,
            },
            "objects": [
                {
                    "name": "wall",
                    "shape": "sphere",
                    "radius": 0.05,
                    "position": [0.15, 0.0, 0.0],
                    "boundary_radius": 0.05,
                }
            ],
        },
        "inline",
    )
    result = run_scene(scene)
    forces = [line for line in log_lines(lib) if line.startswith("virtSetForce(")]
    fx = [float(line.split("[")[1].split()[0]) for line in forces[:-1]]  # the last is the 0
    assert len(forces) > 300 and min(fx) == pytest.approx(-4.0, abs=1e-3)  # saturated
    assert fx[-1] < -1.0  # still pushing back while the handle is held through the boundary
    p_f = result.trace.arrays()["p_follower"]
    assert 0.09 < p_f[-1, 0] < 0.1  # stopped at the boundary, 0.1 m from the start
    leader = result.metrics["leader"]
    assert leader["kind"] == "haption" and leader["samples"] > 500
    assert leader["disconnects"] == 0
    # never waited for the device: no tick near the device's timeout (typical: tens of us)
    assert result.trace.arrays()["tick_us"].max() < 0.5 * scene.leader.timeout_s * 1e6
