# yaml-language-server: $schema=../../assets/scene.schema.json
# The example plugin's scene: its `circle` leader drives the Panda's tool point (gripper
# down) around a horizontal circle, and its `velocity-damper` method keeps the tool point
# out of the safety sphere of a ball that stands inside the circle's path.
#
#     pip install -e examples/plugin
#     python -m sandbox run examples/plugin/circle.yaml
#     python -m sandbox run examples/plugin/circle.yaml --method cbf    # the same, with the QP
version: 1
name: plugin-circle
description: The example plugin's circle leader and velocity-damper method on the Panda.
robot: panda
rate_hz: 500
duration_s: 6.0

safety:
  method: velocity-damper
  options:
    distance: 0.05               # D [m]: boundaries closer than this damp the input
    gain: 5.0                    # k [1/s]: the distance shrinks at most at k times itself

leader:
  kind: circle
  start: [0.45, 0.0, 0.25]       # the tool point at t = 0: the circle's centre [m]
  options:
    center: [0.45, 0.0, 0.25]    # [m]; the circle is horizontal, at this height
    radius: 0.1                  # [m]
    period: 4.0                  # [s] per turn at full speed
    lead_in_s: 1.0               # [s] from start to the circle, then as long up to speed

objects:
  - {name: ball, shape: sphere, radius: 0.02, position: [0.45, 0.16, 0.25], color: orange,
     role: obstacle, boundary_radius: 0.08, movable: false}
