# T(R,O) on LEAP grasps, cpu preset: the run in progress (resume: deploy train grasp --config data/checkpoints/tro_leap_cpu_wip/train.yaml).
dataset: data/grasps
hands: [leap]
preset: cpu
epochs: 80
batch_size: 32
learning_rate: 0.001
lr_decay: 0.5
lr_decay_every: 20
points: 512
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
out: data/checkpoints/tro_leap_cpu_wip
