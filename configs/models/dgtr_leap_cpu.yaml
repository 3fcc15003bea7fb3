# DGTR (the second seed paper) for the LEAP hand on the project's dataset, trained with DSMT on a 2-core CPU:
#   deploy train dgtr --config configs/models/dgtr_leap_cpu.yaml     (resumes from `out`)
# The paper's stages on DexGraspNet are T0/T1/T2 = 15/5/5 epochs over 1.3 M grasps; here an epoch is
# steps_per_epoch batches of objects_per_batch objects, each with its 16 most spread grasps as targets.
dataset: data/grasps
hand: leap
preset: cpu
out: data/checkpoints/dgtr_leap_cpu_wip
targets: 16
objects_per_batch: 8
dynamic_epochs: 15
warmup_epochs: 5
penetration_epochs: 5
steps_per_epoch: 100
lr: 1.0e-4
partial_fraction: 0.5
seed: 0
