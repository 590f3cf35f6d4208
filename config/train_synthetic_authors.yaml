# `epmf train --config config/train_synthetic_authors.yaml`: a candidate for the next default model (issue 16),
# not a shipped one: side by side with another training it reached 52.7 % validation mIoU in 15 epochs (99 min)
# against the shipped recipe's 60.3 % in 122 min (models/README.md, "What each lever was worth").
# EPMF `small` on the same simulator data as config/train_synthetic.yaml with the authors' training recipe
# (nn/train.py, nn/losses.py: their perception-aware loss over every pixel, nothing detached, uncertainty
# weights L / (2 s^2) + log(1 + s^2) from s = 1/6, focal p clamped at 1e-6, class weights eps 1e-8, AdamW,
# Dropout2d in the camera stream at the preset's 0.2), warm restarts and class-aware frame sampling. Paths
# are relative to this file. Rare-class data first (from the repository root; models/README.md, "Levers"):
#   epmf sim dataset --out data/synthetic_rare --sequence 00 --frames 600 --seed 0 --rare 3
#   epmf sim dataset --out data/synthetic_rare --sequence 01 --frames 100 --seed 1 --rare 3
rig: synthetic.yaml
model: epmf
preset: small
recipe: authors
data:
  train: {root: ../data/synthetic_rare, sequences: ["00"]}
  val: {root: ../data/synthetic_rare, sequences: ["01"]}
# Cycles of 5, 10 and 20 epochs: the run ends at the bottom of the third; best.pt is the epoch of the best
# validation mIoU.
epochs: 35
schedule: {kind: restarts, cycle_epochs: 5, cycle_mult: 2, min_factor: 0.0}
sampling: {kind: class_aware, threshold: 0.3, power: 0.5, min_points: 10}
time_limit_minutes: 148
batch_size: 2
crop: [256, 640]
lr: 0.005
camera_lr: 0.01
weight_decay: 1.0e-5
warmup_epochs: 0.2
workers: 1
threads: 1
seed: 0
out: ../runs/synthetic_epmf_small_authors
trained_on: "epmf sim dataset --rare 3, config/synthetic.yaml rig, sequence 00 (600 frames)"
loss: {tau: 0.7, lovasz: 1.0, perception: 0.5, focal_gamma: 2.0, learned_weights: true}
augment: {flip: true, scale: [1.0, 1.1], jitter: [0.2, 0.2, 0.2], rotation: 5.0}
