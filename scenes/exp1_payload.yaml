# yaml-language-server: $schema=../assets/scene.schema.json
# Experiment 1 of the paper (Sec. VI-A, Table II, Figs. 6-8): robustness to an unmodelled
# payload. The operator sweeps the gripper across a red ball (r = 0.03 m, the obstacle,
# 1.5 cm off the line so the barrier steers around one side of it) and back; a 0.5 kg mass
# hangs from the hand on a 0.12 m pendulum that no controller knows of.
# This file is Table II's case 3: the proxy framework with m_p = 1 kg, under the payload.
# `python -m sandbox reproduce exp1` derives the other cases with --set:
#   case 1: classical CBF, no payload (the baseline)  safety.framework=direct, follower.payload=null
#   case 2: classical CBF under the payload           safety.framework=direct
#   case 4: a heavier proxy under the payload         safety.proxy_mass=5
# The fingers are closed for the run: open, the leading finger reaches 7 cm ahead of the
# tool point and touches the ball under every method (the safety sphere is 3 cm larger than
# the ball). The gripper is turned 90 degrees (fingers closing along x, across the sweep):
# the proxy cases meet the ball head-on along the sweep, and the closed fingers reach 1.5 cm
# from the tool point across their closing axis, 3 cm along it. At yaw 0 the heavier
# proxy's gripper (case 4, 2.1 cm from the ball) brushes it (docs/studies.md).
version: 1
name: exp1-payload
description: Sweep past a ball obstacle with an unmodelled swinging payload (paper Experiment 1).
robot: panda
rate_hz: 500
duration_s: 6.0

safety:
  physical_barriers: false       # the paper's layer alone, as the paper's study (docs/studies.md)
  method: cbf
  framework: proxy
  proxy_mass: 1.0

follower:
  payload: {mass: 0.5, length: 0.12}
  gripper_yaw_deg: 90

leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.45, -0.2, 0.25]}
    - {t: 0.5, p: [0.45, -0.2, 0.25]}
    - {t: 2.5, p: [0.45, 0.2, 0.25]}
    - {t: 4.5, p: [0.45, -0.2, 0.25]}
  gripper:
    - {t: 0.0, action: close}

objects:
  - {name: ball, shape: sphere, radius: 0.03, position: [0.465, 0.0, 0.25], color: red,
     role: obstacle, boundary_radius: 0.06, movable: false}
