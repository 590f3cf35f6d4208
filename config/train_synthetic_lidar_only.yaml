# `epmf train --config config/train_synthetic_lidar_only.yaml`: the uni-modal baseline (EPMF `small`'s LiDAR
# stream without camera or fusion blocks; focal + Lovasz only) on the same simulator data and schedule as
# config/train_synthetic.yaml, so the two runs compare like the paper's LiDAR-only row. Paths are relative
# to this file. Make the data first (from the repository root):
#   epmf sim dataset --out data/synthetic_rare --sequence 00 --frames 600 --seed 0 --rare 3
#   epmf sim dataset --out data/synthetic_rare --sequence 01 --frames 100 --seed 1 --rare 3
rig: synthetic.yaml
model: lidar_only
preset: small
data:
  train: {root: ../data/synthetic_rare, sequences: ["00"]}
  val: {root: ../data/synthetic_rare, sequences: ["01"]}
# The same 24 epochs of one cosine as config/train_synthetic.yaml: side by side (one core each) about 2.8
# minutes an epoch here.
epochs: 24
time_limit_minutes: 125
# Frames holding a class seen in under 30 % of the frames are drawn up to sqrt(0.3 / f) times as often.
sampling: {kind: class_aware, threshold: 0.3, power: 0.5, min_points: 10}
batch_size: 2
crop: [256, 640]   # half the rig's CAC window, as for the fusion model
lr: 0.005          # Adam
weight_decay: 1.0e-5
# No dropout: a trial at 15 epochs of 600 frames underfitted, and dropout 0.2 cost 5 mIoU points there.
dropout: 0.0
warmup_epochs: 0.2
workers: 1
threads: 1         # `make models` trains both models side by side, one core each
seed: 0
out: ../runs/synthetic_lidar_only_small
trained_on: "epmf sim dataset --rare 3, config/synthetic.yaml rig, sequence 00 (600 frames)"
loss: {focal_gamma: 2.0, lovasz: 1.0, learned_weights: true}
augment: {flip: true, scale: [1.0, 1.1], jitter: [0.2, 0.2, 0.2], rotation: 5.0}
