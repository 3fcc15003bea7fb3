# Pretraining the patch VQ-VAE (T(R,O)'s frozen object tokens) on the train objects, whole and single-view
# (deploy train patches --config configs/models/patch_vqvae.yaml).
split: train
epochs: 30
batches_per_epoch: 50
batch_size: 16
learning_rate: 0.001
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
out: data/checkpoints/patch_vqvae
