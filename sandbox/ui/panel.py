"""The side panel: leader controls, method and parameters, live plots and status.

Every control sends its value to the loop process as a command; nothing here touches the
simulation directly.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot

from sandbox.errors import SandboxError
from sandbox.registry import METHODS
from sandbox.safety.config import INTENTION_FILTERS, SafetyConfig
from sandbox.ui.snapshot import Snapshot

PLOT_SECONDS = 10.0
PLOT_COLORS = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#ff7f0e",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
)

#: (field, label, min, max, step) of the parameter sliders.
SLIDERS = (
    ("proxy_mass", "proxy mass M_p [kg]", 0.2, 10.0, 0.1),
    ("stiffness", "K_p [N/m]", 50.0, 2000.0, 10.0),
    ("damping", "D_p [N s/m]", 5.0, 200.0, 1.0),
    ("p_ref", "p_ref (E1) [m]", 0.002, 0.1, 0.001),
    ("h_ref", "h_ref (E2) [m]", 0.0005, 0.02, 0.0005),
    ("u_ref1", "u_ref1 (E3) [N]", 0.05, 5.0, 0.05),
    ("u_ref2", "u_ref2 (E4)", 0.05, 1.0, 0.05),
    ("growth_rate", "r, growth [1/s]", 0.5, 20.0, 0.1),
    ("decay_rate", "D, decay [1/s]", 0.2, 20.0, 0.1),
    ("learning_gain", "k [m/tick]", 1e-5, 5e-4, 1e-5),
    ("c1", "c1", 0.0, 0.5, 0.01),
    ("c2", "c2", 0.5, 1.0, 0.01),
)


class Panel:
    """The GUI of one scene.

    Args:
        server: The viser server.
        names: Boundary names, in the layer's order.
        config: The scene's safety configuration (the sliders' starting values).
        scenes: Scene files the picker offers, by display name.
        current_scene: Display name of the scene shown.
        send: Sends a (kind, value) command to the loop process.
        on_gripper: Called with the gripper command (True = closed).
        on_home: Called when the user asks to put the gizmo back on the tool point.
        on_scene: Called with a display name from the scene picker.
        leader: What drives the scene: `gizmo`, or the scene's device or `replay`.
        tremor_mm: The hand's tremor on the gizmo at the start (`leader.operator`) [mm].
        on_objects: Called with the "move objects" toggle (every object gets a gizmo);
            None: no toggle (no object to move).
        on_collision: Called with the "collision spheres" toggle (the robot's spheres the
            physical barriers keep off the objects); None: no toggle (a point robot).
        allowed: Whether a change from this tab id may reach the loop (`sandbox.ui.tabs`);
            a refused change is put back.
        camera: Show the camera's image with its detections (`perception.source: camera`).
        arm: The scene drives a real arm: a recover button, and its link's status line.
        clients: With a real arm served beyond this machine: the pages connected now (ids),
            shown in the status so that everyone sees who else can drive the arm.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        names: tuple[str, ...],
        config: SafetyConfig,
        scenes: list[str],
        current_scene: str,
        send: Callable[[tuple[str, Any]], None],
        on_gripper: Callable[[bool], None],
        on_home: Callable[[], None],
        on_scene: Callable[[str], None],
        leader: str = "gizmo",
        tremor_mm: float = 0.0,
        on_objects: Callable[[bool], None] | None = None,
        on_collision: Callable[[bool], None] | None = None,
        allowed: Callable[[int | None], bool] = lambda _: True,
        camera: bool = False,
        arm: bool = False,
        clients: Callable[[], list[int]] | None = None,
    ) -> None:
        gui = server.gui
        self.names = names
        self.leader = leader
        self.send = send
        self.config = config
        self.notice = ""  # one line of news for the status text (a refused setting, ...)
        self.clients = clients
        self.handles: list[Any] = []
        self.allowed = allowed
        add = self._keep
        on = self._gated

        with gui.add_folder("Leader") as folder:
            self.handles.append(folder)
            gripper = add(gui.add_button_group("gripper", ("open", "close")))
            on(gripper, lambda event: on_gripper(event.target.value == "close"), click=True)
            home = add(gui.add_button("gizmo to tool point", hint="Put the gizmo on the tool"))
            on(home, lambda _: on_home(), click=True)
            if leader == "gizmo":  # a human hand on the gizmo: 9 Hz band-limited tremor
                tremor = add(
                    gui.add_slider(
                        "hand tremor [mm RMS]",
                        0.0,
                        5.0,
                        0.1,
                        float(np.clip(tremor_mm, 0.0, 5.0)),
                        hint="added to the gizmo's reference, per axis",
                    )
                )
                on(tremor, lambda event: send(("tremor_mm", float(event.target.value))))
        with gui.add_folder("Safety") as folder:
            self.handles.append(folder)
            method = add(gui.add_dropdown("method", METHODS.names(), initial_value=config.method))
            on(method, lambda event: self._change("method", event.target.value))
            detection = add(
                gui.add_dropdown(
                    "intention detection",
                    INTENTION_FILTERS,
                    initial_value=config.intention_filter,
                    hint="lowpass-hysteresis: tremor-tolerant (the default); none: the paper's",
                )
            )
            on(detection, lambda event: self._change("intention_filter", event.target.value))
            self.controls: dict[str, Any] = {"method": method, "intention_filter": detection}
            pause = add(gui.add_checkbox("paused", False))
            on(pause, lambda event: send(("pause", event.target.value)))
            reset = add(gui.add_button("reset scene"))
            on(reset, lambda _: send(("reset", None)), click=True)
            picker = add(gui.add_dropdown("scene", scenes, initial_value=current_scene))
            on(picker, lambda event: on_scene(event.target.value))
            if on_objects is not None:
                movers = add(
                    gui.add_checkbox("move objects", False, hint="A gizmo on every object: drag it")
                )
                on(movers, lambda event: on_objects(bool(event.target.value)))
            if on_collision is not None:
                spheres = add(
                    gui.add_checkbox(
                        "collision spheres",
                        False,
                        hint="The hand as the physical barriers see it (red while one acts)",
                    )
                )
                spheres.on_update(lambda event: on_collision(bool(event.target.value)))
        if arm:
            with gui.add_folder("Arm") as folder:
                self.handles.append(folder)
                recover = add(
                    gui.add_button("recover arm", hint="the arm's error recovery after a reflex")
                )
                on(recover, lambda _: send(("recover", None)), click=True)
        with gui.add_folder("Parameters", expand_by_default=False) as folder:
            self.handles.append(folder)
            for field, label, low, high, step in SLIDERS:
                value = float(np.clip(getattr(config, field), low, high))
                slider = add(gui.add_slider(label, low, high, step, value))
                on(slider, self._on_slider(field))
                self.controls[field] = slider
        self.camera = None  # the camera's annotated image (`SandboxApp._show_camera`)
        if camera:
            with gui.add_folder("Camera") as folder:
                self.handles.append(folder)
                self.camera = add(
                    gui.add_image(
                        np.zeros((120, 160, 3), dtype=np.uint8), label="detections", format="jpeg"
                    )
                )
        self.status = add(gui.add_markdown("starting..."))
        self.history: deque[tuple[float, np.ndarray, np.ndarray, tuple]] = deque()
        self.plots = self._make_plots(gui)

    def _keep(self, handle: Any) -> Any:
        self.handles.append(handle)
        return handle

    def _gated(self, handle: Any, handler: Callable[[Any], None], *, click: bool = False) -> None:
        """Attach `handler` to a control, run only for a change from the driving tab; another
        tab's change is refused with a notice and the control put back as it was."""
        state = {"value": getattr(handle, "value", None)}

        def gated(event: Any) -> None:
            if event.client_id is None:  # the server set it (`changed_by_loop`): nothing to send
                state["value"] = getattr(handle, "value", None)
                return
            if self.allowed(event.client_id):
                state["value"] = getattr(handle, "value", None)
                handler(event)
                return
            self.notice = "another tab drives: press take control first"
            if not click and handle.value != state["value"]:
                handle.value = state["value"]

        (handle.on_click if click else handle.on_update)(gated)

    def _on_slider(self, field: str) -> Callable[[Any], None]:
        return lambda event: self._change(field, float(event.target.value))

    def changed_by_loop(self, notice: str, changes: dict[str, Any]) -> None:
        """The loop changed safety settings the page did not (a failing plugin method
        replaced, a Foxglove client's parameter): show why, and the new values."""
        self.config = self.config.replace(**changes)
        for field, value in changes.items():
            control = self.controls.get(field)
            if control is not None:
                control.value = value
        self.notice = notice

    def _change(self, field: str, value: Any) -> None:
        """Send a setting to the loop if it makes a valid configuration, else say why not."""
        try:
            self.config = self.config.replace(**{field: value})
        except SandboxError as e:
            self.notice = f"not applied: {e}"
            return
        self.notice = ""
        self.send(("config", {field: value}))

    def _make_plots(self, gui: Any) -> dict[str, Any]:
        n = len(self.names)
        x = np.zeros(1)
        series = (uplot.Series(label="t [s]"),) + tuple(
            uplot.Series(label=name, stroke=PLOT_COLORS[i % len(PLOT_COLORS)], width=2)
            for i, name in enumerate(self.names)
        )
        scales = {"x": uplot.Scale(time=False)}
        plots: dict[str, Any] = {}
        if n == 0:  # uPlot needs a series per plot: say so instead of plotting nothing
            self._keep(
                gui.add_markdown(
                    "_No safety boundaries in this scene: no confidence or delta h to plot._"
                )
            )
        else:
            plots = {
                "confidence": self._keep(
                    gui.add_uplot(
                        data=(x,) + (x,) * n,
                        series=series,
                        title="confidence c_t",
                        scales={**scales, "y": uplot.Scale(range=(0.0, 1.0))},
                        aspect=2.2,
                    )
                ),
                "delta_h": self._keep(
                    gui.add_uplot(
                        data=(x,) + (x,) * n,
                        series=series,
                        title="delta h [mm]",
                        scales=scales,
                        aspect=2.2,
                    )
                ),
            }
        event_series = (uplot.Series(label="t [s]"),) + tuple(
            uplot.Series(label=label, stroke=PLOT_COLORS[i], width=2)
            for i, label in enumerate(("E1 sync", "E2 near (any)", "E3 input", "E4 blocked"))
        )
        plots["events"] = self._keep(
            gui.add_uplot(
                data=(x,) * 5,
                series=event_series,
                title="events (stacked, on = high)",
                scales={**scales, "y": uplot.Scale(range=(-0.2, 4.2))},
                aspect=2.2,
            )
        )
        return plots

    def remove(self) -> None:
        for handle in reversed(self.handles):
            handle.remove()

    def record(self, snap: Snapshot) -> None:
        """Add a snapshot to the plot history (call for every snapshot)."""
        t = snap.status["t"]
        if self.history and t < self.history[-1][0]:
            self.history.clear()  # the scene was reset
        events = (
            snap.status["e1"],
            float(np.any(snap.boundary("e2"))),
            snap.status["e3"],
            snap.status["e4"],
        )
        self.history.append(
            (t, snap.boundary("confidence").copy(), snap.boundary("delta_h").copy(), events)
        )
        while self.history and self.history[0][0] < t - PLOT_SECONDS:
            self.history.popleft()

    def refresh(self, snap: Snapshot) -> None:
        """Redraw the plots and the status text (call at a few Hz)."""
        if not self.history:
            return
        t = np.array([h[0] for h in self.history])
        confidence = np.array([h[1] for h in self.history]).reshape(len(t), len(self.names))
        delta_h = np.array([h[2] for h in self.history]).reshape(len(t), len(self.names)) * 1e3
        events = np.array([h[3] for h in self.history])
        if "confidence" in self.plots:
            self.plots["confidence"].data = (t, *confidence.T)
            self.plots["delta_h"].data = (t, *delta_h.T)
        self.plots["events"].data = (t, *(events.T * 0.8 + np.arange(4)[:, None]))
        s = snap.status
        flags = []
        if s["paused"]:
            flags.append("**paused**")
        if s["physical"]:
            flags.append("**physical barrier acting**")
        # the follower behind its target: a reference out of reach, or a payload
        lag = float(np.linalg.norm(snap.vectors["p_proxy"] - snap.vectors["p_tool"]))
        self.status.content = "  \n".join(
            [
                f"loop **{s['loop_hz']:.0f} Hz**, late ticks {int(s['late_ticks'])}, "
                f"tick {s['tick_us']:.0f} us, safety step {s['safety_us']:.0f} us",
                f"solver fallbacks {int(s['qp_failures'])}, t = {s['t']:.1f} s, "
                f"tool {lag * 1e3:.0f} mm from the proxy {' '.join(flags)}",
                leader_status(s, self.leader),
                perception_status(s),
                *([arm_status(s)] if s["arm"] >= 0.0 else []),
                *([pages_status(self.clients())] if self.clients is not None else []),
                *([f"**{self.notice}**"] if self.notice else []),
            ]
        )


#: (status field, label) of the leader's fault counters, shown when not zero.
LEADER_COUNTERS = (
    ("stale_ticks", "stale ticks"),
    ("rejected", "rejected references"),
    ("bad_lines", "bad lines"),
    ("seq_gaps", "sequence gaps"),
    ("disconnects", "disconnects"),
    ("reconnects", "reconnects"),
)


def perception_status(status: dict[str, float]) -> str:
    """The status panel's perception line, e.g. `perception camera 15 Hz: 3 tracked, 1 lost`."""
    if status["camera_hz"] < 0.0:
        return "perception ground truth"
    counts = [f"{int(status[k])} {k}" for k in ("tracked", "coasting", "lost") if status[k]]
    return f"perception camera {status['camera_hz']:.0f} Hz" + (
        ": " + ", ".join(counts) if counts else ""
    )


def arm_status(status: dict[str, float]) -> str:
    """The status panel's arm line, e.g. `arm ok: 500 Hz, latency 2.0 / 2.1 ms, ...`."""
    state = ("ok", "**STOPPED** (reflex): recover arm to go on", "**LOST**: no connection")
    line = f"arm {state[int(status['arm'])]}"
    if status["arm"] == 0.0:
        line += (
            f": commands {status['arm_hz']:.0f} Hz, latency {status['arm_latency_ms']:.1f} "
            f"ms median / {status['arm_latency_p99_ms']:.1f} ms p99, state age "
            f"{status['arm_age_ms']:.0f} ms"
        )
    return line


def pages_status(clients: list[int]) -> str:
    """Who else can drive the arm: the pages connected to this server."""
    return (
        f"**{len(clients)} page{'' if len(clients) == 1 else 's'} connected** (ids "
        + ", ".join(map(str, clients))
        + "): each one can drive the arm"
    )


def leader_status(status: dict[str, float], leader: str) -> str:
    """The status panel's leader line, e.g. `leader serial **stale**: bad lines 3, ...`."""
    stale = " **stale**" if status["stale"] else ""
    counts = [f"{label} {int(status[field])}" for field, label in LEADER_COUNTERS if status[field]]
    return f"leader {leader}{stale}" + (": " + ", ".join(counts) if counts else "")
