# The shipped Allegro model (robust-trained, sha256 21e744db...) trained on with both physics terms beside
# Eq. 15 (tro_model.py, PhysicsTerm), as the LEAP recipe tro_leap_physics_cpu.yaml: penetration past 2 mm and
# the palmar points that touch the object in the batch's grasp held near it. The penetration term alone
# (tro_allegro_penetration_cpu.yaml) lifted the model alone from 43.8 to 70.0 % on the harness but its
# robust verdict with AB-TTA fell from 63.7 to 54.2 %: this run keeps the epoch the robust verdict passes most.
# Stopped after epoch 5 (2026-12-24): at epoch 3 validation alone 51.3 %, robust verdict 25.6 %, penetration
# 3.6 mm (the penetration term alone: 63.4 %, 0.5 mm at epoch 3), and the LEAP run with the same terms lifted
# 42 of 50 in the twin pipeline (shipped 48); log: data/checkpoints/tro_allegro_physics_cpu_wip/log.csv.
# Run and resume: deploy train grasp --config configs/models/tro_allegro_physics_cpu.yaml
dataset: data/grasps
hands: [allegro]
preset: cpu
init_from: data/checkpoints/tro_allegro_robust_cpu_wip/best.safetensors  # 21e744db..., shipped 2026-12-24
robust_only: true
penetration_weight: 10.0
contact_weight: 2.5
epochs: 24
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
validation_robust_trials: 4
validation_workers: 2
out: data/checkpoints/tro_allegro_physics_cpu_wip
