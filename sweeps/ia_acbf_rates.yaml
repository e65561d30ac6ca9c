# Simulation 2's crowded boxes (scenes/sim2_crowded.yaml), jittered by up to 5 mm, over the
# IA-ACBF rates that decide how fast a boundary gives way: the confidence growth rate r
# (eq. 18) and the threshold c2 at which Delta h starts to grow (eq. 20), with and without a
# shaking hand. Where does the boundary still adapt (the goal is reached through the gap), and
# where does it give way so readily that the robot meets a box (collisions)?
# 3 x 3 x 3 configurations x 8 runs = 216 runs (about 2 minutes on 2 cores).
#   python -m sandbox sweep sweeps/ia_acbf_rates.yaml
# Results and what they mean: docs/sweeps.md.
version: 1
name: ia-acbf-rates
scene: ../scenes/sim2_crowded.yaml
runs: 8
seed: 2
grid:
  safety.growth_rate: [2.5, 5.0, 10.0]
  safety.c2: [0.8, 0.9, 0.95]
  leader.operator.tremor_mm: [0.0, 1.0, 2.0]
random:
  objects.o1.position: {jitter: [0.005, 0.005, 0.0]}
  objects.o2.position: {jitter: [0.005, 0.005, 0.0]}
