# yaml-language-server: $schema=../assets/scene.schema.json
# Simulation 2 of the paper (Sec. V-B, Fig. 3a, Fig. 4): crowded obstacles.
# The operator draws a straight line from P0 to Pg; two boxes sit close together across it,
# each in a spherical safety boundary. The spheres overlap, so a fixed boundary (cbf) is
# trapped in the pocket between them; IA-ACBF shrinks them while the operator keeps pushing
# along the line and slips through the slot between the boxes.
#
# Where this differs from the paper, and why (docs/studies.md, "Simulations 2 and 3", has
# the measurements): the paper's numbers describe a point robot. The Panda's hand is 3.8 cm
# above its tool point and its fingers are 2.1 x 5.3 cm even when closed, so
#   - the fingers are closed for the run (open, they reach 7 cm along the path);
#   - the boxes are 6 cm tall instead of 8 (same centres): an 8-cm box centred on the tool
#     path rises 4 cm above it, into the hand; at 6 cm the hand passes 7 mm above the tops;
#   - r0 = 0.07 m instead of 0.06 and delta_h_max = 6.5 mm: the closed gripper needs 6.32 cm
#     from a box centre (in the worst direction, for 2 mm clearance), so IA-ACBF may shrink a
#     sphere to 6.35 cm and no further;
#   - the layout is spread along its diagonal about its midpoint (0.415, -0.015): each box
#     moved by (1.2, 1.2) cm, from (0.38, -0.05) and (0.45, 0.02). The slot between the
#     paper's boxes is 5 cm, narrower than the closed gripper, and the spheres can only part
#     for IA-ACBF if their centres are more than 2 x 6.35 cm apart; here they are 13.3 cm
#     apart (the paper's 9.9), still less than 2 r0 = 14 cm, so the spheres overlap;
#   - apf_gain 1e-7 N m^3 (default 1e-5): at the default, the repulsion in the overlap of
#     the spheres (about 10 kN at its 1-mm clamp) holds the APF proxy in the same pocket as
#     the CBF; the paper's APF got through, and at 1e-7 (about 100 N) it does too.
version: 1
name: sim2-crowded
description: Straight reference through two crowded boxes (paper Simulation 2).
robot: panda
rate_hz: 500
duration_s: 10.0

safety:
  physical_barriers: false       # the paper's layer alone, as the paper's study (docs/studies.md)
  method: ia-acbf
  framework: proxy
  apf_gain: 1.0e-7

leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.4, -0.15, 0.2]}
    - {t: 1.0, p: [0.4, -0.15, 0.2]}
    - {t: 7.0, p: [0.4, 0.15, 0.2]}
  gripper:
    - {t: 0.0, action: close}

objects:
  - {name: o1, shape: box, size: [0.08, 0.02, 0.06], position: [0.368, -0.062, 0.2],
     color: steelblue, role: obstacle, boundary_radius: 0.07,
     adaptation: {delta_h_max: 0.0065}}
  - {name: o2, shape: box, size: [0.08, 0.02, 0.06], position: [0.462, 0.032, 0.2],
     color: steelblue, role: obstacle, boundary_radius: 0.07,
     adaptation: {delta_h_max: 0.0065}}

task: {kind: reach_goal, goal: [0.4, 0.15, 0.2], tolerance: 0.01}
