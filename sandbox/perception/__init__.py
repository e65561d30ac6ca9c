"""Perception: a simulated RGB-D camera, colour ball detection and tracking (docs/perception.md).

    read_poses(world, robot) -> CameraRig.capture_poses -> BallDetector.detect
        -> BallTracker.update -> SafetyLayer.set_boundary_centers(centers, velocities)

`Perception` chains the three in the caller's process (headless runs, tests);
`PerceptionProcess` runs them in a process of their own (a loop paced to the wall clock).
"""

from __future__ import annotations

from sandbox.perception.camera import (
    FAR,
    NEAR,
    CameraRig,
    Frame,
    PinholeCamera,
    PoseSnapshot,
    read_poses,
    render,
)
from sandbox.perception.detect import BallDetector, ColorClass, Detection, color_classes
from sandbox.perception.pipeline import Perceived, Perception, PerceptionProcess
from sandbox.perception.tracking import BallTracker, Track, TrackerConfig, TrackStatus

__all__ = [
    "FAR",
    "NEAR",
    "BallDetector",
    "BallTracker",
    "CameraRig",
    "ColorClass",
    "Detection",
    "Frame",
    "Perceived",
    "Perception",
    "PerceptionProcess",
    "PinholeCamera",
    "PoseSnapshot",
    "Track",
    "TrackStatus",
    "TrackerConfig",
    "color_classes",
    "read_poses",
    "render",
]
