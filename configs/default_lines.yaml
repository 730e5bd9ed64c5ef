# Line model (23 lines, two extremity peaks each + a presence logit), HRNetV2-W18-small at 480x270 (maps 120x68).
#   pitchcal train lines --data synthetic --config configs/default_lines.yaml --out runs/default_lines
# Stages as the paper: first the extremities with their 8 neighbours set to peaks, blurred (target: blob, a 3x3-cell
# block blurred by a Gaussian of codec.blob_sigma cells) with AWL at lr 1e-3; then Gaussian peaks (sigma 4 cells)
# with AWL + Gaussian-weighted MSE. The paper's text gives no lr for the second stage: 1e-3 is kept.
# Decoding (validation, inference) is the same for both targets: arg-max, sub-cell refinement, suppression, second peak.
model:
  backbone: w18_small
  head_channels: 64
data:
  input_wh: [480, 270]
  synthetic_seed: 1
  frames_per_epoch: 400
  val_seed: 1000003
  val_frames: 48
  batch_size: 8
codec: {stride: 4, sigma: 4.0, margin_px: 0.0, refine: log_quadratic, suppress_sigma: 6.0, target: gaussian, blob_sigma: 1.0}
stages:
  - {loss: awl, target: blob, lr: 1.0e-3, max_epochs: 50, plateau_patience: 8, plateau_factor: 0.8, early_stop: 16}
  - {loss: awl+gmse, target: gaussian, lr: 1.0e-3, max_epochs: 100, plateau_patience: 8, plateau_factor: 0.8, early_stop: 50}
presence_weight: 1.0
select: mse              # heatmap MSE against the Gaussian targets (comparable across both stages)
threads: 1
time_limit_minutes: 0
