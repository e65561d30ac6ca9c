# Simulation 3 of the paper (Sec. V-B, Fig. 3b, Fig. 5): separated obstacles.
# The operator draws a straight line from P0 to Pg; two boxes 0.08 x 0.02 x 0.08 m, each in
# a spherical safety boundary of r = 0.06 m, sit apart on either side of it: every method
# gets through; the comparison is how far each strays from the line.
version: 1
name: sim3-separated
description: Straight reference past two separated boxes (paper Simulation 3).
robot: panda
rate_hz: 500
duration_s: 10.0

safety:
  method: ia-acbf
  framework: proxy

leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.4, -0.15, 0.2]}
    - {t: 1.0, p: [0.4, -0.15, 0.2]}
    - {t: 7.0, p: [0.4, 0.15, 0.2]}

objects:
  - {name: o1, shape: box, size: [0.08, 0.02, 0.08], position: [0.38, -0.06, 0.2],
     color: steelblue, role: obstacle, boundary_radius: 0.06}
  - {name: o2, shape: box, size: [0.08, 0.02, 0.08], position: [0.45, 0.06, 0.2],
     color: steelblue, role: obstacle, boundary_radius: 0.06}

task: {kind: reach_goal, goal: [0.4, 0.15, 0.2], tolerance: 0.01}
