# The ball classification task (scenes/ball_classification.yaml, the paper's Experiment 2)
# under a shaking hand: IA-ACBF against classical CBF with the paper's two fixed boundaries
# (r0 = 0.05 m, too large to pick a ball; r0 = 0.02 m, too small to keep off an obstacle),
# band-limited tremor of 0 to 5 mm RMS per axis at 9 Hz, every ball jittered by up to 1 cm.
# 2 methods x 2 radii x 5 tremor levels x 10 runs = 200 runs (about 3 minutes on 2 cores).
#   python -m sandbox sweep sweeps/tremor_ball_task.yaml
# Results and what they mean: docs/sweeps.md.
version: 1
name: tremor-ball-task
scene: ../scenes/ball_classification.yaml
runs: 10
seed: 1
grid:
  safety.method: [ia-acbf, cbf]
  objects.*.boundary_radius: [0.05, 0.02]
  leader.operator.tremor_mm: [0.0, 1.0, 2.0, 3.0, 5.0]
random:
  objects.red1.position: {jitter: [0.01, 0.01, 0.0]}
  objects.pink1.position: {jitter: [0.01, 0.01, 0.0]}
  objects.pink2.position: {jitter: [0.01, 0.01, 0.0]}
  objects.red2.position: {jitter: [0.01, 0.01, 0.0]}
