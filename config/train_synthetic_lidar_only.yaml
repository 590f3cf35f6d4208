# `epmf train --config config/train_synthetic_lidar_only.yaml`: the uni-modal baseline (EPMF `small`'s LiDAR
# stream without camera or fusion blocks; focal + Lovasz only) on the same simulator data and schedule as
# config/train_synthetic.yaml, so the two runs compare like the paper's LiDAR-only row. Paths are relative
# to this file. Make the data first (from the repository root):
#   epmf sim dataset --out data/synthetic --sequence 00 --frames 600 --seed 0
#   epmf sim dataset --out data/synthetic --sequence 01 --frames 100 --seed 1
rig: synthetic.yaml
model: lidar_only
preset: small
data:
  train: {root: ../data/synthetic, sequences: ["00"]}
  val: {root: ../data/synthetic, sequences: ["01"]}
epochs: 15
# A guard for the 90-minute budget: side by side, EPMF took 70 and LiDAR-only 46 minutes (models/README.md).
time_limit_minutes: 88
batch_size: 2
crop: [256, 640]   # half the rig's CAC window, as for the fusion model
lr: 0.005          # Adam
weight_decay: 1.0e-5
# No dropout: with 15 epochs of 600 frames the net underfits (trial runs: dropout 0.2 cost 5 mIoU points).
dropout: 0.0
warmup_epochs: 0.2
workers: 1
threads: 1         # `make models` trains both models side by side, one core each
seed: 0
out: ../runs/synthetic_lidar_only_small
trained_on: "epmf sim dataset, config/synthetic.yaml rig, sequence 00 (600 frames)"
loss: {focal_gamma: 2.0, lovasz: 1.0, learned_weights: true}
augment: {flip: true, scale: [1.0, 1.1], jitter: [0.2, 0.2, 0.2], rotation: 5.0}
