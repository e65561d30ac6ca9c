version: 1
name: short-record
robot: panda
duration_s: 0.3
leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.45, -0.05, 0.25]}
    - {t: 0.3, p: [0.45, 0.0, 0.22]}
objects:
  - {name: b1, shape: sphere, radius: 0.02, position: [0.5, 0.1, 0.02], boundary_radius: 0.05}
