# T(R,O) on LEAP grasps, sized for training on 2 CPU cores (deploy train grasp --config ...).
dataset: data/grasps
hands: [leap]
preset: cpu
epochs: 100
batch_size: 32
learning_rate: 0.001
lr_decay: 0.5
lr_decay_every: 30
points: 512
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
out: runs/tro_leap_cpu
