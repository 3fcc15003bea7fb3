# DGTR for the LEAP hand, the longer run issue 20 asks for: the shipped recipe (dgtr_leap_cpu.yaml) with
# three times the dynamic-matching stage and twice the others (7,000 steps; the shipped model's 2,500 left
# every grasp too deep in the object). One CPU thread, ~7 h, resumable across sessions:
#   deploy train dgtr --config configs/models/dgtr_leap_cpu_long.yaml     (resumes from `out`)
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
lr: 3.0e-4
partial_fraction: 0.5
seed: 0
