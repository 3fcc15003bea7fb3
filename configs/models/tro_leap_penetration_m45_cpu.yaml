# The shipped LEAP model (robust-trained, sha256 52c6dc94...) trained on with a physics term beside Eq. 15:
# the object points inside the hand at the denoised estimate of the link poses (`penetration_weight`;
# planner/grasp_models/tro_model.py, PhysicsTerm). The model alone fails mostly by reaching 5 mm or more
# into the object (45 % of its test grasps); Eq. 15 does not see millimetres, this term does.
# This variant leaves 4.5 mm unpunished (2 mm in tro_leap_penetration_cpu.yaml, 3.5 mm in _m35): the data grasps
# themselves reach past 2 mm into their batch clouds in 52 % of cases, past 3.5 mm in 14 %, past 4.5 mm in 4 %
# (20 train batches of 32, partial views and point jitter as trained), so a lower margin contradicts Eq. 15 at the
# data; at 4.5 mm the term punishes only what the harness fails (5 mm).
# Run and resume: deploy train grasp --config configs/models/tro_leap_penetration_m45_cpu.yaml
dataset: data/grasps
hands: [leap]
preset: cpu
init_from: data/checkpoints/tro_leap_robust_cpu_wip/best.safetensors  # 52c6dc94..., shipped 2026-12-24
robust_only: true
penetration_weight: 10.0
penetration_margin: 0.0045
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
out: data/checkpoints/tro_leap_penetration_m45_cpu_wip
