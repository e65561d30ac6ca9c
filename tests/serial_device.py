"""A leader device on a pseudo-terminal, run as its own process by tests/test_serial_leader.py.

    python tests/serial_device.py LINK FBK_OUT

It opens a pty pair, points the symlink LINK at the slave (as udev points
/dev/serial/by-id/... at a USB device), waits for the host's first `$FBK` line, then streams
`$LDR` lines at 500 Hz along the path below, with faults injected on the way (bad checksums,
truncated lines, NaN and inf fields, binary garbage), a silence, and a replug: it closes the
pty, opens a new one behind the same LINK and goes on once the host talks again. Every
`$FBK` line it reads is written to FBK_OUT. The protocol is written out here by hand, apart
from the product's code.
"""

from __future__ import annotations

import os
import select
import sys
import time
import tty
from typing import BinaryIO

RATE_HZ = 500.0
A, B = (0.0, 0.0, 0.0), (0.3, 0.2, 0.0)  # device path ends [m]
MOVE_S = 2.0  # A to B at constant speed, in two parts around the silence
# (phase, duration [s]); "move" advances the path clock, "hold" keeps it
SCHEDULE = (
    ("hold", 0.3),
    ("move", 1.0),
    ("silence", 0.5),
    ("move", 1.0),
    ("hold", 0.5),
    ("replug", 0.0),
    ("hold", 1.0),
    ("close", 0.0),
)
# Faults by the stream time [s] (time spent streaming) at which they replace a line.
FAULTS = {
    0.5: "checksum",
    0.6: "truncated",
    0.7: "nan",
    0.8: "garbage",
    0.9: "checksum",
    1.0: "truncated",
    1.1: "inf",
    1.6: "checksum",
    1.7: "joined",
    1.9: "nan",
}
EXPECTED = {"bad_checksum": 3, "bad_format": 4, "non_finite": 3, "seq_gaps": 10}


def xor(payload: bytes) -> int:
    value = 0
    for byte in payload:
        value ^= byte
    return value


def line(payload: str, *, checksum_delta: int = 0) -> bytes:
    data = payload.encode()
    return b"$%s*%02X\r\n" % (data, xor(data) ^ checksum_delta)


def path_point(s: float) -> tuple[float, float, float]:
    """The device point after `s` seconds of motion [m]."""
    f = min(max(s / MOVE_S, 0.0), 1.0)
    return tuple(a + f * (b - a) for a, b in zip(A, B, strict=True))  # type: ignore[return-value]


class Device:
    def __init__(self, link: str, fbk: BinaryIO) -> None:
        self.link, self.fbk = link, fbk
        self.master = self.slave = -1
        self.received = b""
        self.seq = 0
        self.next_line = time.perf_counter()

    def plug(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line editing, before the host opens it
        temporary = self.link + ".new"
        os.symlink(os.ttyname(self.slave), temporary)
        os.replace(temporary, self.link)

    def unplug(self) -> None:
        """Give the host 0.1 s to read what was sent (a real unplug may cut it), then close."""
        time.sleep(0.1)
        self.read_feedback()
        os.close(self.master)
        os.close(self.slave)

    def read_feedback(self) -> None:
        while select.select([self.master], [], [], 0)[0]:
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            if not data:
                return
            self.fbk.write(data)
            self.received += data

    def wait_for_host(self) -> None:
        self.received = b""
        deadline = time.monotonic() + 60
        while b"$FBK" not in self.received and time.monotonic() < deadline:
            select.select([self.master], [], [], 0.05)
            self.read_feedback()
        self.next_line = time.perf_counter()

    def tick(self) -> None:
        """Wait for the next 2 ms slot, reading feedback meanwhile."""
        self.next_line += 1.0 / RATE_HZ
        while True:
            self.read_feedback()
            delay = self.next_line - time.perf_counter()
            if delay <= 0:
                return
            time.sleep(min(delay, 0.0005))

    def send(self, data: bytes) -> None:
        os.write(self.master, data)

    def stream(self, point: tuple[float, float, float], fault: str | None) -> None:
        x, y, z = point
        payload = f"LDR,{self.seq},{x:.6f},{y:.6f},{z:.6f},0"
        if fault == "checksum":
            data = line(payload, checksum_delta=0x21)
        elif fault == "truncated":
            data = line(payload)[:14] + b"\r\n"
        elif fault == "joined":  # no newline: the next good line follows straight on
            data = line(payload)[:17]
        elif fault in ("nan", "inf"):
            data = line(f"LDR,{self.seq},{fault},{y:.6f},{z:.6f},0")
        elif fault == "garbage":
            data = b"\x00\xff\x13\x80garbage\x7f\r\n"
        else:
            data = line(payload)
        self.send(data)
        self.seq += 1


def main(link: str, fbk_out: str) -> None:
    with open(fbk_out, "wb") as fbk:
        stream(Device(link, fbk))
    print("done", flush=True)


def stream(device: Device) -> None:
    """Play SCHEDULE on the device."""
    device.plug()
    print("ready", flush=True)
    device.wait_for_host()
    moved = streamed = 0.0
    pending = sorted(FAULTS.items())
    for phase, duration in SCHEDULE:
        if phase == "replug":
            device.unplug()
            device.plug()
            device.wait_for_host()
            continue
        if phase == "close":
            break
        for _ in range(round(duration * RATE_HZ)):
            device.tick()
            if phase == "silence":
                continue
            fault = None
            if pending and streamed >= pending[0][0] - 1e-9:
                fault = pending.pop(0)[1]
            if phase == "move":
                moved += 1.0 / RATE_HZ
            device.stream(path_point(moved), fault)
            streamed += 1.0 / RATE_HZ
    device.unplug()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
