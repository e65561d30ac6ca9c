"""Serial leader: custom devices speaking the `$LDR`/`$FBK` line protocol (pyserial).

Device to host, one ASCII line per sample, up to 1 kHz::

    $LDR,<seq>,<x>,<y>,<z>,<grip>[,<yaw>]*<CS>\\r\\n

Host to device, at most once per control tick::

    $FBK,<seq>,<fx>,<fy>,<fz>*<CS>\\r\\n

`CS` is two hex digits, the XOR of every byte between `$` and `*` (NMEA 0183). The host's
`seq` in `$FBK` echoes the `seq` of the latest `$LDR` line it had when it computed the force,
so a device can measure the round trip. A line with a bad checksum, a wrong field count or a
field that is not a number (a truncated line, garbage) or not finite is dropped and counted;
so is a gap in `seq`. A line that has a second `$` in it is read from its last `$` (the part
before is counted as a bad line): a truncated line followed by a good one loses only itself.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import serial

from sandbox.leader.device import DeviceLeader

READ_TIMEOUT_S = 0.005  # longest wait of one read on the I/O thread [s]
WRITE_TIMEOUT_S = 0.01  # a device that does not drain its input drops feedback, never stalls
MAX_LINE = 256  # bytes; a longer run without a newline is garbage
SEQ_MODULUS = 1 << 32


def checksum(payload: bytes) -> int:
    """XOR of every byte of `payload` (the bytes between `$` and `*`)."""
    value = 0
    for byte in payload:
        value ^= byte
    return value


def sentence(payload: str) -> bytes:
    """`$<payload>*<CS>\\r\\n` as bytes."""
    data = payload.encode("ascii")
    return b"$" + data + b"*" + f"{checksum(data):02X}".encode() + b"\r\n"


def feedback_line(seq: int, force: Sequence[float]) -> bytes:
    """The `$FBK` line of one feedback force [N], device frame, 0.1 mN resolution."""
    fx, fy, fz = force
    return sentence(f"FBK,{seq % SEQ_MODULUS},{fx:.4f},{fy:.4f},{fz:.4f}")


@dataclass(frozen=True)
class LeaderLine:
    """One valid `$LDR` line."""

    seq: int
    position: tuple[float, float, float]  # device frame [m]
    gripper_closed: bool
    yaw: float | None = None  # about the device's z [rad]; None: the line has none


class LineError(ValueError):
    """Why a line was dropped: `kind` is the fault counter it goes to."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def parse_line(line: bytes) -> LeaderLine:
    """Parse one line (without or with its `\\r\\n`).

    Raises:
        LineError: kind `bad_checksum`, `bad_format` (framing, field count, not a number,
            a `grip` other than 0 or 1, a `seq` outside 32 bits) or `non_finite`.
    """
    line = line.strip()
    star = line.rfind(b"*")
    if not line.startswith(b"$") or star < 0 or len(line) != star + 3:
        raise LineError("bad_format", "not $...*CS")
    payload = line[1:star]
    try:
        expected = int(line[star + 1 :], 16)
    except ValueError:
        raise LineError("bad_format", "checksum is not two hex digits") from None
    if checksum(payload) != expected:
        raise LineError("bad_checksum", f"got {expected:02X}, computed {checksum(payload):02X}")
    fields = payload.split(b",")
    if len(fields) not in (6, 7) or fields[0] != b"LDR":
        raise LineError("bad_format", f"{len(fields)} fields, not LDR + 5 or 6")
    try:
        seq = int(fields[1])
        x, y, z = (float(f) for f in fields[2:5])
        grip = int(fields[5])
        yaw = float(fields[6]) if len(fields) == 7 else None
    except ValueError:
        raise LineError("bad_format", "a field is not a number") from None
    if not 0 <= seq < SEQ_MODULUS or grip not in (0, 1):
        raise LineError("bad_format", "seq outside 32 bits or grip not 0/1")
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise LineError("non_finite", "a coordinate is not finite")
    if yaw is not None and not math.isfinite(yaw):
        raise LineError("non_finite", "the yaw is not finite")
    return LeaderLine(seq=seq, position=(x, y, z), gripper_closed=grip == 1, yaw=yaw)


class SerialLeader(DeviceLeader):
    """A leader device on a serial port or USB CDC device (`leader.kind: serial`).

    Args:
        port: Device path (`/dev/ttyACM0`, `COM3`) or a pyserial URL (`socket://host:port`).
            A stable alias (`/dev/serial/by-id/...`) lets a replugged device come back.
        baud: Bit rate [bit/s] (ignored by USB CDC devices).
        start: (3,) world reference held until the first valid line [m].
        scale, offset, timeout_s: The device-to-world map and staleness (`docs/devices.md`).
        yaw_offset: The scene's gripper yaw the line's optional yaw is added to [rad].

    Call `start()` to open the port; `close()` to release it.
    """

    FAULTS = (
        "samples",
        "bad_checksum",
        "bad_format",
        "non_finite",
        "seq_gaps",
        "feedback_sent",
        "feedback_dropped",
        "disconnects",
        "reconnects",
    )

    def __init__(
        self,
        port: str,
        *,
        baud: int = 115200,
        start: Sequence[float],
        scale: float = 1.0,
        offset: Sequence[float] = (0.0, 0.0, 0.0),
        timeout_s: float = 0.1,
        yaw_offset: float = 0.0,
    ) -> None:
        super().__init__(
            start=start,
            scale=scale,
            offset=offset,
            timeout_s=timeout_s,
            yaw_offset=yaw_offset,
            name=f"serial port {port}",
            hint="check that the device is plugged in and leader.port names it "
            "(ls /dev/serial/by-id/ on Linux)",
        )
        self.port_name, self.baud = port, baud
        self._port: serial.Serial | None = None  # what serial_for_url returns
        self._buffer = b""
        self._last_seq: int | None = None

    def _connect(self) -> None:
        self._port = serial.serial_for_url(
            self.port_name,
            baudrate=self.baud,
            timeout=READ_TIMEOUT_S,
            write_timeout=WRITE_TIMEOUT_S,
        )
        self._buffer = b""

    def _disconnect(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(OSError):
                port.close()

    def _poll(self) -> None:
        port = self._port
        assert port is not None
        data = port.read(max(1, port.in_waiting))
        if not data:
            return
        lines = (self._buffer + data).split(b"\n")
        self._buffer = lines.pop()
        if len(self._buffer) > MAX_LINE:
            self._count("bad_format")
            self._buffer = b""
        for line in lines:
            self._take(line)

    def _take(self, line: bytes) -> None:
        start = line.rfind(b"$")
        junk = line if start < 0 else line[:start]  # garbage, or the head of a truncated line
        if junk.strip():
            self._count("bad_format")
        if start < 0:
            return
        try:
            parsed = parse_line(line[start:])
        except LineError as e:
            self._count(e.kind)
            return
        if self._last_seq is not None and parsed.seq != (self._last_seq + 1) % SEQ_MODULUS:
            self._count("seq_gaps")
        self._last_seq = parsed.seq
        self._count("samples")
        self._publish(parsed.position, parsed.gripper_closed, parsed.yaw)

    def _write_force(self, force: tuple[float, float, float]) -> None:
        port = self._port
        assert port is not None
        try:
            port.write(feedback_line(self._last_seq or 0, force))
        except serial.SerialTimeoutException:
            self._count("feedback_dropped")
            return
        self._count("feedback_sent")
