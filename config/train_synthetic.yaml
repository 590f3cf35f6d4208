# `epmf train --config config/train_synthetic.yaml`: the shipped default model, EPMF `small`, on simulator
# data. Paths are relative to this file. Make the data first (from the repository root):
#   epmf sim dataset --out data/synthetic_rare --sequence 00 --frames 600 --seed 0 --rare 3
#   epmf sim dataset --out data/synthetic_rare --sequence 01 --frames 100 --seed 1 --rare 3
# Then export the best checkpoint: epmf export --checkpoint runs/synthetic_epmf_small/best.pt --out models/...
rig: synthetic.yaml
model: epmf
preset: small
data:
  train: {root: ../data/synthetic_rare, sequences: ["00"]}
  val: {root: ../data/synthetic_rare, sequences: ["01"]}
# The camera stream twice as wide as the preset's (issue 40): +5.4 and +6.9 mIoU held out in the trial of
# issue 16 (models/README.md, "What each lever was worth") for 7-24 % more inference.
net: {camera_width: 16}
# 24 epochs of one cosine: side by side (one core each) EPMF takes about 285 s an epoch until LiDAR-only ends
# (28 epochs, 78 min) and about 245 s alone after, so about 110 minutes, inside the 150-minute budget of
# issue 16; the guard stops it before an epoch that would end past the limit (the learning rate is nearly 0
# there by then).
epochs: 24
time_limit_minutes: 125
# Frames holding a class seen in under 30 % of the frames are drawn up to sqrt(0.3 / f) times as often.
sampling: {kind: class_aware, threshold: 0.3, power: 0.5, min_points: 10}
batch_size: 2
# Random crops of half the rig's 256 x 1248 CAC window: twice the steps in the same time; the network is
# fully convolutional and validation runs on the whole window, as the node does.
crop: [256, 640]
lr: 0.005          # Adam, LiDAR stream
# The paper's camera stream starts from ImageNet weights at lr 0.001; ours starts from scratch (no weights
# can be downloaded), and SGD at 0.001 barely moves it in a 90-minute run.
camera_lr: 0.01
weight_decay: 1.0e-5
# No dropout: a trial at 15 epochs of 600 frames underfitted, and dropout 0.2 cost 5 mIoU points there.
dropout: 0.0
warmup_epochs: 0.2
workers: 1
threads: 1         # `make models` trains both models side by side, one core each
seed: 0
out: ../runs/synthetic_epmf_small
trained_on: "epmf sim dataset --rare 3, config/synthetic.yaml rig, sequence 00 (600 frames)"
loss: {tau: 0.7, lovasz: 1.0, perception: 0.5, focal_gamma: 2.0, learned_weights: true}
augment: {flip: true, scale: [1.0, 1.1], jitter: [0.2, 0.2, 0.2], rotation: 5.0}
