"""The serial leader (docs/devices.md): its line parser, and a headless run that follows a
device process on a real pseudo-terminal through garbage, a silence and a replug."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import serial_device
from serial_device import EXPECTED, RATE_HZ

from sandbox.errors import SandboxError
from sandbox.leader.serial import LineError, SerialLeader, feedback_line, parse_line
from sandbox.run.runner import run_scene
from sandbox.scene import scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
OFFSET = np.array([0.1, -0.05, 0.0])
END = OFFSET + np.array(serial_device.B)
DURATION_S = 5.5


def test_checksum_worked_example() -> None:
    # docs/devices.md works this line out by hand: XOR of "LDR,7,0.1,0.2,0.3,1" is 0x5E.
    assert parse_line(b"$LDR,7,0.1,0.2,0.3,1*5E\r\n").seq == 7
    assert feedback_line(7, (0.5, -1.0, 0.0)) == b"$FBK,7,0.5000,-1.0000,0.0000*4F\r\n"


@pytest.mark.parametrize(
    "line,kind",
    [
        (b"$LDR,7,0.1,0.2,0.3,1*5F", "bad_checksum"),
        (b"$LDR,7,0.1,0.2*42", "bad_format"),  # valid checksum, 4 fields
        (b"$LDR,7,0.1,0.2", "bad_format"),  # truncated: no checksum
        (b"$LDR,7,0.1,0.2,0.3,1*1", "bad_format"),
        (b"$LDR,7,x,0.2,0.3,1*09", "bad_format"),
        (b"$LDR,7,0.1,0.2,0.3,2*5D", "bad_format"),  # grip not 0/1
        (b"$LDR,4294967296,0.1,0.2,0.3,1*67", "bad_format"),  # seq beyond 32 bits
        (b"$LDR,7,nan,0.2,0.3,1*10", "non_finite"),
        (b"$LDR,7,0.1,-inf,0.3,1*3E", "non_finite"),
    ],
)
def test_bad_lines_are_sorted_by_fault(line: bytes, kind: str) -> None:
    with pytest.raises(LineError) as info:
        parse_line(line)
    assert info.value.kind == kind


def test_a_port_that_cannot_be_opened_is_a_user_error(tmp_path) -> None:
    leader = SerialLeader(str(tmp_path / "ttyUSB9"), start=(0, 0, 0))
    with pytest.raises(SandboxError) as info:
        leader.start()
    assert str(info.value) == (
        f"serial port {tmp_path / 'ttyUSB9'}: cannot open it ([Errno 2] could not open port "
        f"{tmp_path / 'ttyUSB9'}: [Errno 2] No such file or directory: "
        f"'{tmp_path / 'ttyUSB9'}'); check that the device is plugged in and leader.port "
        "names it (ls /dev/serial/by-id/ on Linux)"
    )


@pytest.mark.parametrize(
    "option,message",
    [
        ({"scale": 0.0}, "scale must be > 0 (world m per device m), got 0.0"),
        ({"timeout_s": -0.1}, "timeout_s must be > 0 [s], got -0.1"),
        ({"offset": (0.1, 0.2)}, "offset must be 3 numbers [m], got [0.1, 0.2]"),
    ],
)
def test_a_bad_device_mapping_is_refused_before_the_port_is_opened(option, message) -> None:
    with pytest.raises(SandboxError) as info:
        SerialLeader("/dev/ttyACM7", start=(0, 0, 0), **option)
    assert str(info.value) == f"serial port /dev/ttyACM7: {message}"


def xor(payload: bytes) -> int:
    value = 0
    for byte in payload:
        value ^= byte
    return value


def stale_episodes(stale: np.ndarray) -> list[tuple[int, int]]:
    """[first, last] tick of every run of stale ticks."""
    edges = np.flatnonzero(np.diff(np.r_[0, stale.astype(int), 0]))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@pytest.fixture(scope="module")
def device_run(tmp_path_factory):
    """A paced headless run following tests/serial_device.py on a pty; (result, FBK bytes)."""
    folder = tmp_path_factory.mktemp("serial")
    link, fbk = folder / "ttyLEADER", folder / "fbk.bin"
    device = subprocess.Popen(
        [sys.executable, str(ROOT / "tests" / "serial_device.py"), str(link), str(fbk)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert device.stdout.readline() == "ready\n"
        scene = scene_from_dict(
            {
                "version": 1,
                "name": "serial",
                "robot": "point2d",
                "duration_s": DURATION_S,
                "safety": {"method": "cbf"},
                "leader": {
                    "kind": "serial",
                    "port": str(link),
                    "offset": OFFSET.tolist(),
                    "waypoints": [{"t": 0, "p": OFFSET.tolist()}],
                    "timeout_s": 0.1,
                },
                # the path passes 3 cm from its centre: the proxy slides around it
                "objects": [
                    {
                        "name": "bump",
                        "shape": "sphere",
                        "radius": 0.04,
                        "position": [0.233, 0.075, 0.0],
                        "boundary_radius": 0.05,
                    }
                ],
            },
            "inline",
        )
        result = run_scene(scene)
        assert device.wait(timeout=30) == 0
    finally:
        if device.poll() is None:
            device.kill()
    return result, fbk.read_bytes()


def test_the_follower_follows_the_device_to_the_path_end(device_run) -> None:
    result, _ = device_run
    p_f = result.trace.arrays()["p_follower"]
    assert np.linalg.norm(p_f[-1] - END) < 0.003
    assert result.metrics["min_clearance_m"]["bump"] > 0.0  # went around, not through


def test_the_loop_is_paced_and_never_waits_for_the_device(device_run) -> None:
    """Paced to the wall clock (never faster), every tick run, and the loop ticks on while
    the device says nothing: judged on what the ticks saw, not on their wall-clock length,
    which a loaded machine stretches at random.

    A loop that waited for the device's next line would see no silence (its sample would be
    fresh when the wait ended) and would never end after the unplug; one that waited a
    while in every tick (a read with a timeout) would have fault ticks that long. So: the
    silence is a run of stale ticks at least 0.1 s long, the last one runs from the unplug to
    the run's end, and the typical (median) tick of every fault lasts under a tenth of the
    device's timeout: typical ticks last tens of microseconds, and a busy machine
    preempts a few ticks, not most of them."""
    result = device_run[0]
    metrics = result.metrics
    assert metrics["steps"] == round(DURATION_S * RATE_HZ)
    assert metrics["wall_time_s"] >= 0.99 * DURATION_S
    a = result.trace.arrays()
    episodes = stale_episodes(a["stale"])
    silence, unplugged = episodes[1], episodes[-1]
    assert silence[1] - silence[0] + 1 >= 0.1 * RATE_HZ
    assert unplugged[1] == metrics["steps"] - 1
    for first, last in episodes:
        assert np.median(a["tick_us"][first : last + 1]) < 0.1 * 0.1 * 1e6  # timeout_s = 0.1


def test_every_fault_is_counted(device_run) -> None:
    leader = device_run[0].metrics["leader"]
    assert {name: leader[name] for name in EXPECTED} == EXPECTED
    assert (leader["disconnects"], leader["reconnects"]) == (2, 1)  # replug, then unplug
    assert leader["rejected_references"] == 0  # the leader never passed a bad value on
    good_lines = round(
        sum(d for phase, d in serial_device.SCHEDULE if phase in ("hold", "move")) * RATE_HZ
    ) - len(serial_device.FAULTS)
    assert leader["samples"] == good_lines
    # before the first line, the silence, the replug, after the unplug
    assert leader["stale_episodes"] == 4


def test_the_proxy_holds_still_while_stale(device_run) -> None:
    result, _ = device_run
    a = result.trace.arrays()
    episodes = stale_episodes(a["stale"])
    silence = episodes[1]
    assert 0.3 * RATE_HZ < silence[1] - silence[0] + 1 < 0.55 * RATE_HZ  # 0.5 s - timeout
    for first, last in episodes:
        held = a["p_reference"][first : last + 1]
        assert np.all(held == held[0])  # the reference is held exactly
    first, last = silence
    assert np.linalg.norm(a["p_reference"][first] - a["p_reference"][first - 1]) < 0.002
    assert np.linalg.norm(a["v_proxy"][last]) < 0.005  # came to rest
    still = a["p_proxy"][last - 50 : last + 1]  # its last 0.1 s
    assert np.max(np.linalg.norm(still - still[-1], axis=1)) < 0.0005


def test_feedback_lines_come_back_checksummed_once_per_tick(device_run) -> None:
    result, fbk = device_run
    lines = [line for line in fbk.split(b"\r\n") if line]
    forces, seqs = [], []
    for line in lines:
        payload, _, cs = line[1:].partition(b"*")
        assert line.startswith(b"$FBK,") and int(cs, 16) == xor(payload)
        fields = payload.split(b",")
        seqs.append(int(fields[1]))
        forces.append([float(f) for f in fields[2:5]])
    assert len(lines) <= result.metrics["steps"]
    assert len(lines) > 0.9 * result.metrics["leader"]["feedback_sent"]
    assert np.all(np.diff(seqs) >= 0) and seqs[-1] > 1800  # the latest $LDR seq, echoed
    norms = np.linalg.norm(forces, axis=1)
    assert norms.max() > 0.5  # pushed back around the bump
    assert norms.max() <= 5.0 + 1e-4  # the default feedback_limit
