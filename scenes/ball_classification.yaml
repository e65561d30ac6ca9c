# yaml-language-server: $schema=../assets/scene.schema.json
# The ball classification task of the paper's Experiment 2 (Sec. VI-B, Figs. 9-12).
# Two red and two pink balls lie on the table, each half of the workspace (split at y = 0)
# holding one of each; the task is done when each half holds balls of one colour. Every
# ball has the same conservative initial safety sphere r0 = 0.05 m: the safety layer is
# never told which ball the operator means to pick (roles are for judging the run only).
#
# The operator plans its path from where the balls are (leader.kind: pick_and_place), so a
# layout moved with --set or a sweep's jitter gets an operator that aims at it. It does what
# the paper's operator does (Fig. 10): above red1, descend into it and hold (its boundary
# shrinks), close, lift, carry it low over pink1 (crossing pink1's boundary for under 0.5 s,
# so it never shrinks) into y > 0, put it down, open; then pink2 over red2 into y < 0.
# `python -m sandbox reproduce exp2` runs it with IA-ACBF and with classical CBF at
# r0 = 0.05 m and 0.02 m.
#
# `python -m sandbox serve` opens this scene by default with the gizmo as the leader.
version: 1
name: ball-classification
description: Sort two red and two pink balls into one colour per half.
robot: panda
rate_hz: 500
duration_s: 20.5

safety:
  method: ia-acbf
  framework: proxy

leader:
  kind: pick_and_place           # plans its path from where the balls are (sandbox/leader/planner.py)
  moves:
    - {ball: red1, over: pink1}
    - {ball: pink2, over: red2}

objects:
  - {name: red1, shape: sphere, radius: 0.025, position: [0.42, -0.15, 0.025], color: red,
     role: object, boundary_radius: 0.05, mass: 0.05}
  - {name: pink1, shape: sphere, radius: 0.028, position: [0.42, -0.05, 0.028], color: hotpink,
     role: obstacle, boundary_radius: 0.05, mass: 0.05}
  - {name: pink2, shape: sphere, radius: 0.022, position: [0.58, 0.14, 0.022], color: hotpink,
     role: object, boundary_radius: 0.05, mass: 0.05}
  - {name: red2, shape: sphere, radius: 0.03, position: [0.58, 0.04, 0.03], color: red,
     role: obstacle, boundary_radius: 0.05, mass: 0.05}

task: {kind: sort_halves, axis: y, split: 0.0}
