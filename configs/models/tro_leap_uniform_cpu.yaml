# The control of tro_leap_lownoise_cpu.yaml: the same start (the shipped tro_leap.safetensors, 52c6dc94...),
# schedule and validation with the paper's uniform timestep draw, so the two runs' difference is the draw.
# Run and resume: deploy train grasp --config configs/models/tro_leap_uniform_cpu.yaml
dataset: data/grasps
hands: [leap]
preset: cpu
init_from: data/checkpoints/tro_leap_robust_cpu_wip/best.safetensors  # 52c6dc94..., tro_leap.safetensors since 2026-12-24
robust_only: true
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
out: data/checkpoints/tro_leap_uniform_cpu_wip
