# The default keypoint model fine-tuned on real broadcast frames mixed with synthetic ones (issue: real footage).
# Real frames: ../shared/data/real-kp32 (CC BY 4.0, "soccer-field-localization" v9 by adzuki on Roboflow
# Universe; keep this attribution with anything derived from it), imported and split by whole clips:
#   pitchcal import-keypoints ../shared/data/real-kp32 --out runs/data/real-kp32-all
#   python tools/split_by_clip.py runs/data/real-kp32-all --out runs/data/real-kp32     # 1 clip in 4 held out
#   pitchcal train keypoints --data runs/data/real-kp32 --data synthetic --config configs/real_keypoints.yaml \
#       --out runs/real_keypoints            # validation: runs/data/real-kp32/valid (held-out clips)
#   pitchcal export-weights runs/real_keypoints/last.safetensors src/pitchcal/data/default_keypoints.safetensors
# Starts from the embedded synthetic-only model (init_weights: default), same architecture and input size.
# How the shipped weights were made (2026-12-17, 2 CPU cores shared with other jobs, 1 torch thread, 10-17 s a
# step): this file as it is, stopped by hand during epoch 8 at 110 minutes (the time available); shipped: the
# last completed epoch, 7 (464 steps of batch 8, 60% real frames), chosen in advance (no checkpoint was picked
# on the held-out clips). Validation scores per epoch are in bench/results/real.md.
# Real frames of 13 training clips (279 frames) only; the 7 held-out clips (90 frames) never seen.
model:
  backbone: w18_small
  head_channels: 64
init_weights: default
data:
  input_wh: [480, 270]
  synthetic_seed: 7        # synthetic frames not seen by the synthetic-only model (it used seed 0)
  render_at_input_size: true
  synth: {supersample: 2}
  val_seed: 1000003
  val_frames: 48
  batch_size: 8
  synthetic_fraction: 0.4  # 60% of every batch real, 40% synthetic (keeps the synthetic skills)
augment:
  p_flip: 0.5
  p_noise: 0.3
  noise_std_max: 15.0
  p_color: 0.5
  color_range: 0.2
  p_geometric: 0.6
  scale_range: [0.9, 1.4]
  aspect_jitter: 0.08
  rotation_deg: 3.0
  perspective: 0.03
  p_hsv: 0.5
  p_cutout: 0.4
  p_overlay: 0.4
  p_blur: 0.3
  p_jpeg: 0.4
stages:
  - {loss: wce, lr: 2.0e-4, max_epochs: 200, max_minutes: 60, plateau_patience: 6, plateau_factor: 0.5, early_stop: 40}
  - {loss: wce, lr: 6.0e-5, max_epochs: 200, max_minutes: 50, plateau_patience: 6, plateau_factor: 0.5, early_stop: 40}
select: score
val_conf_threshold: 0.5
val_score_every: 2
threads: 1                 # measured: 2 threads on the shared 2-core machine ran 17.6 s/step in the first steps
amp: auto                  # fp32 here: this CPU has no bf16 instructions (bf16 autocast measured 25% slower)
channels_last: true
time_limit_minutes: 112
log_every: 10
