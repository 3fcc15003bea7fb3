# The shipped Allegro model (robust-trained, sha256 21e744db...) trained on with the physics term beside
# Eq. 15 that lifted the LEAP model alone (tro_leap_penetration_cpu.yaml): the object points inside the hand
# at the denoised estimate of the link poses (`penetration_weight`; tro_model.py, PhysicsTerm).
# This variant: the term at t < 100 only, where the estimate is one grasp rather than the mean of the grasps the
# object allows (tro_allegro_penetration_m45_cpu.yaml, the term at every step, backed the fingers off: torque balance
# 89.6 -> 61.3 %), half of each batch drawn there; the 4.5 mm margin the data leave alone (bench/training_depth.py).
# Run and resume: deploy train grasp --config configs/models/tro_allegro_penetration_low_cpu.yaml
dataset: data/grasps
hands: [allegro]
preset: cpu
init_from: data/checkpoints/tro_allegro_robust_cpu_wip/best.safetensors  # 21e744db..., shipped 2026-12-24
robust_only: true
penetration_weight: 10.0
penetration_margin: 0.0045
physics_below: 100
low_noise_share: 0.5
low_noise_below: 100
epochs: 12
batch_size: 32
learning_rate: 0.000125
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
out: data/checkpoints/tro_allegro_penetration_low_cpu_wip
