"""Experiment 2, the ball classification task: grasping, the sort_halves judge, the study."""

from __future__ import annotations

import numpy as np
import pytest

from sandbox.errors import SceneError
from sandbox.run.judges import judge_sort_halves
from sandbox.run.runner import run_scene
from sandbox.run.session import scripted_path
from sandbox.scene import load_scene, scene_from_dict
from sandbox.studies import exp2
from sandbox.studies.exp2 import Ball, Move
from sandbox.studies.report import scene_path

#: IA-ACBF on the paper's layer with the default intention detection and the paper's events.
IA_ACBF = ("ia-acbf", "ia-acbf-none")


@pytest.fixture(scope="module")
def cases():
    return exp2.run_cases()


def test_ia_acbf_runs_with_both_intention_detections(cases):
    detection = {case: cases[case].scene.safety.intention_filter for case in IA_ACBF}
    assert detection == {"ia-acbf": "lowpass-hysteresis", "ia-acbf-none": "none"}
    assert exp2.CASES["ia-acbf"][0].startswith("IA-ACBF (lowpass-hysteresis)")
    assert exp2.CASES["ia-acbf-none"][0].startswith("IA-ACBF (paper's events)")
    for case in IA_ACBF:
        assert cases[case].scene.safety.physical_barriers is False  # the paper's layer


@pytest.mark.parametrize("case", IA_ACBF)
def test_ia_acbf_sorts_the_balls_without_touching_an_obstacle(cases, case):
    m = cases[case].metrics
    assert m["task_success"] is True
    assert m["collisions"] == 0
    assert m["boundary_violations"] == 0 and m["qp_failures"] == 0
    for name in ("red1", "pink2"):  # the objects' boundaries shrank to let the hand in
        assert m["max_delta_h_m"][name] > 0.04
    for name in ("pink1", "red2"):  # the obstacles' never did
        assert m["max_delta_h_m"][name] == 0.0


def test_classical_cbf_with_the_conservative_boundary_cannot_pick(cases):
    m = cases["cbf-0.05"].metrics
    assert m["task_success"] is False
    assert m["collisions"] == 0
    assert all(v == 0.0 for v in m["max_delta_h_m"].values())


def test_with_the_physical_barriers_ia_acbf_sorts_without_touching_anything(cases):
    m = cases["ia-acbf-physical"].metrics
    assert m["task_success"] is True
    assert m["collisions"] == 0 and m["table_contacts"] == 0
    assert m["physical_violations"] == 0
    assert m["max_delta_h_m"]["pink1"] == 0.0 and m["max_delta_h_m"]["red2"] == 0.0


def test_classical_cbf_with_a_small_boundary_hits_an_obstacle(cases):
    m = cases["cbf-0.02"].metrics
    assert m["collisions"] >= 1


@pytest.mark.parametrize("case", IA_ACBF)
def test_holding_against_an_object_gets_through_in_about_a_second(cases, case):
    result = cases[case]
    a, names = result.trace.arrays(), result.trace.names
    for name in ("red1", "pink2"):
        i = names.index(name)
        at_boundary = np.flatnonzero(a["e2"][:, i])[0]  # the proxy reached the boundary
        giving_way = np.flatnonzero(a["delta_h"][:, i] > 0.0)[0]
        assert 0.4 <= a["t"][giving_way] - a["t"][at_boundary] <= 1.2
        ball = next(o for o in result.scene.objects if o.name == name)
        inside = np.linalg.norm(a["p_proxy"] - ball.position, axis=1) < float(ball.radius)
        through = np.flatnonzero(inside)[0]  # the tool point among the fingers' reach
        assert a["t"][through] - a["t"][at_boundary] <= 2.2


@pytest.mark.parametrize("case", IA_ACBF)
def test_crossing_an_obstacle_briefly_never_shrinks_it(cases, case):
    result = cases[case]
    a, names = result.trace.arrays(), result.trace.names
    carried = max(float(o.radius) for o in result.scene.objects)
    for name in ("pink1", "red2"):
        ball = next(o for o in result.scene.objects if o.name == name)
        inside = np.linalg.norm(a["p_reference"] - ball.position, axis=1) < (
            ball.boundary_radius + carried
        )
        assert inside.any()  # the operator does cross it
        edges = np.flatnonzero(np.diff(np.r_[0, inside.astype(int), 0]))
        longest = max(end - start for start, end in zip(edges[::2], edges[1::2], strict=True))
        assert longest * result.scene.dt < 0.5
        assert a["delta_h"][:, names.index(name)].max() == 0.0


LAYOUTS = {
    "shifted": (
        (
            Ball("red1", "red", 0.46, -0.16, 0.022),
            Ball("pink1", "hotpink", 0.46, -0.06, 0.03),
            Ball("pink2", "hotpink", 0.60, 0.13, 0.025),
            Ball("red2", "red", 0.62, 0.03, 0.027),
        ),
        (Move("red1", "pink1"), Move("pink2", "red2")),
    ),
    "pink first": (
        (
            Ball("pink1", "hotpink", 0.40, -0.15, 0.026),
            Ball("red1", "red", 0.42, -0.05, 0.028),
            Ball("red2", "red", 0.56, 0.15, 0.024),
            Ball("pink2", "hotpink", 0.55, 0.05, 0.021),
        ),
        (Move("red2", "pink2"), Move("pink1", "red1")),
    ),
    "diagonal": (
        (
            Ball("red1", "red", 0.40, -0.14, 0.025),
            Ball("pink1", "hotpink", 0.46, -0.06, 0.025),
            Ball("pink2", "hotpink", 0.58, 0.15, 0.023),
            Ball("red2", "red", 0.63, 0.03, 0.029),
        ),
        (Move("red1", "pink1"), Move("pink2", "red2")),
    ),
}


@pytest.mark.parametrize("layout", LAYOUTS)
def test_other_layouts_with_their_own_operator_script(layout):
    balls, moves = LAYOUTS[layout]
    m = run_scene(scene_from_dict(exp2.scene_dict(balls, moves), layout)).metrics
    assert m["task_success"] is True
    assert m["collisions"] == 0
    moved = {mv.ball for mv in moves}
    for b in balls:
        assert (m["max_delta_h_m"][b.name] > 0.03) == (b.name in moved)


def test_the_shipped_scene_is_the_studys_layout_and_plan():
    scene = load_scene(scene_path(exp2.SCENE))
    expected = scene_from_dict(exp2.scene_dict(), "helper")
    assert scene.leader == expected.leader

    def spec(o):
        return o.name, o.position.tolist(), o.radius, o.color, o.role, o.boundary_radius, o.mass

    assert list(map(spec, scene.objects)) == list(map(spec, expected.objects))
    assert scene.task == expected.task and scene.duration_s == expected.duration_s


def test_the_planned_operator_aims_at_the_balls_where_they_are():
    """Moved balls get a path that descends onto them where they are, and holds there."""
    scene = load_scene(scene_path(exp2.SCENE), ["objects.red1.position=[0.43,-0.16,0.025]"])
    times, points, events = scripted_path(scene)
    closes = [t for t, closed in events if closed]
    at_close = points[np.searchsorted(times, closes[0]) - 1]
    np.testing.assert_allclose(at_close, [0.43, -0.16, 0.025], rtol=0, atol=1e-4)
    assert np.all(np.diff(times) > 0) and len(closes) == 2
    with pytest.raises(SceneError) as info:
        scripted_path(load_scene(scene_path(exp2.SCENE), ["leader.moves.0.ball=red9"]))
    assert str(info.value).endswith(
        "leader.moves[0].ball: 'red9' is not a movable sphere of the scene; movable spheres: "
        "red1, pink1, pink2, red2"
    )


def _scene(positions: dict[str, tuple[float, float, float]]):
    colours = {"r1": "red", "r2": "red", "p1": "pink", "p2": "pink"}
    return scene_from_dict(
        {
            "version": 1,
            "name": "judge",
            "robot": "panda",
            "leader": {"kind": "scripted", "waypoints": [{"t": 0.0, "p": [0.45, 0.0, 0.25]}]},
            "objects": [
                {
                    "name": n,
                    "shape": "sphere",
                    "radius": 0.025,
                    "position": list(p),
                    "color": colours[n],
                    "mass": 0.05,
                }
                for n, p in positions.items()
            ],
            "task": {"kind": "sort_halves", "axis": "y", "split": 0.0},
        },
        "inline",
    )


def test_sort_halves_judge():
    start = {
        "r1": (0.4, -0.1, 0.025),
        "p1": (0.5, -0.1, 0.025),
        "r2": (0.4, 0.1, 0.025),
        "p2": (0.5, 0.1, 0.025),
    }
    scene = _scene(start)
    assert not judge_sort_halves(scene, {n: np.array(p) for n, p in start.items()})
    sorted_ = {**start, "r1": (0.45, 0.05, 0.025), "p2": (0.45, -0.05, 0.025)}
    assert judge_sort_halves(scene, {n: np.array(p) for n, p in sorted_.items()})
    fallen = {**sorted_, "p1": (0.5, -0.1, -0.3)}  # below the ground
    assert not judge_sort_halves(scene, {n: np.array(p) for n, p in fallen.items()})
    away = {**sorted_, "p1": (1.2, -0.1, 0.025)}  # off the table
    assert not judge_sort_halves(scene, {n: np.array(p) for n, p in away.items()})


def test_the_camera_in_the_loop_gives_the_same_outcome_as_ground_truth(cases):
    scene = load_scene(scene_path(exp2.SCENE), ["perception.source=camera"])
    m = run_scene(scene).metrics
    truth = cases["ia-acbf"].metrics
    assert (m["task_success"], m["collisions"]) == (truth["task_success"], truth["collisions"])
    assert m["task_success"] is True and m["collisions"] == 0
    for name, dh in truth["max_delta_h_m"].items():
        assert (m["max_delta_h_m"][name] > 0.03) == (dh > 0.03)


@pytest.mark.parametrize("case", IA_ACBF)
def test_a_held_ball_is_no_obstacle_and_its_boundary_returns_without_a_jolt(cases, case):
    result = cases[case]
    a, names = result.trace.arrays(), result.trace.names
    for name in ("red1", "pink2"):
        i = names.index(name)
        enabled = a["enabled"][:, i]
        off = np.flatnonzero(~enabled)
        assert len(off) and enabled[-1]  # off while held, back at the end
        back = off[-1] + 1
        assert a["h_tilde"][back, i] >= 0.0  # the proxy was outside when it came back
        jump = np.linalg.norm(a["u_safe"][back] - a["u_nominal"][back])
        assert jump < 1e-9  # it did not push the proxy
    assert result.metrics["min_clearance_m"]["red1"] is not None
