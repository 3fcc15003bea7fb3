# The shipped Allegro model (robust-trained, sha256 21e744db...) grown to the paper's depth, as the LEAP run
# (tro_leap_deep_cpu.yaml): 6 graph layers at the cpu width (`preset: cpu_deep`), the two added layers starting as
# zero residuals; the shipped recipe (Eq. 15 alone, the robust train grasps, the robust run's schedule) for 24 epochs.
# Run and resume: deploy train grasp --config configs/models/tro_allegro_deep_cpu.yaml
dataset: data/grasps
hands: [allegro]
preset: cpu_deep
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
out: data/checkpoints/tro_allegro_deep_cpu_wip
