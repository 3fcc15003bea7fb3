# The shipped LEAP model (robust-trained, sha256 52c6dc94...) trained on with both physics terms beside Eq. 15
# (planner/grasp_models/tro_model.py, PhysicsTerm) at the denoised estimate: penetration past 2 mm, and the
# distance of the palmar points that touch the object in the batch's grasp. The penetration term alone
# (tro_leap_penetration_cpu.yaml) lifted the model alone from 42.5 to 81.7 % on the harness but backed the
# fingers off their contacts, and the twin pipeline fell from 48 to 43 of 50; the contact term holds them.
# contact_weight 10, the first try: 42.2 % at epoch 3 (validation, the model alone), penetration 5.6 mm: the contact
# term outweighed the penetration term (stopped at epoch 4; data/checkpoints/tro_leap_physics_c10_cpu_wip/log.csv).
# Stopped after epoch 9 (2026-12-24): validation alone 80.6 / 75.6 / 67.5 % at epochs 3 / 6 / 9, penetration
# 3.2 / 3.2 / 3.9 mm - the contact term pulls the fingers back in as training goes on; the best (epoch 3,
# sha256 5d146725...) lifted 42 of 50 in the twin pipeline against the shipped weights' 48
# (bench/results/pipeline_5d146725.json). The log runs to epoch 9; the trainer state kept is epoch 3's.
# Run and resume: deploy train grasp --config configs/models/tro_leap_physics_cpu.yaml
dataset: data/grasps
hands: [leap]
preset: cpu
init_from: data/checkpoints/tro_leap_robust_cpu_wip/best.safetensors  # 52c6dc94..., shipped 2026-12-24
robust_only: true
penetration_weight: 10.0
contact_weight: 2.5
epochs: 12
batch_size: 32
learning_rate: 0.000125
lr_decay: 0.5
lr_decay_every: 4
ema_decay: 0.999
points: 512
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
validate_every: 3
validation_objects: 20
validation_seeds: 2
out: data/checkpoints/tro_leap_physics_cpu_wip
