# The paper's keypoint recipe at the paper's text values, for a GPU (not measured here: ~1000 CPU steps are far
# too few for it, see configs/default_keypoints.yaml): HRNetV2-W48 at 960x540 (heatmaps 480x270, sigma 3),
# MSE at lr 1e-3, then Adaptive Wing Loss (with its weighted loss map) at 5e-4; Adam, ReduceLROnPlateau halving
# after 8 stale epochs, early stop after 32; checkpoints selected by the camera Score on the validation frames.
#   pitchcal train keypoints --data PATH --config configs/paper_keypoints.yaml --out runs/paper_keypoints --device cuda
#   (PATH: a SoccerNet-Calibration root with train/ and valid/; or --data PATH --data synthetic to mix in
#   synthetic frames; torchrun --nproc_per_node N for DDP with the same command)
model:
  backbone: w48
  head_channels: 0          # the concatenated width, as the paper
data:
  input_wh: [960, 540]
  frames_per_epoch: 2000    # synthetic frames per epoch (a folder's epoch is the folder)
  val_frames: 200
  batch_size: 8
  synthetic_fraction: 0.5   # used only when a folder and synthetic frames are mixed
stages:
  - {loss: mse, lr: 1.0e-3, max_epochs: 200, plateau_patience: 8, plateau_factor: 0.5, early_stop: 32}
  - {loss: awl, lr: 5.0e-4, max_epochs: 200, plateau_patience: 8, plateau_factor: 0.5, early_stop: 32}
select: score
val_score_every: 1
amp: auto
channels_last: true
