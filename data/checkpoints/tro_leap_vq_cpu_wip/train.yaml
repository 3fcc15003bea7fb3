# The LEAP run on frozen VQ-VAE tokens in progress, from configs/models/tro_leap_vq_cpu.yaml (resume: deploy train grasp --config data/checkpoints/tro_leap_vq_cpu_wip/train.yaml).
dataset: data/grasps
hands: [leap]
preset: cpu
patch_vqvae: data/checkpoints/patch_vqvae/last.safetensors
epochs: 80
batch_size: 32
learning_rate: 0.001
lr_decay: 0.5
lr_decay_every: 20
points: 512
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
validate_every: 10
out: data/checkpoints/tro_leap_vq_cpu_wip
