# DGTR (the second seed paper) for the LEAP hand on the project's dataset, trained with DSMT on a 2-core CPU:
#   deploy train dgtr --config configs/models/dgtr_leap_cpu.yaml     (resumes from `out`)
# The paper's stages on DexGraspNet are T0/T1/T2 = 15/5/5 epochs over 1.3 M grasps; here an epoch is
# steps_per_epoch batches of objects_per_batch objects, each with its 16 most spread grasps as targets.
# The stage ends land beside the run (dmt.safetensors, smw.safetensors): the ablation without static
# matching (dgtr_leap_cpu_no_static.yaml) starts from this run's DMT end.
dataset: data/grasps
hand: leap
preset: cpu
out: data/checkpoints/dgtr_leap_cpu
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
