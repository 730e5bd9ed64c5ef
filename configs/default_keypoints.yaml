# The embedded default keypoint model (src/pitchcal/data/default_keypoints.safetensors):
# HRNetV2-W18-small from scratch at 480x270 input (heatmaps 240x135), synthetic frames only, CPU.
# Reproduce / continue:
#   pitchcal train keypoints --data synthetic --config configs/default_keypoints.yaml --out runs/default_keypoints
#   (add --resume to continue; --device cuda on a GPU; --data PATH for SoccerNet frames, then --val PATH)
#   then: pitchcal export-weights runs/default_keypoints/best.safetensors src/pitchcal/data/default_keypoints.safetensors
# How the shipped weights were actually made (2 CPU cores, mostly shared with other jobs, 1-2 threads): epochs 0-2
# with plain `ce` (150 steps), then resumed (--resume) with this file's `wce` stages (the second stage replaced an
# `awl` stage before it started; the third, lr 1e-4, was added after 666ed05 shipped epoch 38, before it started), resumed four more
# times as the time limits were raised to the values below; stopped by hand after epoch 94. Shipped: epoch 93
# (4,700 steps of batch 8, 37,600 frames, 213 minutes of training), the best of epochs 79/85/93/94 by the camera
# Score on 200 frames of seed 2000003 (0.812; epoch 38, shipped before: 0.769).
# On 200 held-out frames of seed 990001: Score 0.794, keypoint L2 median 2.06 px (bench/results/pipeline.md; 0.788
# before calibrate() learnt to split the detector's symmetric double labels).
model:
  backbone: w18_small
  head_channels: 64
data:
  input_wh: [480, 270]
  synthetic_seed: 0        # training frames: render_frame(0, i), never reused across epochs
  frames_per_epoch: 400
  render_at_input_size: true   # training frames rendered at 480x270 (validation: 960x540, resized)
  synth: {supersample: 2}
  val_seed: 1000003        # validation frames: a seed never used in training
  val_frames: 48
  batch_size: 8
stages:
  # soft-target cross-entropy with the AWL foreground weight map (fast while the softmax is flat), then the same
  # at a lower lr. The paper's MSE -> AWL schedule (stages [{loss: mse}, {loss: awl, lr: 5.0e-4}]) needs far
  # more steps than ~1000 CPU steps: MSE on softmax outputs barely moves while the softmax is flat.
  - {loss: wce, lr: 1.0e-3, max_epochs: 200, max_minutes: 72, plateau_patience: 8, plateau_factor: 0.5, early_stop: 32}
  - {loss: wce, lr: 3.0e-4, max_epochs: 200, max_minutes: 84, plateau_patience: 8, plateau_factor: 0.5, early_stop: 32}
  - {loss: wce, lr: 1.0e-4, max_epochs: 200, max_minutes: 89, plateau_patience: 8, plateau_factor: 0.5, early_stop: 32}
select: score             # the camera Score (paper); MSE picks the background-only early model
val_conf_threshold: 0.5
val_score_every: 3         # calibrate + SoccerNet Score of the validation frames every 3 epochs
threads: 1                 # measured faster than 2 on the shared 2-core machine
amp: auto
channels_last: true
time_limit_minutes: 214
log_every: 25
