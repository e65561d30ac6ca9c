# yaml-language-server: $schema=../assets/scene.schema.json
# A moving obstacle: the operator draws a straight line across the table while a ball,
# floating at the tool's height in its safety sphere, sweeps across that line at 0.25 m/s,
# back and forth. The ball follows its waypoints whatever happens (a kinematic body:
# `movable: false`); its boundary is told the centre's velocity and acceleration, so the
# barrier pushes the proxy ahead of the sphere and lets it through behind it. The gripper is
# closed for the run; r0 = 0.085 m keeps the hand and fingers (3.8 cm above and 2.7 cm
# beside the tool point) off the 3-cm ball while the arm lags the proxy.
version: 1
name: moving-obstacle
description: A ball sweeping across the operator's straight path at 0.25 m/s.
robot: panda
rate_hz: 500
duration_s: 9.0

safety:
  method: ia-acbf
  framework: proxy

leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.45, -0.2, 0.2]}
    - {t: 1.0, p: [0.45, -0.2, 0.2]}
    - {t: 7.0, p: [0.45, 0.2, 0.2]}
  gripper:
    - {t: 0.0, action: close}

objects:
  - name: sweeper
    shape: sphere
    radius: 0.03
    position: [0.7, 0.0, 0.2]
    color: orange
    movable: false
    boundary_radius: 0.085
    waypoints:
      - {t: 1.0, p: [0.7, 0.0, 0.2]}
      - {t: 2.6, p: [0.3, 0.0, 0.2]}
      - {t: 4.2, p: [0.7, 0.0, 0.2]}
      - {t: 5.8, p: [0.3, 0.0, 0.2]}

task: {kind: reach_goal, goal: [0.45, 0.2, 0.2], tolerance: 0.01}
