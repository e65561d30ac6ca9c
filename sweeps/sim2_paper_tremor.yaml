# The paper's layout of Simulation 2 (scenes/sim2_paper.yaml: its boxes, spheres and line, a
# tool-point robot) under a shaking hand: both boxes moved uniformly by up to 3 mm in x and y,
# 9-Hz tremor of 0 to 1.5 mm RMS per axis, IA-ACBF with the paper's events (`none`) and with
# the default detection (`lowpass-hysteresis`). 2 x 4 x 25 = 200 runs, about 15 s on 2 cores.
#   python -m sandbox sweep sweeps/sim2_paper_tremor.yaml
# Results and what they mean: docs/sweeps.md.
version: 1
name: sim2-paper-tremor
scene: ../scenes/sim2_paper.yaml
runs: 25
seed: 3
grid:
  safety.intention_filter: [none, lowpass-hysteresis]
  leader.operator.tremor_mm: [0.0, 0.5, 1.0, 1.5]
random:
  objects.o1.position: {jitter: [0.003, 0.003, 0.0]}
  objects.o2.position: {jitter: [0.003, 0.003, 0.0]}
