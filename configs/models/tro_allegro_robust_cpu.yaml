# The Allegro model shipped until 2026-12-24 (sha256 3f441a87...) trained on with the Allegro train
# grasps that pass the twin's robust verdict only (`robust_only`; labels: deploy data robust --hand allegro
# --split train): the recipe that lifted LEAP's closed-loop grasps and pipeline (tro_leap_robust_cpu.yaml),
# its 15 epochs. Run and resume: deploy train grasp --config configs/models/tro_allegro_robust_cpu.yaml
dataset: data/grasps
hands: [allegro]
preset: cpu
init_from: data/checkpoints/tro_allegro_cpu_wip/best.safetensors  # 3f441a87..., shipped until 2026-12-24 (this run's weights replaced it)
robust_only: true
epochs: 15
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
out: data/checkpoints/tro_allegro_robust_cpu_wip
