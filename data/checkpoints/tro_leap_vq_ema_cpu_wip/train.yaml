# The VQ-token candidate trained on with the weight average (planner/grasp_models/ema.py): started from
# tro_leap_vq_cpu at epoch 40 (its best validation, 41 % alone; its raw weights had fallen to 6 % by epoch
# 50 while the loss still fell), at that epoch's learning rate, validated on twice the objects so that a
# best epoch can be picked (best.safetensors). Resume: deploy train grasp --config data/checkpoints/tro_leap_vq_ema_cpu_wip/train.yaml
dataset: data/grasps
hands: [leap]
preset: cpu
patch_vqvae: data/checkpoints/patch_vqvae/last.safetensors
init_from: data/checkpoints/tro_leap_vq_cpu_e40.safetensors
epochs: 30
batch_size: 32
learning_rate: 0.00025
lr_decay: 0.5
lr_decay_every: 10
ema_decay: 0.999
points: 512
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
validate_every: 3
validation_objects: 20
out: data/checkpoints/tro_leap_vq_ema_cpu_wip
