# `epmf train --config config/train_synthetic.yaml`: the shipped default model, EPMF `small`, on simulator
# data. Paths are relative to this file. Make the data first (from the repository root):
#   epmf sim dataset --out data/synthetic --sequence 00 --frames 600 --seed 0
#   epmf sim dataset --out data/synthetic --sequence 01 --frames 100 --seed 1
# Then export the best checkpoint: epmf export --checkpoint runs/synthetic_epmf_small/best.pt --out models/...
rig: synthetic.yaml
model: epmf
preset: small
data:
  train: {root: ../data/synthetic, sequences: ["00"]}
  val: {root: ../data/synthetic, sequences: ["01"]}
epochs: 15
# A guard for the 90-minute budget: side by side, EPMF took 70 and LiDAR-only 46 minutes (models/README.md).
time_limit_minutes: 88
batch_size: 2
# Random crops of half the rig's 256 x 1248 CAC window: twice the steps in the same time; the network is
# fully convolutional and validation runs on the whole window, as the node does.
crop: [256, 640]
lr: 0.005          # Adam, LiDAR stream
# The paper's camera stream starts from ImageNet weights at lr 0.001; ours starts from scratch (no weights
# can be downloaded), and SGD at 0.001 barely moves it in a 90-minute run.
camera_lr: 0.01
weight_decay: 1.0e-5
# No dropout: with 15 epochs of 600 frames the net underfits (trial runs: dropout 0.2 cost 5 mIoU points).
dropout: 0.0
warmup_epochs: 0.2
workers: 1
threads: 1         # `make models` trains both models side by side, one core each
seed: 0
out: ../runs/synthetic_epmf_small
trained_on: "epmf sim dataset, config/synthetic.yaml rig, sequence 00 (600 frames)"
loss: {tau: 0.7, lovasz: 1.0, perception: 0.5, focal_gamma: 2.0, learned_weights: true}
augment: {flip: true, scale: [1.0, 1.1], jitter: [0.2, 0.2, 0.2], rotation: 5.0}
