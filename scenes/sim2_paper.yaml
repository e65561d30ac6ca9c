# yaml-language-server: $schema=../assets/scene.schema.json
# Simulation 2 of the paper (Sec. V-B, Fig. 3, Fig. 4) as the paper gives it: a tool point
# (robot: point3d, a 3-D double integrator behind the proxy, judged on the tool point) draws
# the straight line from P0 to Pg past two boxes of 0.08 x 0.02 x 0.08 m at the paper's
# centres, each in a spherical safety boundary of r = 0.06 m. scenes/sim2_crowded.yaml is the
# same study for the Panda, whose hand needs an adapted layout (docs/studies.md).
# `python -m sandbox reproduce sim2` runs both with IA-ACBF, classical CBF and APF.
version: 1
name: sim2-paper
description: Straight reference past two crowded boxes, the paper's layout, a tool-point robot.
robot: point3d
rate_hz: 500
duration_s: 10.0

safety:
  physical_barriers: false       # the paper's layer alone, as the paper's study (docs/studies.md)
  method: ia-acbf
  framework: proxy
  apf_gain: 3.0e-8               # the repulsion that lets APF through the paper's gap (docs/studies.md)

leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.4, -0.15, 0.2]}
    - {t: 1.0, p: [0.4, -0.15, 0.2]}
    - {t: 7.0, p: [0.4, 0.15, 0.2]}

objects:
  - {name: o1, shape: box, size: [0.08, 0.02, 0.08], position: [0.38, -0.05, 0.2], color: steelblue,
     role: obstacle, boundary_radius: 0.06, adaptation: {delta_h_max: 0.015}}
  - {name: o2, shape: box, size: [0.08, 0.02, 0.08], position: [0.45, 0.02, 0.2], color: steelblue,
     role: obstacle, boundary_radius: 0.06, adaptation: {delta_h_max: 0.015}}

task: {kind: reach_goal, goal: [0.4, 0.15, 0.2], tolerance: 0.01}
