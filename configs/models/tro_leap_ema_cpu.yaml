# The shipped LEAP model (tro_leap.safetensors: stage 1 + the 30-epoch fine-tune) trained on with the weight
# average (planner/grasp_models/ema.py), as the Allegro model was (whose model-alone test success went to
# 40 % that way, the LEAP model's is 11 %): the whole LEAP train split, the fine-tune's last learning rate.
# Resume: deploy train grasp --config data/checkpoints/tro_leap_ema_cpu_wip/train.yaml
# Its best epoch is the shipped tro_leap.safetensors since 2026-12-18; the weights it started from (sha256
# fde212ee...) are that file at commit 3e94901: `git show 3e94901:planner/grasp_models/checkpoints/tro_leap.safetensors`.
dataset: data/grasps
hands: [leap]
preset: cpu
init_from: planner/grasp_models/checkpoints/tro_leap.safetensors
epochs: 15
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
out: data/checkpoints/tro_leap_ema_cpu_wip
