"""The scripted leader: piecewise-linear in time, held outside its waypoints; bad waypoints
are refused with what was wrong."""

from __future__ import annotations

import numpy as np
import pytest

from sandbox.errors import ConfigError
from sandbox.leader.scripted import ScriptedLeader


def test_the_reference_is_linear_between_waypoints_and_held_outside():
    leader = ScriptedLeader([1.0, 3.0], [[0.0, 0.0, 0.2], [0.4, -0.2, 0.2]], [(2.0, True)])
    assert leader.position_tuple(0.0) == (0.0, 0.0, 0.2)
    np.testing.assert_allclose(leader.position(2.5), [0.3, -0.15, 0.2], atol=1e-12)
    assert leader.position_tuple(9.0) == (0.4, -0.2, 0.2)
    assert not leader.gripper_closed(1.9) and leader.gripper_closed(2.0)


@pytest.mark.parametrize(
    "times,points,message",
    [
        ([0.0], [[0.0, 0.0]], "waypoints must be (k, 3) points [m], got shape (1, 2)"),
        (
            [0.0, 1.0],
            [[0.0, 0.0, 0.0]],
            "a scripted leader needs as many times as waypoints, at least one; got 2 times and "
            "1 waypoints",
        ),
        (
            [],
            np.zeros((0, 3)),
            "a scripted leader needs as many times as waypoints, at least one; got 0 times and "
            "0 waypoints",
        ),
        (
            [0.0, 1.0, 1.0],
            [[0.0, 0.0, 0.0]] * 3,
            "waypoint times must be strictly increasing, got 1.0 after 1.0 (waypoint 2)",
        ),
    ],
)
def test_bad_waypoints_are_refused_with_what_was_wrong(times, points, message):
    with pytest.raises(ConfigError) as info:
        ScriptedLeader(times, points)
    assert str(info.value) == message
