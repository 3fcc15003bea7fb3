# T(R,O) on LEAP grasps reading the frozen, pretrained patch VQ-VAE's tokens (the paper's object encoder;
# configs/models/patch_vqvae.yaml pretrains it), otherwise the shipped end-to-end model's data and
# schedule: the two make the paper's ablation (deploy train grasp --config ...).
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
out: runs/tro_leap_vq_cpu
