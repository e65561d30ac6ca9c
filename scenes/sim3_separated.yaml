# yaml-language-server: $schema=../assets/scene.schema.json
# Simulation 3 of the paper (Sec. V-B, Fig. 3b, Fig. 5): separated obstacles.
# The operator draws a straight line from P0 to Pg; two boxes, each in a spherical safety
# boundary, sit apart on either side of it: every method gets through; the comparison is
# how far each strays from the line.
#
# Where this differs from the paper, and why (docs/studies.md, "Simulations 2 and 3", has
# the measurements): the box centres, the line and its timing are the paper's, but the
# paper's numbers describe a point robot. The Panda's hand is 3.8 cm above its tool point
# and its fingers are 2.1 x 5.3 cm even when closed, so
#   - the fingers are closed for the run (open, they reach 7 cm along the path);
#   - the boxes are 6 cm tall instead of 8 (same centres): an 8-cm box centred on the tool
#     path rises 4 cm above it, into the hand; at 6 cm the hand passes 7 mm above the tops;
#   - r0 = 0.065 m instead of 0.06: the closed gripper needs 6.32 cm from a box centre in
#     the worst direction (its corner against the box's corner, for 2 mm clearance); the
#     paper's 6 cm leaves it touching both boxes under the fixed-boundary CBF. 6.5 cm still
#     leaves a 9-mm gap between the spheres (the paper's gap: 1.9 cm);
#   - delta_h_max = 1.5 mm: IA-ACBF may shrink a sphere to 6.35 cm and no further.
version: 1
name: sim3-separated
description: Straight reference past two separated boxes (paper Simulation 3).
robot: panda
rate_hz: 500
duration_s: 10.0

safety:
  physical_barriers: false       # the paper's layer alone, as the paper's study (docs/studies.md)
  method: ia-acbf
  framework: proxy

leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.4, -0.15, 0.2]}
    - {t: 1.0, p: [0.4, -0.15, 0.2]}
    - {t: 7.0, p: [0.4, 0.15, 0.2]}
  gripper:
    - {t: 0.0, action: close}

objects:
  - {name: o1, shape: box, size: [0.08, 0.02, 0.06], position: [0.38, -0.06, 0.2],
     color: steelblue, role: obstacle, boundary_radius: 0.065,
     adaptation: {delta_h_max: 0.0015}}
  - {name: o2, shape: box, size: [0.08, 0.02, 0.06], position: [0.45, 0.06, 0.2],
     color: steelblue, role: obstacle, boundary_radius: 0.065,
     adaptation: {delta_h_max: 0.0015}}

task: {kind: reach_goal, goal: [0.4, 0.15, 0.2], tolerance: 0.01}
