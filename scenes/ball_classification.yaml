# The ball classification task of the paper's Experiment 2 (Sec. VI-B, Figs. 9-12).
# Two red and two pink balls lie on the table, each half of the workspace (split at y = 0)
# holding one of each; the task is done when each half holds balls of one colour. Every
# ball has the same conservative initial safety sphere r0 = 0.05 m: the safety layer is
# never told which ball the operator means to pick (roles are for judging the run only).
#
# `python -m sandbox serve` opens this scene by default with the gizmo as the leader.
# The scripted operator of the headless study is still to come; for now the scripted
# leader only holds the start pose above the table.
version: 1
name: ball-classification
description: Sort two red and two pink balls into one colour per half (paper Experiment 2).
robot: panda
rate_hz: 500
duration_s: 30.0

safety:
  method: ia-acbf
  framework: proxy

leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.45, 0.0, 0.25]}

objects:
  - {name: red1, shape: sphere, radius: 0.025, position: [0.45, -0.12, 0.025], color: red,
     role: object, boundary_radius: 0.05, mass: 0.05}
  - {name: pink1, shape: sphere, radius: 0.028, position: [0.56, -0.07, 0.028], color: hotpink,
     role: obstacle, boundary_radius: 0.05, mass: 0.05}
  - {name: pink2, shape: sphere, radius: 0.022, position: [0.43, 0.10, 0.022], color: hotpink,
     role: object, boundary_radius: 0.05, mass: 0.05}
  - {name: red2, shape: sphere, radius: 0.03, position: [0.57, 0.14, 0.03], color: red,
     role: obstacle, boundary_radius: 0.05, mass: 0.05}

task: {kind: sort_halves, axis: y, split: 0.0}
