# DGTR for the LEAP hand, the longer run issue 20 asked for (finished 2026-12-24, not shipped: on the validation
# objects 56.9 / 71.2 / 85.0 % alone / + AB-TTA / DGTR* against the shipped recipe's 53.4 / 94.4 / 100 %): the recipe (dgtr_leap_cpu.yaml) with
# three times the dynamic-matching stage and twice the others (7,000 steps; at the shipped model's 2,500 the
# regression loss was still falling). One CPU thread, 1.5-3 h for its 55 epochs, resumable across sessions:
#   deploy train dgtr --config configs/models/dgtr_leap_cpu_long.yaml     (resumes from `out`)
# Its first 15 epochs are the recipe run's (the same data, seed and constant learning rate), so it begins at
# that run's DMT end. Hungarian matching in every stage, as the shipped model (chosen over static matching on
# the validation objects: 94.4 % against 70.3 % with AB-TTA).
dataset: data/grasps
hand: leap
preset: cpu
out: data/checkpoints/dgtr_leap_cpu_long
targets: 16
objects_per_batch: 8
dynamic_epochs: 45
warmup_epochs: 10
penetration_epochs: 15
steps_per_epoch: 100
penetration_weight: 50.0
distance_weight: 10.0
start_from: data/checkpoints/dgtr_leap_cpu/dmt.safetensors
static_matching: false
lr: 3.0e-4
partial_fraction: 0.5
seed: 0
