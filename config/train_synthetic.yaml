# `epmf train --config config/train_synthetic.yaml`: the shipped default model, EPMF `small`, on simulator
# data. Paths are relative to this file. Make the data first (from the repository root):
#   epmf sim dataset --out data/synthetic --sequence 00 --frames 600 --seed 0
#   epmf sim dataset --out data/synthetic --sequence 01 --frames 60 --seed 1
# Then export the best checkpoint: epmf export --checkpoint runs/synthetic_epmf_small/best.pt --out models/...
rig: synthetic.yaml
model: epmf
preset: small
data:
  train: {root: ../data/synthetic, sequences: ["00"]}
  val: {root: ../data/synthetic, sequences: ["01"]}
epochs: 10
batch_size: 2
# Random crops of half the rig's 256 x 1248 CAC window: twice the steps in the same time; the network is
# fully convolutional and validation runs on the whole window, as the node does.
crop: [256, 640]
lr: 0.001          # Adam, LiDAR stream (paper Sec. 4.2)
# The paper's camera stream starts from ImageNet weights at lr 0.001; ours starts from scratch (no weights
# can be downloaded), and SGD at 0.001 barely moves it in a 90-minute run.
camera_lr: 0.01
weight_decay: 1.0e-5
warmup_epochs: 1
workers: 1
threads: 0         # all cores this process may use
seed: 0
out: ../runs/synthetic_epmf_small
trained_on: "epmf sim dataset, config/synthetic.yaml rig, sequence 00 (600 frames)"
loss: {tau: 0.7, lovasz: 1.0, perception: 0.5, focal_gamma: 2.0, learned_weights: true}
augment: {flip: true, scale: [1.0, 1.2], jitter: [0.4, 0.4, 0.4], rotation: 15.0}
