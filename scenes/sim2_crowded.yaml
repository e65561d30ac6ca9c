# Simulation 2 of the paper (Sec. V-B, Fig. 3a, Fig. 4): crowded obstacles.
# The operator draws a straight line from P0 to Pg; two boxes 0.08 x 0.02 x 0.08 m, each in
# a spherical safety boundary of r = 0.06 m, sit close together across it. The spheres
# overlap, so a fixed boundary (cbf) is trapped between them; IA-ACBF shrinks them while the
# operator keeps pushing along the line.
version: 1
name: sim2-crowded
description: Straight reference through two crowded boxes (paper Simulation 2).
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
  - {name: o1, shape: box, size: [0.08, 0.02, 0.08], position: [0.38, -0.05, 0.2],
     color: steelblue, role: obstacle, boundary_radius: 0.06}
  - {name: o2, shape: box, size: [0.08, 0.02, 0.08], position: [0.45, 0.02, 0.2],
     color: steelblue, role: obstacle, boundary_radius: 0.06}

task: {kind: reach_goal, goal: [0.4, 0.15, 0.2], tolerance: 0.01}
