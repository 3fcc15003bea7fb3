# The DSMT ablation of the paper's Table 4 ("w/o Static"): DGTR without static matching; the shipped model. It begins at the end of the
# recipe run's dynamic stage (dgtr_leap_cpu.yaml, the same DMT) and trains SMW and SMPT with Hungarian
# matching every step, the matching instability logged throughout:
#   deploy train dgtr --config configs/models/dgtr_leap_cpu_no_static.yaml   (once the recipe run has passed epoch 15)
dataset: data/grasps
hand: leap
preset: cpu
out: data/checkpoints/dgtr_leap_cpu_no_static
start_from: data/checkpoints/dgtr_leap_cpu/dmt.safetensors
static_matching: false
targets: 16
objects_per_batch: 8
dynamic_epochs: 15
warmup_epochs: 5
penetration_epochs: 5
steps_per_epoch: 100
penetration_weight: 50.0
distance_weight: 10.0
lr: 3.0e-4
partial_fraction: 0.5
seed: 0
