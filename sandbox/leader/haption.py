"""Haption leader: a Virtuose arm through Haption's VirtuoseAPI C library (ctypes).

The library is not on PyPI: it comes with the Haption SDK (`libvirtuose.so` on Linux,
`virtuoseDLL.dll` on Windows) and is loaded from the path the scene's `leader.library` or
the `SANDBOX_VIRTUOSE_LIB` environment variable gives.

The binding declares the prototypes of `VirtuoseAPI.h` (API 3.x) for the functions it calls.
Assumed, from that header and Haption's published examples:

- `VirtContext` is an opaque pointer; `virtOpen(const char *address)` returns NULL on failure,
  `address` is the controller's `ip#port` (`127.0.0.1#53210` by default).
- Every other function returns an `int`, 0 on success, and `virtGetErrorCode(VC)` /
  `virtGetErrorMessage(code)` (a `char *` the library owns) say what failed.
- The enums (`VirtCommandType`, `VirtIndexingType`) are passed as C `int`s:
  COMMAND_TYPE_IMPEDANCE = 3 (we read the position, we write a force), INDEXING_ALL = 0.
- Scalars are C `float`s passed by value (`virtSetTimeStep(VC, float step)` [s],
  `virtSetForceFactor`, `virtSetSpeedFactor`); `virtSetPowerOn(VC, int)`.
- Poses are `float[7]`: position [m] then the quaternion (qx, qy, qz, qw); forces are
  `float[6]`: force [N] then torque [N m]; `virtGetButton(VC, int button, int *state)`.
- The shared library exports these names itself (the DLL built with VIRTUOSEAPI_DLLEXPORTS);
  a static `libvirtuose.a` cannot be loaded from Python.

The base and observation frames are set to identity, so the device frame is the
controller's; the scene's `scale` and `offset` map it to the world (rotation not supported).
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import time
from collections.abc import Sequence

from sandbox.errors import SandboxError
from sandbox.leader.base import yaw_of
from sandbox.leader.device import DeviceLeader

LIBRARY_ENV = "SANDBOX_VIRTUOSE_LIB"
COMMAND_TYPE_IMPEDANCE = 3
INDEXING_ALL = 0
IDENTITY_FRAME = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # position, quaternion (qx, qy, qz, qw)

_Context = ctypes.c_void_p
_Floats = ctypes.POINTER(ctypes.c_float)
_SIGNATURES: dict[str, tuple[type | None, tuple[type, ...]]] = {
    "virtOpen": (_Context, (ctypes.c_char_p,)),
    "virtClose": (ctypes.c_int, (_Context,)),
    "virtGetErrorCode": (ctypes.c_int, (_Context,)),
    "virtGetErrorMessage": (ctypes.c_char_p, (ctypes.c_int,)),
    "virtSetIndexingMode": (ctypes.c_int, (_Context, ctypes.c_int)),
    "virtSetForceFactor": (ctypes.c_int, (_Context, ctypes.c_float)),
    "virtSetSpeedFactor": (ctypes.c_int, (_Context, ctypes.c_float)),
    "virtSetTimeStep": (ctypes.c_int, (_Context, ctypes.c_float)),
    "virtSetBaseFrame": (ctypes.c_int, (_Context, _Floats)),
    "virtSetObservationFrame": (ctypes.c_int, (_Context, _Floats)),
    "virtSetCommandType": (ctypes.c_int, (_Context, ctypes.c_int)),
    "virtSetPowerOn": (ctypes.c_int, (_Context, ctypes.c_int)),
    "virtGetPosition": (ctypes.c_int, (_Context, _Floats)),
    "virtGetButton": (ctypes.c_int, (_Context, ctypes.c_int, ctypes.POINTER(ctypes.c_int))),
    "virtSetForce": (ctypes.c_int, (_Context, _Floats)),
}

_INSTALL = (
    "It comes with the Haption SDK (libvirtuose.so on Linux, virtuoseDLL.dll on Windows): "
    "install the SDK, then give the library's path as leader.library in the scene or in the "
    f"{LIBRARY_ENV} environment variable"
)


class VirtuoseLibraryError(SandboxError):
    """The VirtuoseAPI library is not given, not loadable or not the VirtuoseAPI."""


class VirtuoseError(OSError):
    """A VirtuoseAPI call failed (the device or its controller is gone)."""


def library_path(configured: str | None) -> str:
    """The library to load: the scene's `leader.library`, else `$SANDBOX_VIRTUOSE_LIB`.

    Raises:
        VirtuoseLibraryError: Neither is set.
    """
    path = configured or os.environ.get(LIBRARY_ENV)
    if not path:
        raise VirtuoseLibraryError(
            f"leader.kind 'haption' needs Haption's VirtuoseAPI library "
            f"and none is given. {_INSTALL}"
        )
    return path


class VirtuoseAPI:
    """The VirtuoseAPI functions this sandbox uses, with their C prototypes declared.

    Args:
        path: The shared library.

    Raises:
        VirtuoseLibraryError: It cannot be loaded or lacks one of the functions.
    """

    def __init__(self, path: str) -> None:
        try:
            lib = ctypes.CDLL(path)
        except OSError as e:
            raise VirtuoseLibraryError(
                f"cannot load Haption's VirtuoseAPI library {path} ({e}). {_INSTALL}"
            ) from e
        for name, (restype, argtypes) in _SIGNATURES.items():
            try:
                function = getattr(lib, name)
            except AttributeError as e:
                raise VirtuoseLibraryError(
                    f"{path} is not Haption's VirtuoseAPI library: it has "
                    f"no function {name}. {_INSTALL}"
                ) from e
            function.restype, function.argtypes = restype, argtypes
        self.path, self._lib = path, lib

    def _check(self, context: int | None, name: str, status: int) -> None:
        if status != 0:
            lib = self._lib
            message = lib.virtGetErrorMessage(lib.virtGetErrorCode(context)) or b"?"
            raise VirtuoseError(f"{name}: {message.decode(errors='replace')}")

    def open(self, address: str) -> int:
        """`virtOpen`: a context for the controller at `address` (`ip#port`)."""
        context = self._lib.virtOpen(address.encode())
        if not context:
            self._check(None, "virtOpen", -1)
        return context

    def close(self, context: int) -> None:
        self._check(context, "virtClose", self._lib.virtClose(context))

    def configure(self, context: int, *, time_step: float) -> None:
        """Impedance mode (position out, force in) at `time_step` [s], identity frames, power on."""
        lib, frame = self._lib, (ctypes.c_float * 7)(*IDENTITY_FRAME)
        calls = (
            ("virtSetIndexingMode", lib.virtSetIndexingMode, (INDEXING_ALL,)),
            ("virtSetForceFactor", lib.virtSetForceFactor, (1.0,)),
            ("virtSetSpeedFactor", lib.virtSetSpeedFactor, (1.0,)),
            ("virtSetTimeStep", lib.virtSetTimeStep, (time_step,)),
            ("virtSetBaseFrame", lib.virtSetBaseFrame, (frame,)),
            ("virtSetObservationFrame", lib.virtSetObservationFrame, (frame,)),
            ("virtSetCommandType", lib.virtSetCommandType, (COMMAND_TYPE_IMPEDANCE,)),
            ("virtSetPowerOn", lib.virtSetPowerOn, (1,)),
        )
        for name, function, args in calls:
            self._check(context, name, function(context, *args))

    def power_off(self, context: int) -> None:
        self._check(context, "virtSetPowerOn", self._lib.virtSetPowerOn(context, 0))

    def position(self, context: int) -> tuple[float, ...]:
        """`virtGetPosition`: (7,) pose, position [m] and quaternion (qx, qy, qz, qw)."""
        pose = (ctypes.c_float * 7)()
        self._check(context, "virtGetPosition", self._lib.virtGetPosition(context, pose))
        return tuple(pose)

    def button(self, context: int, number: int) -> bool:
        """`virtGetButton`: whether button `number` is pressed."""
        state = ctypes.c_int(0)
        self._check(
            context, "virtGetButton", self._lib.virtGetButton(context, number, ctypes.byref(state))
        )
        return state.value != 0

    def set_force(self, context: int, force: Sequence[float]) -> None:
        """`virtSetForce`: force [N] (3,) with zero torque."""
        wrench = (ctypes.c_float * 6)(*force, 0.0, 0.0, 0.0)
        self._check(context, "virtSetForce", self._lib.virtSetForce(context, wrench))


class HaptionLeader(DeviceLeader):
    """A Haption Virtuose arm as the leader (`leader.kind: haption`), with force feedback.

    The I/O thread reads the pose and the gripper button every `time_step` and writes the
    latest feedback force; the controller runs its own servo loop at that time step.

    Args:
        library: The VirtuoseAPI library path (see `library_path`).
        address: The controller's `ip#port`.
        start: (3,) world reference held until the first sample [m].
        time_step: Period of the exchange with the controller [s] (the loop's dt).
        gripper_button: The button that closes the gripper while pressed.
        scale, offset, timeout_s: The device-to-world map and staleness.
        yaw_offset: The scene's gripper yaw the device's turn about its z is added to [rad].

    Raises:
        VirtuoseLibraryError: The library cannot be loaded.
    """

    FAULTS = ("samples", "non_finite", "feedback_sent", "disconnects", "reconnects")

    def __init__(
        self,
        *,
        library: str,
        address: str,
        start: Sequence[float],
        time_step: float,
        gripper_button: int = 1,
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
            name=f"Haption Virtuose at {address}",
            hint="check that the controller is on and leader.address is its ip#port",
        )
        self.api = VirtuoseAPI(library)
        self.address, self.time_step, self.gripper_button = address, time_step, gripper_button
        self._context: int | None = None
        self._next_poll = 0.0

    def _connect(self) -> None:
        context = self.api.open(self.address)
        try:
            self.api.configure(context, time_step=self.time_step)
        except VirtuoseError:
            self.api.close(context)
            raise
        self._context = context

    def _disconnect(self) -> None:
        context, self._context = self._context, None
        if context is None:
            return
        api = self.api
        releases = (
            lambda: api.set_force(context, (0.0, 0.0, 0.0)),
            lambda: api.power_off(context),
            lambda: api.close(context),
        )
        for release in releases:
            with contextlib.suppress(VirtuoseError):  # the controller may be gone already
                release()

    def _poll(self) -> None:
        delay = self._next_poll - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        self._next_poll = max(self._next_poll + self.time_step, time.monotonic())
        context = self._context
        assert context is not None
        pose = self.api.position(context)
        closed = self.api.button(context, self.gripper_button)
        if not all(math.isfinite(v) for v in pose[:3]):
            self._count("non_finite")
            return
        self._count("samples")
        self._publish(pose[:3], closed, yaw_of(*pose[3:7]))

    def _write_force(self, force: tuple[float, float, float]) -> None:
        assert self._context is not None
        self.api.set_force(self._context, force)
        self._count("feedback_sent")
