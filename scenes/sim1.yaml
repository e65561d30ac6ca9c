# yaml-language-server: $schema=../assets/scene.schema.json
# Simulation 1 of the paper: robustness of the virtual proxy on a 2-D double integrator.
#
# The robot goes from the start (0, 0) to the goal (1.4, 1.2) along a straight reference
# traversed in 4 s (0.46 m/s), then held. Two circular obstacles sit on that line, so the
# barrier has to steer around both; their safety boundaries are the obstacles themselves
# (eq. 24: h = (x_dot - x_c_dot) + (x - x_c) - r with r the obstacle radius).
#
# This file is the uncertain plant of Table I (mass error 1 kg, f_ext = 1.5 sin t) behind
# the proxy framework (case 3). `python -m sandbox reproduce sim1` runs all three cases
# from it with --set overrides:
#   case 1: classical CBF, no uncertainty  (safety.framework=direct, follower.mass_error=0,
#           follower.disturbance.amplitude=0) -- the baseline trajectory
#   case 2: classical CBF under the uncertainty  (safety.framework=direct)
#   case 3: hierarchical framework, proxy m_p = 1  (this file as it is)
version: 1
name: sim1
description: 2-D double integrator between two circular obstacles (paper Simulation 1).
robot: point2d
rate_hz: 500
duration_s: 8.0

safety:
  physical_barriers: false       # the paper's layer alone, as the paper's study (docs/studies.md)
  method: cbf
  framework: proxy
  proxy_mass: 1.0

follower:
  mass_error: 1.0
  disturbance: {amplitude: 1.5, omega: 1.0}

leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.0, 0.0, 0.0]}
    - {t: 4.0, p: [1.4, 1.2, 0.0]}

objects:
  - name: o1
    shape: sphere
    radius: 0.12
    position: [0.5, 0.35, 0.0]
    color: firebrick
    role: obstacle
    boundary_radius: 0.12
  - name: o2
    shape: sphere
    radius: 0.10
    position: [1.0, 0.9, 0.0]
    color: firebrick
    role: obstacle
    boundary_radius: 0.10

task:
  kind: reach_goal
  goal: [1.4, 1.2, 0.0]
  tolerance: 0.01
