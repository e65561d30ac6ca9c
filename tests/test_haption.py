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
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sandbox.leader.haption import HaptionLeader, VirtuoseAPI, VirtuoseLibraryError, library_path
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
TIME_STEP = 0.002  # the leaders' exchange period here [s]
IO_THREAD = "Haption Virtuose at "  # how the leader's I/O thread is named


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


def wait_for(condition, timeout: float = 60.0) -> None:
    """Poll `condition` until it holds; the timeout only stops a hang (a loaded machine may
    take seconds for what takes milliseconds on a quiet one)."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


@pytest.fixture
def io_waits(monkeypatch) -> list[float]:
    """Every wait [s] a Haption I/O thread asks `time.sleep` for during the test: its read
    schedule as the code sets it, which a loaded machine cannot change (it only wakes the
    thread later than asked)."""
    waits: list[float] = []
    sleep = time.sleep

    def recorded(seconds: float) -> None:
        if threading.current_thread().name.startswith(IO_THREAD):
            waits.append(seconds)
        sleep(seconds)

    monkeypatch.setattr(time, "sleep", recorded)
    return waits


class HeldRead:
    """Holds the device's `at`-th position read on the I/O thread until the control loop has
    sampled the leader `ticks` times meanwhile: a loop that waited for a device read would
    never get there (the hold then gives up after 60 s, and the count says so).

    `events` lists what the I/O thread did in order: "read" (a position read begun),
    "released" (the held read returning), "write" (a feedback force sent).
    """

    def __init__(self, monkeypatch: pytest.MonkeyPatch, *, at: int, ticks: int) -> None:
        self.at, self.ticks = at, ticks
        self.reads = 0
        self.events: list[str] = []
        self.during: list = []  # the loop's samples while the read was held
        self.after: list = []  # and after it
        self._state = "before"
        self._release = threading.Event()
        position, sample, set_force = (
            VirtuoseAPI.position,
            HaptionLeader.sample,
            VirtuoseAPI.set_force,
        )

        def held_position(api, context):
            self.reads += 1
            self.events.append("read")
            if self.reads == self.at:
                self._state = "held"
                self._release.wait(60.0)
                self._state = "after"
                self.events.append("released")
            return position(api, context)

        def counted_sample(leader, t):
            result = sample(leader, t)
            if self._state == "held":
                self.during.append(result)
                if len(self.during) >= self.ticks:
                    self._release.set()
            elif self._state == "after":
                self.after.append(result)
            return result

        def logged_set_force(api, context, force):
            if threading.current_thread().name.startswith(IO_THREAD):
                self.events.append("write")
            return set_force(api, context, force)

        monkeypatch.setattr(VirtuoseAPI, "position", held_position)
        monkeypatch.setattr(HaptionLeader, "sample", counted_sample)
        monkeypatch.setattr(VirtuoseAPI, "set_force", logged_set_force)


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


def test_binding_reads_the_pose_and_button_and_writes_the_force(stub, io_waits):
    path, lib = stub
    lib.stub_clear_log()
    lib.stub_fail(0, 0)
    lib.stub_set_pose(0.01, -0.02, 0.03)
    lib.stub_set_button(1, 1)
    leader = HaptionLeader(
        library=path,
        address="10.0.0.7#5000",
        start=(0.4, 0.0, 0.2),
        time_step=TIME_STEP,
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
        # a read every time step, judged on the schedule, not on how many reads a loaded
        # machine let happen in a given time: never a wait longer than one step between two
        # reads, and never more reads than steps (no spinning, no bursts)
        calls, start = lib.stub_position_calls(), time.monotonic()
        wait_for(lambda: lib.stub_position_calls() - calls >= 50)
        reads, elapsed = lib.stub_position_calls() - calls, time.monotonic() - start
        assert io_waits and max(io_waits) <= TIME_STEP
        assert reads <= elapsed / TIME_STEP + 10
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


def test_headless_run_follows_the_device_and_pushes_back_at_a_boundary(stub, io_waits, monkeypatch):
    """The device holds its handle 0.3 m ahead, through a boundary: the proxy stops at it and
    the feedback force pushes the operator's hand back. One device read is held for 150 loop
    ticks (0.3 s): the loop never waits for the device."""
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
    held = HeldRead(monkeypatch, at=100, ticks=150)
    start = time.monotonic()
    result = run_scene(scene)
    elapsed = time.monotonic() - start
    forces = [line for line in log_lines(lib) if line.startswith("virtSetForce(")]
    fx = [float(line.split("[")[1].split()[0]) for line in forces[:-1]]  # the last is the 0
    assert min(fx) == pytest.approx(-4.0, abs=1e-3)  # saturated
    assert fx[-1] < -1.0  # still pushing back while the handle is held through the boundary
    p_f = result.trace.arrays()["p_follower"]
    assert 0.09 < p_f[-1, 0] < 0.1  # stopped at the boundary, 0.1 m from the start
    leader = result.metrics["leader"]
    assert leader["kind"] == "haption" and leader["disconnects"] == 0
    # never waited for the device: 150 ticks ran while one read was held, the last of them
    # (paced: at least 0.19 s after the hold began, past the 0.1 s timeout) holding the
    # reference as stale, and the reads went on after it: the loop sampled fresh ones again
    assert len(held.during) >= 150 and held.during[-1].stale
    assert any(not sample.stale for sample in held.after)
    # the forces the loop sent meanwhile went out as one, right after the held read
    released = held.events.index("released")
    assert held.events[released + 1 : released + 3] == ["write", "read"]
    # read every time step, on the schedule (as in the binding's test above)
    assert io_waits and max(io_waits) <= TIME_STEP
    assert held.at < leader["samples"] <= elapsed / TIME_STEP + 10
