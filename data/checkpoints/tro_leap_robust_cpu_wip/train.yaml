# The LEAP model shipped until 2026-12-24 (sha256 884c0625...) trained on with the train grasps that
# pass the twin's robust verdict only (`robust_only`; labels: deploy data robust --hand leap --split train):
# about half of the harness-valid grasps fail under 3 mm / 3 deg, a changed friction or mass, and a model
# learns the marginal grasps it is shown. The weight-average run's schedule (tro_leap_ema_cpu.yaml).
# Run and resume: deploy train grasp --config configs/models/tro_leap_robust_cpu.yaml (every train shard labelled first)
dataset: data/grasps
hands: [leap]
preset: cpu
init_from: data/checkpoints/tro_leap_ema_cpu_wip/best.safetensors  # 884c0625..., shipped until 2026-12-24 (this run's weights replaced it)
robust_only: true
epochs: 24
batch_size: 32
learning_rate: 0.00025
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
out: data/checkpoints/tro_leap_robust_cpu_wip
