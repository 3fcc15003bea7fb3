# T(R,O) for the Allegro hand: the LEAP + Allegro model (tro_leap_allegro_cpu, 30 epochs, which saw ~1,940
# Allegro grasps) fine-tuned on the whole Allegro train split (3,035 grasps) alone, with the weight
# average. The denoiser is hand-agnostic (a hand enters as its links' point clouds), so the weights carry
# over. Resume: deploy train grasp --config data/checkpoints/tro_allegro_cpu_wip/train.yaml
dataset: data/grasps
hands: [allegro]
preset: cpu
init_from: data/checkpoints/tro_leap_allegro_cpu_wip/last.safetensors
epochs: 24
batch_size: 32
learning_rate: 0.0005
lr_decay: 0.5
lr_decay_every: 8
ema_decay: 0.995
points: 512
partial_fraction: 0.5
point_jitter: 0.002
seed: 0
validate_every: 4
validation_objects: 20
out: data/checkpoints/tro_allegro_cpu_wip
