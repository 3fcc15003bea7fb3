# The shipped LEAP model (robust-trained, sha256 52c6dc94...) grown to the paper's depth: 6 graph layers at the
# cpu width (`preset: cpu_deep`; planner/grasp_models/tro_denoiser.py, grown_state: the two added layers and the
# trained last layer's new edge update start as zero residuals, so the grown model starts as the shipped one).
# The model alone is no better on its train objects than on unseen ones (docs/benchmarks.md, "The low-noise steps
# in training"): short of fitting, so this run adds capacity and keeps the shipped recipe (Eq. 15 alone, the robust
# train grasps, the robust run's schedule).
# Run and resume: deploy train grasp --config configs/models/tro_leap_deep_cpu.yaml
dataset: data/grasps
hands: [leap]
preset: cpu_deep
init_from: data/checkpoints/tro_leap_robust_cpu_wip/best.safetensors  # 52c6dc94..., shipped 2026-12-24
robust_only: true
epochs: 24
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
validation_seeds: 2
out: data/checkpoints/tro_leap_deep_cpu_wip
