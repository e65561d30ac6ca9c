"""`serve --foxglove`: a real `python -m sandbox serve --foxglove PORT` and a websocket client
that speaks Foxglove's protocol as the Foxglove app does (topics, parameters, publishing);
the page's own view of the tool through a `ViewerProbe`."""

from __future__ import annotations

import base64
import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_serve import Served, free_port, listening_addresses

from sandbox.errors import SandboxError
from sandbox.mailbox import Mailbox
from sandbox.run.recording.foxglove import ProtobufDecoder
from sandbox.run.recording.recorder import LEADER_SCHEMA, LOOP_SCHEMA
from sandbox.ui.engine import GizmoLeader
from sandbox.ui.live import GIZMO_SCHEMA, PARAMETERS, checked_value, gizmo_values
from sandbox.ui.panel import SLIDERS
from sandbox.ui.probe import FoxgloveProbe, ViewerProbe
from sandbox.ui.tabs import DRIVING, WATCHING

ROOT = Path(__file__).resolve().parents[1]
GIZMO_CHANNEL = 7  # the id this client gives the channel it advertises


def wait_for(condition, what: str, seconds: float = 30.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


class ServedLive(Served):
    """`serve --foxglove PORT`: the page's port and the Foxglove one."""

    def __init__(self, *args: str) -> None:
        self.foxglove_port = free_port()
        super().__init__(free_port(), *args, "--foxglove", str(self.foxglove_port))
        self.banner = self.output[-1]


@pytest.fixture(scope="module")
def served():
    server = ServedLive()
    yield server
    if server.process.poll() is None:
        assert server.stop() == 0


class FoxgloveClient(FoxgloveProbe):
    """The probe, once it was advertised the four topics."""

    def __init__(self, port: int, **options) -> None:
        super().__init__(f"ws://127.0.0.1:{port}", **options)
        wait_for(lambda: {"/tf", "/scene", "/leader", "/loop"} <= set(self.channels), "advertise")

    def advertise_gizmo(self) -> None:
        self.advertise(GIZMO_CHANNEL, "/gizmo", GIZMO_SCHEMA)


@pytest.fixture
def client(served):
    connection = FoxgloveClient(served.foxglove_port)
    yield connection
    connection.close()


def test_the_banner_names_both_addresses_and_both_bind_loopback_only(served):
    assert f"ws://127.0.0.1:{served.foxglove_port}" in served.banner
    assert f"http://127.0.0.1:{served.port}" in served.banner
    assert listening_addresses(served.foxglove_port) == {"127.0.0.1"}


def test_a_client_is_advertised_the_recordings_topics(client):
    channels = client.channels
    assert client.socket.subprotocol == "foxglove.sdk.v1"
    for topic, name in (("/tf", "foxglove.FrameTransforms"), ("/scene", "foxglove.SceneUpdate")):
        assert (channels[topic]["schemaName"], channels[topic]["encoding"]) == (name, "protobuf")
    for topic, schema in (("/leader", LEADER_SCHEMA), ("/loop", LOOP_SCHEMA)):
        channel = channels[topic]
        assert (channel["schemaName"], channel["encoding"]) == (schema["title"], "json")
        assert channel["schemaEncoding"] == "jsonschema"
        assert json.loads(channel["schema"]) == schema


def test_a_client_speaking_the_old_subprotocol_name_alone_gets_the_stream(served):
    """A client made before the rename offers `foxglove.websocket.v1` only: the relay takes
    it, it is advertised the same channels and gets /tf at its rate."""
    old = FoxgloveClient(served.foxglove_port, subprotocols=("foxglove.websocket.v1",))
    try:
        assert old.socket.subprotocol == "foxglove.websocket.v1"
        channels = old.channels
        assert channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
        assert channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"
        old.subscribe("/tf", 1)
        wait_for(lambda: old.received[1], "the first /tf")
        assert tf_rate(old, 1) >= 10.0
        values = old.request("getParameters", "old", parameterNames=["safety.method"])
        assert set(values) == {"safety.method"}
    finally:
        old.close()


def test_a_client_offering_neither_name_is_refused(served):
    with pytest.raises(Exception, match="40[0-9]|subprotocol"):
        FoxgloveProbe(f"ws://127.0.0.1:{served.foxglove_port}", subprotocols=("chat",)).close()


def tf_rate(client: FoxgloveClient, subscription: int, seconds: float = 3.0) -> float:
    """/tf messages per second over the next `seconds`."""
    before = len(client.received[subscription])
    time.sleep(seconds)
    return (len(client.received[subscription]) - before) / seconds


def test_the_subscribed_topics_stream_at_their_rates(client):
    client.subscribe("/tf", 1)
    client.subscribe("/loop", 2)
    wait_for(lambda: client.received[1] and client.received[2], "the first messages")
    assert tf_rate(client, 1) >= 10.0
    tf = client.channels["/tf"]
    decode = ProtobufDecoder(tf["schemaName"], base64.b64decode(tf["schema"]))
    frames = {t["child_frame_id"] for t in decode(client.received[1][-1][1])["transforms"]}
    assert {"tool", "panda_link0"} <= frames
    state = json.loads(client.received[2][-1][1])
    assert set(state) == set(LOOP_SCHEMA["properties"])
    assert len(client.received[2]) > 8 * len(client.received[1])  # every tick; /tf at 50 Hz


def test_get_parameters_lists_the_panels_safety_settings(client):
    values = client.request("getParameters", "g1", parameterNames=[])
    fields = {"method", "intention_filter", *(s[0] for s in SLIDERS)}
    assert set(values) == {f"safety.{f}" for f in fields} == {f"safety.{f}" for f in PARAMETERS}
    assert values["safety.method"] == "ia-acbf"
    assert values["safety.proxy_mass"] == 1.0
    named = client.request("getParameters", "g2", parameterNames=["safety.stiffness"])
    assert named == {"safety.stiffness": 400.0}


def test_set_parameters_applies_a_valid_change_and_refuses_an_invalid_one(client):
    client.send({"op": "subscribeParameterUpdates", "parameterNames": ["safety.method"]})
    answer = client.request(
        "setParameters", "s1", parameters=[{"name": "safety.method", "value": "cbf"}]
    )
    assert answer["safety.method"] == "cbf"
    wait_for(  # the loop applied it: what a later get reads is the loop's configuration
        lambda: (
            client.request("getParameters", f"g{time.monotonic()}", parameterNames=[])[
                "safety.method"
            ]
            == "cbf"
        ),
        "the loop to apply safety.method",
    )
    for i, bad in enumerate((-1.0, "heavy", True, 1e9)):
        answer = client.request(
            "setParameters", f"bad{i}", parameters=[{"name": "safety.proxy_mass", "value": bad}]
        )
        assert answer["safety.proxy_mass"] == 1.0  # the current value
    unknown = client.request(
        "setParameters", "bad-method", parameters=[{"name": "safety.method", "value": "magic"}]
    )
    assert unknown["safety.method"] == "cbf"
    client.request(
        "setParameters", "s2", parameters=[{"name": "safety.method", "value": "ia-acbf"}]
    )
    wait_for(
        lambda: (
            client.request("getParameters", f"g{time.monotonic()}", parameterNames=[])[
                "safety.method"
            ]
            == "ia-acbf"
        ),
        "safety.method back",
    )
    assert any(  # the change was published to a subscriber, without a request id
        "id" not in m and {"name": "safety.method", "value": "ia-acbf"} in m["parameters"]
        for m in client.parameter_values
    )


def test_a_change_on_the_page_is_published_to_the_clients(served, client):
    client.send({"op": "subscribeParameterUpdates", "parameterNames": ["safety.stiffness"]})
    probe = page(served)
    try:
        wait_for(lambda: "K_p [N/m]" in probe.gui, "the panel")
        probe.set_gui("K_p [N/m]", 600.0)
        wait_for(
            lambda: any(
                {"name": "safety.stiffness", "type": "float64", "value": 600.0} in m["parameters"]
                for m in client.parameter_values
            ),
            "safety.stiffness published",
        )
        probe.set_gui("K_p [N/m]", 400.0)
    finally:
        probe.close()


def test_the_pages_panel_follows_a_change_from_foxglove(served, client):
    """A client sets the detection: the page's dropdown shows it, and the status says why."""
    probe = page(served)
    try:
        wait_for(lambda: "intention detection" in probe.gui, "the panel")
        dropdown = probe.gui["intention detection"]
        assert probe.gui_props[dropdown]["value"] == "lowpass-hysteresis"
        client.request(
            "setParameters", "d1", parameters=[{"name": "safety.intention_filter", "value": "none"}]
        )
        wait_for(lambda: probe.gui_props[dropdown]["value"] == "none", "the dropdown to follow")
        wait_for(
            lambda: any("set from Foxglove: intention_filter = none" in t for t in probe.texts()),
            "the status line",
        )
        client.request(
            "setParameters",
            "d2",
            parameters=[{"name": "safety.intention_filter", "value": "lowpass-hysteresis"}],
        )
        wait_for(lambda: probe.gui_props[dropdown]["value"] == "lowpass-hysteresis", "back")
    finally:
        probe.close()


def page(served: ServedLive) -> ViewerProbe:
    """A tab on the page that drives (it takes control if another one still does)."""
    probe = ViewerProbe(f"ws://127.0.0.1:{served.port}")
    wait_for(lambda: any(t in (DRIVING, WATCHING) for t in probe.texts()), "the tab's role")
    if DRIVING not in probe.texts():
        probe.set_gui("take control", True)
        wait_for(lambda: DRIVING in probe.texts(), "control")
    return probe


def tool_position(probe: ViewerProbe) -> np.ndarray:
    wait_for(lambda: "/tool" in probe.positions, "the tool on the page")
    return np.array(probe.positions["/tool"])


def test_a_published_gizmo_pose_moves_the_tool_and_garbage_does_not(served, client):
    probe = page(served)
    try:
        start = tool_position(probe)
        target = start + np.array([0.05, 0.08, -0.05])  # free space (as tests/test_serve.py)
        client.advertise_gizmo()
        time.sleep(0.2)
        client.publish(GIZMO_CHANNEL, json.dumps({"position": target.tolist()}).encode())
        wait_for(
            lambda: np.linalg.norm(np.array(probe.positions["/tool"]) - target) < 0.01,
            "the tool to reach the published pose",
            seconds=10.0,
        )
        client.subscribe("/tf", 3)
        garbage = [
            b"not json",
            b'{"position": [0.1, 0.2]}',
            b'{"position": "here"}',
            b'{"position": [1e999, 0, 0.3]}',
            b'{"position": [100.0, 0.0, 0.3]}',
            b'{"position": [0.4, 0.0, 0.3], "gripper_closed": "yes"}',
            b'{"position": {"x": 0.4, "y": null, "z": 0.3}}',
            b"[0.4, 0.0, 0.3]",
            b'{"position": [0.4, 0.0, 0.3], "pad": "' + b"x" * 100_000 + b'"}',
        ]
        for _ in range(20):
            for data in garbage:
                client.publish(GIZMO_CHANNEL, data)
        client.publish(99, b'{"position": [0.4, 0.0, 0.3]}')  # never advertised
        assert tf_rate(client, 3) >= 10.0  # the stream goes on
        assert np.linalg.norm(np.array(probe.positions["/tool"]) - target) < 0.01
        wait_for(
            lambda: any("ignored" in m["message"] for m in client.statuses),
            "a status about the ignored messages",
        )
        back = start.tolist()
        client.publish(
            GIZMO_CHANNEL, json.dumps({"position": dict(zip("xyz", back, strict=True))}).encode()
        )
        wait_for(
            lambda: np.linalg.norm(np.array(probe.positions["/tool"]) - start) < 0.01,
            "the tool back at its start ({x, y, z} form)",
            seconds=10.0,
        )
    finally:
        probe.close()


def test_a_reset_keeps_the_server_and_the_stream(served, client):
    client.subscribe("/tf", 4)
    wait_for(lambda: client.received[4], "/tf")
    probe = page(served)
    try:
        wait_for(lambda: "reset scene" in probe.gui, "the panel")
        probe.set_gui("reset scene", True)
        time.sleep(1.0)
        assert tf_rate(client, 4, seconds=2.0) >= 10.0
    finally:
        probe.close()
    values = client.request("getParameters", "after-reset", parameterNames=["safety.method"])
    assert values == {"safety.method": "ia-acbf"}


def test_foxglove_is_refused_with_replay():
    recording = ROOT / "tests/data/recording_without_yaw.mcap"
    result = subprocess.run(
        [sys.executable, "-m", "sandbox", "serve", "--replay", str(recording), "--foxglove"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "error: serve --foxglove: a recording played back has no live loop to stream; "
        "open the recording itself in Foxglove (docs/foxglove.md)"
    ]


def test_a_foxglove_port_in_use_is_one_line_and_leaves_nothing_running():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        page = free_port()
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "sandbox",
                "serve",
                "--port",
                str(page),
                "--foxglove",
                str(port),
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: serve --foxglove: cannot listen on")
    assert f"127.0.0.1:{port}" in lines[0] and "in use" in lines[0]
    assert result.stdout == ""  # neither the page nor its address: nothing was served
    with socket.socket() as s:  # the page's port is free again
        s.bind(("127.0.0.1", page))


# --- the pieces, without a server -----------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "values"),
    [
        (b'{"position": [0.4, 0.1, 0.3]}', [0.4, 0.1, 0.3, math.nan, math.nan]),
        (
            b'{"position": {"x": 0.4, "y": 0.1, "z": 0.3}, "gripper_closed": true, "yaw": 0.5}',
            [0.4, 0.1, 0.3, 1.0, 0.5],
        ),
        (b'{"position": [0, 0, 1], "gripper_closed": false}', [0.0, 0.0, 1.0, 0.0, math.nan]),
        (b'{"position": [0, 0, 1], "yaw": 7}', [0.0, 0.0, 1.0, math.nan, 7 - 2 * math.pi]),
    ],
)
def test_gizmo_messages_become_the_mailboxs_values(data, values):
    np.testing.assert_allclose(gizmo_values(data), values, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"{",
        b"null",
        b'{"gripper_closed": true}',
        b'{"position": [0.4, 0.1]}',
        b'{"position": [0.4, 0.1, true]}',
        b'{"position": [0.4, 0.1, 1e400]}',
        b'{"position": [0.4, 0.1, -11.0]}',
        b'{"position": [0.4, 0.1, 0.3], "yaw": "left"}',
        b'{"position": [0.4, 0.1, 0.3], "gripper_closed": 1}',
        b'{"position": [0.4, 0.1, 0.3], "gripper_closed": 0.5}',
        b'{"position": [0.4, 0.1, 0.3], "gripper_closed": null}',
        b'{"position": [0.4, 0.1, 0.3], "yaw": null}',
        b'{"position": [1' + b"0" * 400 + b", 0.1, 0.3]}",
        b'{"position": [0.4, 0.1, 0.3], "x": "' + b"y" * 5000 + b'"}',
    ],
)
def test_gizmo_garbage_is_refused(data):
    with pytest.raises(ValueError):
        gizmo_values(data)


def test_the_gizmo_leader_holds_what_a_remote_drag_leaves_out():
    page, remote = Mailbox(5), Mailbox(5)
    leader = GizmoLeader(page, np.zeros(3), remote)
    page.write(np.array([0.1, 0.2, 0.3, 1.0, 0.7]))
    sample = leader.sample(0.0)
    assert sample.gripper_closed and sample.yaw == 0.7
    remote.write(np.array([0.4, 0.0, 0.2, math.nan, math.nan]))
    sample = leader.sample(0.002)
    np.testing.assert_array_equal(sample.position, [0.4, 0.0, 0.2])
    assert sample.gripper_closed and sample.yaw == 0.7 and sample.t == 0.002
    remote.write(np.array([0.5, 0.0, 0.2, 0.0, -0.3]))
    sample = leader.sample(0.004)
    assert not sample.gripper_closed and sample.yaw == -0.3
    page.write(np.array([0.1, 0.2, math.inf, 1.0, 0.7]))  # not a drag: nothing changes
    np.testing.assert_array_equal(leader.sample(0.006).position, [0.5, 0.0, 0.2])


def test_parameter_values_are_checked_as_the_panel_checks_them():
    assert checked_value("proxy_mass", 2) == 2.0
    assert checked_value("method", "cbf") == "cbf"
    for field, value in (
        ("proxy_mass", 0.0),  # below the slider's 0.2
        ("proxy_mass", math.nan),
        ("stiffness", "400"),
        ("method", "magic"),
        ("intention_filter", 1),
    ):
        with pytest.raises(SandboxError, match=r"^safety\."):
            checked_value(field, value)


def test_the_live_topics_are_built_as_the_recording_writes_them(tmp_path):
    """/leader and /loop: the recorder's messages are `leader_message` and `loop_message` of
    the tick, the functions the live stream logs."""
    from mcap.reader import make_reader

    from sandbox.paths import DEFAULT_SCENE
    from sandbox.run.recording.recorder import leader_message, loop_message
    from sandbox.run.session import Session
    from sandbox.scene import load_scene

    path = tmp_path / "run.mcap"
    built: dict[str, list] = {"/leader": [], "/loop": []}

    def keep(tick) -> None:
        built["/leader"].append(json.loads(json.dumps(leader_message(tick))))
        built["/loop"].append(json.loads(json.dumps(loop_message(tick))))

    with Session.from_scene(load_scene(DEFAULT_SCENE), judge=False, record=path) as session:
        session.loop.listeners.append(keep)
        for _ in range(30):
            session.loop.tick()
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/leader", "/loop"]):
            assert json.loads(message.data) == built[channel.topic].pop(0)
    assert built == {"/leader": [], "/loop": []}
