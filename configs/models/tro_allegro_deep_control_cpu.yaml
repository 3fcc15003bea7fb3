# The control of tro_allegro_deep_cpu.yaml: the shipped Allegro model (sha256 21e744db...) trained on at its own
# depth (`preset: cpu`, 4 graph layers) with the deep run's recipe and schedule, so the two differ by the added depth only.
# Run and resume: deploy train grasp --config configs/models/tro_allegro_deep_control_cpu.yaml
dataset: data/grasps
hands: [allegro]
preset: cpu
init_from: data/checkpoints/tro_allegro_robust_cpu_wip/best.safetensors  # 21e744db..., shipped 2026-12-24
robust_only: true
epochs: 24
batch_size: 32
learning_rate: 0.00025
lr_decay: 0.5
lr_decay_every: 6
ema_decay: 0.995
points: 512
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
validate_every: 3
validation_objects: 20
validation_seeds: 2
out: data/checkpoints/tro_allegro_deep_control_cpu_wip
