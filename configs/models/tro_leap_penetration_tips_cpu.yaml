# The shipped LEAP model (robust-trained, sha256 52c6dc94...) trained on with a physics term beside Eq. 15:
# the object points inside the hand at the denoised estimate of the link poses (`penetration_weight`;
# planner/grasp_models/tro_model.py, PhysicsTerm). The model alone fails mostly by reaching 5 mm or more
# into the object (45 % of its test grasps); Eq. 15 does not see millimetres, this term does.
# This variant: as tro_leap_penetration_m45_cpu.yaml (4.5 mm margin), the fingertips exempt: their few millimetres
# into the object are the squeeze; over the whole hand the term removed the thumb's and the palm's penetration and
# the grasps held less (pipeline 45 of 50, shipped 49; bench/penetration_links.py: the thumb tip deepest in 16 of the
# shipped weights' 120 failing grasps, in 1 of the 4.5 mm weights' 63).
# Run and resume: deploy train grasp --config configs/models/tro_leap_penetration_tips_cpu.yaml
dataset: data/grasps
hands: [leap]
preset: cpu
init_from: data/checkpoints/tro_leap_robust_cpu_wip/best.safetensors  # 52c6dc94..., shipped 2026-12-24
robust_only: true
penetration_weight: 10.0
penetration_margin: 0.0045
penetration_exempt: [fingertip, fingertip_2, fingertip_3, thumb_fingertip]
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
out: data/checkpoints/tro_leap_penetration_tips_cpu_wip
