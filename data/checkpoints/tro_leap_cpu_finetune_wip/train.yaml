# Second stage of the shipped LEAP model: the first (tro_leap_cpu.yaml, stopped at epoch 71) saw at most
# 5,165 grasps; this continues from it on the whole LEAP dataset (>= 10,000 train grasps) at half the
# learning rate (deploy train grasp --config ...).
dataset: data/grasps
hands: [leap]
preset: cpu
init_from: planner/grasp_models/checkpoints/tro_leap.safetensors
epochs: 30
batch_size: 32
learning_rate: 0.0005
lr_decay: 0.5
lr_decay_every: 10
points: 512
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
validate_every: 10
out: data/checkpoints/tro_leap_cpu_finetune_wip
