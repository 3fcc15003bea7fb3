# The LEAP + Allegro run in progress, from configs/models/tro_leap_allegro_cpu.yaml (resume: deploy train grasp --config data/checkpoints/tro_leap_allegro_cpu_wip/train.yaml).
dataset: data/grasps
hands: [leap, allegro]
preset: cpu
init_from: planner/grasp_models/checkpoints/tro_leap.safetensors
epochs: 30
batch_size: 32
learning_rate: 0.0005
lr_decay: 0.5
lr_decay_every: 12
points: 512
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
validate_every: 10
out: data/checkpoints/tro_leap_allegro_cpu_wip
