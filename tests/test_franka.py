"""`robot: franka` against a franky-sim server on 127.0.0.1: tracking and holding in free
space, a fixed boundary and an IA-ACBF hold, the arm's limits, a server killed mid-run.

Tolerances, measured on this shared 2-core machine (load 3-7, docs/franka.md): where
franky-sim's arm clock kept up with the wall's to 0.83 or better, the tool point followed a
0.1 m/s proxy within 2.1-2.9 mm at worst over 6 runs (0.4-0.6 mm median while moving) and
drifted 0.004-0.005 mm while the proxy rested; TRACK_TOL (5 mm) and REST_TOL (1 mm) keep a
margin of 1.7x and 100x over those. With the simulation's clock at 0.63-0.69 of the wall's the worst
error was 3.2-6.1 mm, at 0.36 it was 38 mm: the tracking tolerance is judged only from
MIN_CLOCK_RATE up, below it the test would measure the machine.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml
from franky_sim import franky_sim
from test_serve import Served, free_port

from sandbox.cli import main
from sandbox.follower.franka import (
    DOWN,
    SETTLED_M,
    ArmLimits,
    FrankaFollower,
    keep_scheduling,
    limit_velocity,
    rotation_error,
)
from sandbox.mailbox import Mailbox
from sandbox.run.session import Session
from sandbox.scene import scene_from_dict
from sandbox.ui.chromium import Browser
from sandbox.ui.engine import Engine
from sandbox.ui.panel import arm_status
from sandbox.ui.snapshot import SnapshotLayout

pytest.importorskip("franky")

TRACK_TOL = 0.005  # [m] the tool point's largest distance to a 0.1 m/s proxy
REST_TOL = 0.001  # [m] its largest drift while the proxy rests
#: franky-sim's arm clock against the wall's, below which the tracking is not judged
MIN_CLOCK_RATE = 0.8
#: the share of the loop's ticks that may start late before the link's rate is not judged
MAX_LATE_SHARE = 0.1
X, Z = 0.5, 0.4  # the paths run along y at this x and height [m]


@pytest.fixture(scope="module")
def host():
    with franky_sim() as (address, _):
        yield address


def franka_scene(
    host: str,
    waypoints: list,
    *,
    method: str = "none",
    objects: tuple = (),
    duration: float | None = None,
    physical_barriers: bool = True,
    **follower,
) -> dict:
    return {
        "version": 1,
        "name": "franka",
        "robot": "franka",
        "duration_s": duration if duration is not None else waypoints[-1][0] + 0.6,
        "safety": {"method": method, "physical_barriers": physical_barriers},
        "follower": {"host": host, **follower},
        "objects": list(objects),
        "leader": {"kind": "scripted", "waypoints": [{"t": t, "p": p} for t, p in waypoints]},
    }


def run(data: dict):
    with Session.from_scene(scene_from_dict(data, "franka.yaml")) as session:
        return session.run()


def require_real_time(result) -> None:
    """Skip a tracking tolerance when franky-sim's arm clock fell behind the wall's: on a
    busy machine its 1 kHz simulation runs slower (0.5x measured at a load of 7 on 2
    cores) and its arm lags as much; a real arm's clock never waits."""
    rate = result.metrics["follower"]["arm_clock_rate"]
    if rate is None or rate < MIN_CLOCK_RATE:
        pytest.skip(
            f"franky-sim ran at {rate} of real time: the machine is too busy to judge the tracking"
        )


def require_loop_on_time(result) -> None:
    """Skip the link's command-rate check when this process could not keep its own schedule:
    the link thread shares the machine with the loop, and where more than MAX_LATE_SHARE of
    the loop's ticks started over a period late (measured: under 1 % on a quiet machine,
    19-33 % with two or three busy loops on its core) the rate it reaches measures the
    machine. A link that waited for each 30 ms motion sends at ~8 Hz with the loop on time
    (no tick late), so the check still catches it."""
    late, steps = result.metrics["late_ticks"], result.metrics["steps"]
    if late > MAX_LATE_SHARE * steps:
        pytest.skip(
            f"{late} of the loop's {steps} ticks started late: the machine is too busy to judge "
            "the link's command rate"
        )


def sweep(y0: float, y1: float, speed: float = 0.1) -> list:
    """Rest 0.3 s at y0, go to y1 at `speed`, rest after."""
    t = abs(y1 - y0) / speed
    return [(0.0, [X, y0, Z]), (0.3, [X, y0, Z]), (0.3 + t, [X, y1, Z])]


def test_the_tool_point_follows_a_proxy_at_0_1_m_s_and_holds_still_when_it_rests(host):
    result = run(franka_scene(host, sweep(-0.1, 0.1)))
    require_real_time(result)
    a = result.trace.arrays()
    t, p_f, p_p = a["t"], a["p_follower"], a["p_proxy"]
    error = np.linalg.norm(p_f - p_p, axis=1)
    if result.metrics["follower"]["start_error_m"] > SETTLED_M:
        # the settle wait at the start timed out (seen in 2 of some 10 full-suite runs, the
        # arm 11.4 mm off at t = 0, never alone): judged once the arm has caught up
        error = error[int(np.argmax(error <= TRACK_TOL)) :]
    assert error.max() <= TRACK_TOL
    moving = (t > 0.4) & (t < 2.2)
    assert p_f[moving, 1].max() - p_f[moving, 1].min() > 0.15  # it did move along
    rest = t > 2.6  # the proxy has rested 0.3 s
    assert np.ptp(p_f[rest], axis=0).max() <= REST_TOL
    assert np.linalg.norm(p_f[rest] - p_p[rest], axis=1).max() <= REST_TOL
    link = result.metrics["follower"]
    assert link["status"] == "ok"
    assert link["latency_ms"]["median"] is not None and link["latency_ms"]["median"] > 0.0
    assert result.metrics["collisions"] is None  # no geometry of a real arm's links
    assert result.metrics["late_ticks"] is not None  # a real arm runs on the wall clock
    require_loop_on_time(result)
    assert link["command_rate_hz"] > 100.0  # a motion streamed per tick, not per motion


def test_a_fixed_boundary_on_the_path_keeps_the_tool_point_out(host):
    zone = {"name": "z", "shape": "zone", "position": [X, 0.0, Z], "boundary_radius": 0.06}
    # judged at any franky-sim clock: a slower arm lags behind the proxy, it never overshoots
    # it (60.0 mm measured with the clock at 0.72)
    result = run(franka_scene(host, sweep(-0.15, 0.15), method="cbf", objects=(zone,)))
    a = result.trace.arrays()
    distance = np.linalg.norm(a["p_follower"] - zone["position"], axis=1)
    assert distance.min() >= 0.06 - TRACK_TOL
    assert result.metrics["boundary_violations"] == 0
    assert a["p_follower"][:, 1].max() < 0.0  # held in front of the boundary


def test_holding_against_an_object_shrinks_its_boundary_and_the_arm_reaches_it(host):
    ball = {
        "name": "ball",
        "shape": "sphere",
        "radius": 0.02,
        "position": [X, 0.0, Z],
        "role": "object",
        "boundary_radius": 0.06,
    }
    path = [(0.0, [X, -0.15, Z]), (1.5, [X, 0.0, Z])]  # to the ball's centre, then held
    # the paper's layer: with the physical barriers the closed fingers, which lie along the
    # path, stop at the ball's surface (tests/test_physical.py)
    scene = franka_scene(
        host, path, method="ia-acbf", objects=(ball,), duration=6.0, physical_barriers=False
    )
    result = run(scene)
    m = result.metrics
    assert m["max_delta_h_m"]["ball"] > 0.04
    assert m["tool_clearance_m"]["ball"] <= 0.0  # the tool point got inside the ball's radius
    assert m["min_clearance_m"]["ball"] is None  # link clearance: unknown without geometry


def test_the_workspace_box_holds_a_proxy_that_leaves_it(host):
    path = [(0.0, [X, 0.0, 0.15]), (1.5, [X, 0.0, -0.1])]  # down through the floor
    result = run(franka_scene(host, path, workspace_low=[0.2, -0.5, 0.1]))
    z = result.trace.arrays()["p_follower"][:, 2]
    assert z.min() >= 0.1 - TRACK_TOL  # the arm's lag: 1.3 mm past the face measured here
    assert abs(z[-100:] - 0.1).max() <= REST_TOL  # it came to rest on the box's floor


LIMITS = ArmLimits(
    low=np.array([0.2, -0.5, 0.1]),
    high=np.array([0.8, 0.5, 0.8]),
    max_speed=0.5,
    max_acceleration=4.0,
    gain=40.0,
)


def test_the_limits_clip_speed_acceleration_and_the_approach_to_the_box():
    inside = np.array([0.5, 0.0, 0.4])
    v = limit_velocity(
        np.array([3.0, 0.0, 0.0]), inside, np.array([3.0, 0.0, 0.0]) / 6, 0.1, LIMITS
    )
    assert np.linalg.norm(v) == pytest.approx(0.5, abs=1e-12)
    v = limit_velocity(np.array([0.4, 0.0, 0.0]), inside, np.zeros(3), 0.002, LIMITS)
    assert np.linalg.norm(v) == pytest.approx(4.0 * 0.002, abs=1e-12)
    floor = np.array([0.5, 0.0, 0.1])  # on the floor: down is refused, sideways and up not
    v = limit_velocity(np.array([0.1, 0.0, -0.2]), floor, np.array([0.1, 0.0, -0.2]), 0.1, LIMITS)
    assert v[2] == 0.0 and v[0] == pytest.approx(0.1, abs=1e-12)
    near = np.array([0.5, 0.0, 0.102])  # 2 mm above it: down at most gain * 2 mm
    v = limit_velocity(np.array([0.0, 0.0, -0.2]), near, np.array([0.0, 0.0, -0.2]), 0.1, LIMITS)
    assert v[2] == pytest.approx(-40.0 * 0.002, abs=1e-12)
    v = limit_velocity(np.array([0.0, 0.0, 0.2]), floor, np.array([0.0, 0.0, 0.2]), 0.1, LIMITS)
    assert v[2] == pytest.approx(0.2, abs=1e-12)


def test_the_orientation_error_of_the_downward_tool_is_zero_and_turns_back_a_tilt():
    assert np.linalg.norm(rotation_error(DOWN)) <= 1e-12
    c, s = np.cos(0.1), np.sin(0.1)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])  # 0.1 rad about x
    error = rotation_error(tilt @ DOWN)
    assert error == pytest.approx([-0.1, 0.0, 0.0], abs=1e-9)


def test_a_server_killed_mid_run_ends_the_run_with_one_line_and_its_outputs(tmp_path):
    with franky_sim() as (address, server):
        scene = franka_scene(address, sweep(-0.1, 0.1), duration=20.0)
        (tmp_path / "arm.yaml").write_text(yaml.safe_dump(scene))
        out = tmp_path / "out"
        run_ = subprocess.Popen(
            [sys.executable, "-m", "sandbox", "run", str(tmp_path / "arm.yaml"), "--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        killer = threading.Timer(8.0, server.kill)  # well after the run started moving
        killer.start()
        try:
            stdout, stderr = run_.communicate(timeout=120)
        finally:
            killer.cancel()
    assert run_.returncode == 1, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "lost" in lines[0], stderr
    assert "Traceback" not in stdout + stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["follower"]["status"] == "lost"
    assert 0 < metrics["steps"] < 20.0 * 500
    assert (out / "trace.npz").exists()


def test_the_page_draws_the_arm_from_its_joints_and_says_when_it_is_lost():
    with franky_sim() as (address, server):
        data = franka_scene(address, [(0.0, [X, 0.0, Z])])
        data["leader"]["kind"] = "gizmo"
        scene = scene_from_dict(data, "franka.yaml")
        gizmo, snapshots = Mailbox(4), Mailbox(4096)
        layout = SnapshotLayout(0, 0)
        engine = Engine(scene, gizmo, snapshots, generation=1)
        try:
            target = np.array([X, 0.05, Z - 0.05])
            gizmo.write(np.array([*target, 0.0]))
            for _ in range(1500):  # 3 s on the wall clock
                engine.tick(engine.pacer.wait())
            engine.publish()
            snap = layout.decode(snapshots.read())
            server.kill()
            deadline = time.monotonic() + 30.0
            while not engine.held and time.monotonic() < deadline:
                engine.tick(engine.pacer.wait())
            engine.publish()
            lost = layout.decode(snapshots.read())
        finally:
            engine.close()
    assert snap.status["arm"] == 0.0 and snap.status["arm_hz"] > 100.0
    assert np.linalg.norm(snap.vectors["p_tool"] - target) < TRACK_TOL
    # the Panda's model at the arm's measured joints puts its tool link on the arm's tool point
    assert np.linalg.norm(snap.links[12, :3] - snap.vectors["p_tool"]) < 0.005
    assert "commands" in arm_status(snap.status)
    assert lost.status["arm"] == 2.0 and "LOST" in arm_status(lost.status)


def test_serving_a_real_arm_beyond_loopback_needs_the_explicit_flag(tmp_path, capsys):
    (tmp_path / "arm.yaml").write_text(yaml.safe_dump(franka_scene("127.0.0.1", sweep(0, 0.1))))
    status = main(["serve", str(tmp_path / "arm.yaml"), "--host", "0.0.0.0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1
    assert "refusing to serve a real arm on 0.0.0.0" in err[0] and "--allow-remote-arm" in err[0]


def drive(follower: FrankaFollower, p: tuple, seconds: float) -> None:
    """Command the tool point `p` at rest for `seconds`, every control period."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        follower.command(p, (0.0, 0.0, 0.0))
        follower.step()
        time.sleep(0.002)


def test_an_arm_that_stops_answering_is_lost_and_recovers_on_request():
    with franky_sim() as (address, server):
        arm = FrankaFollower(address, dt=0.002, limits=LIMITS)
        try:
            arm.reset(np.array([X, 0.0, Z]))
            drive(arm, (X, 0.02, Z), 1.0)
            assert arm.status == "ok"
            os.kill(server.pid, signal.SIGSTOP)  # the arm's side stops answering
            deadline = time.monotonic() + 30.0
            while arm.status == "ok" and time.monotonic() < deadline:
                drive(arm, (X, 0.02, Z), 0.05)
            assert arm.status == "lost" and "no state" in (arm.error or "")
            os.kill(server.pid, signal.SIGCONT)
            deadline = time.monotonic() + 30.0
            while arm.status != "ok" and time.monotonic() < deadline:
                arm.recover()  # as a user would press the button again until it recovers
                drive(arm, (X, 0.02, Z), 0.5)
            faults = arm.faults  # a server catching up may stall once more: recovered again
            assert arm.status == "ok" and faults["reflexes"] == 0
            assert faults["lost"] >= 1 and faults["recoveries"] == faults["lost"]
            drive(arm, (X, -0.03, Z), 1.5)  # it moves again
            assert np.linalg.norm(arm.tool_point() - [X, -0.03, Z]) <= REST_TOL
        finally:
            arm.close()


def test_ctrl_c_stops_the_arm_and_leaves_it_to_the_next_client(tmp_path):
    import franky

    with franky_sim() as (address, _):
        scene = franka_scene(address, [(0.0, [X, -0.1, Z]), (30.0, [X, 0.1, Z])])
        (tmp_path / "arm.yaml").write_text(yaml.safe_dump(scene))
        run_ = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sandbox",
                "run",
                str(tmp_path / "arm.yaml"),
                "--out",
                str(tmp_path / "out"),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        threading.Timer(8.0, run_.send_signal, (signal.SIGINT,)).start()  # while it moves
        _, stderr = run_.communicate(timeout=120)
        assert run_.returncode == 130 and stderr.strip() == "interrupted", stderr
        with keep_scheduling():  # else this test process runs SCHED_FIFO 99 from here on
            robot = franky.Robot(address, realtime_config=franky.RealtimeConfig.Ignore)
        assert not robot.is_in_control  # no motion left running
        y0 = robot.current_pose.end_effector_pose.translation[1]
        assert -0.1 < y0 < 0.1  # it had moved along the path
        time.sleep(0.5)  # not driven: the tool point stays where the run left it
        assert abs(robot.current_pose.end_effector_pose.translation[1] - y0) < REST_TOL


def test_the_direct_framework_drives_the_arm_to_the_reference_and_the_gripper_closes(host):
    data = franka_scene(host, sweep(-0.05, 0.05), duration=3.5)
    data["safety"]["framework"] = "direct"
    data["leader"]["gripper"] = [{"t": 0.5, "action": "close"}]
    with Session.from_scene(scene_from_dict(data, "franka.yaml")) as session:
        result = session.run()
        arm = session.follower
        assert isinstance(arm, FrankaFollower)
        deadline = time.monotonic() + 30.0  # the fingers move at 0.05 m/s
        while (arm.gripper_width() or 0.0) > 0.005 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert arm.gripper_width() is not None and arm.gripper_width() <= 0.005
    assert result.metrics["follower"]["status"] == "ok"
    require_real_time(result)
    p_f = result.trace.arrays()["p_follower"]
    assert np.linalg.norm(p_f[-1] - [X, 0.05, Z]) <= TRACK_TOL  # at the reference's end
    assert p_f[:, 1].max() - p_f[:, 1].min() > 0.09


@pytest.mark.usefixtures("chromium")  # tests/conftest.py
def test_the_browser_page_shows_the_arm_and_says_when_it_is_lost(tmp_path):
    with franky_sim() as (address, server):
        data = franka_scene(address, [(0.0, [X, 0.0, Z])])
        data["leader"]["kind"] = "gizmo"
        (tmp_path / "arm.yaml").write_text(yaml.safe_dump(data))
        # served to every interface, as the explicit flag allows: the page lists who is on it
        served = Served(
            free_port(), str(tmp_path / "arm.yaml"), "--host", "0.0.0.0", "--allow-remote-arm"
        )
        browser = Browser(1500, 950)
        try:
            browser.goto(f"http://127.0.0.1:{served.port}/")
            # the arm's line, and the pages' line once it counts this page alone: it follows
            # the server's connections, and once in CI it did not count 1 yet at the arm's
            # first line
            ok = browser.wait_for(
                "/\\narm (ok|STOPPED|LOST)/.test(document.body.innerText) && "
                "document.body.innerText.includes('1 page connected') && "
                "document.body.innerText",
                timeout=180.0,
            )
            assert "arm ok: commands" in ok, ok
            server.kill()
            lost = browser.wait_for(
                "document.body.innerText.includes('arm LOST') && document.body.innerText",
                timeout=180.0,
            )
        finally:
            browser.close()
            status = served.stop()
    assert "recover arm" in ok and "latency" in ok
    assert "1 page connected" in ok, [line for line in ok.splitlines() if "connected" in line]
    assert "arm LOST: no connection" in lost
    assert status == 0  # the page's process and the loop's shut down cleanly


def test_an_arm_that_does_not_answer_exits_2_naming_the_file_and_key(tmp_path, capsys):
    scene = franka_scene("127.255.255.254", sweep(0.0, 0.1))  # nothing listens there
    (tmp_path / "arm.yaml").write_text(yaml.safe_dump(scene))
    status = main(["run", str(tmp_path / "arm.yaml"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1, err
    assert err[0].startswith(f"error: {tmp_path / 'arm.yaml'}: follower.host: no Franka answers")
