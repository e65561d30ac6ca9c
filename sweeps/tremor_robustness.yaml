# Tremor robustness of the intention detection (docs/sweeps.md, "Tremor robustness").
# The ball task of the paper's Experiment 2 with its scripted operator, every ball moved by
# up to 1 cm in x and y, and 9-Hz tremor of 0 to 3 mm RMS per axis added to the reference:
# the paper's events (`none`) against `lowpass-hysteresis` (docs/safety.md).
#
#     python -m sandbox sweep sweeps/tremor_robustness.yaml --workers 2
version: 1
name: tremor-robustness
scene: ../scenes/ball_classification.yaml
runs: 75
seed: 7
grid:
  safety.intention_filter: [none, lowpass-hysteresis]
  leader.operator.tremor_mm: [0.0, 1.0, 2.0, 3.0]
random:
  objects.red1.position: {jitter: [0.01, 0.01, 0.0]}
  objects.pink1.position: {jitter: [0.01, 0.01, 0.0]}
  objects.pink2.position: {jitter: [0.01, 0.01, 0.0]}
  objects.red2.position: {jitter: [0.01, 0.01, 0.0]}
