# The shipped LEAP model (tro_leap.safetensors, sha256 52c6dc94...) trained on with half of each batch noised to
# a low step (t < 200, `low_noise_share`): the model alone fails mostly by penetration (5 mm mean on the test
# objects, 13 % success on train objects: it underfits, it does not memorise), and DDIM's last steps, which
# place the fingers to the millimetre, get one uniform draw in ten. The control with the uniform draw:
# tro_leap_uniform_cpu.yaml (same start, schedule and validation).
# Result, 2026-12-25: within noise of the control (validation 34.1 vs 35.0 % at epoch 12; 35.6 vs 34.5 % on four
# seeds, the shipped weights 39.2 %), not shipped; docs/benchmarks.md,
# "The low-noise steps in training".
# Run and resume: deploy train grasp --config configs/models/tro_leap_lownoise_cpu.yaml
dataset: data/grasps
hands: [leap]
preset: cpu
init_from: data/checkpoints/tro_leap_robust_cpu_wip/best.safetensors  # 52c6dc94..., tro_leap.safetensors since 2026-12-24
robust_only: true
low_noise_share: 0.5
low_noise_below: 200
epochs: 12
batch_size: 32
learning_rate: 0.000125
lr_decay: 0.5
lr_decay_every: 6
ema_decay: 0.999
points: 512
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
validate_every: 3
validation_objects: 20
validation_seeds: 2
out: data/checkpoints/tro_leap_lownoise_cpu_wip
