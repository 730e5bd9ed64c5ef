# The line head of the embedded default model (issue: the paper's second network): ridge maps of the 23 lines
# from the frozen backbone of the shipped keypoint model (keypoints unchanged; one forward pass for both).
# Real frames: ../shared/data/real-kp32 (CC BY 4.0, "soccer-field-localization" v9 by adzuki on Roboflow
# Universe; keep this attribution with anything derived from it), imported and split by whole clips as in
# configs/real_keypoints.yaml; lines of the real frames come from their fitted cameras. Held-out clips
# (runs/data/real-kp32/valid) are only the validation figures of history.jsonl, never a training signal.
#   pitchcal train-line-head --keypoints default --data runs/data/real-kp32 --data synthetic \
#       --config configs/default_line_head.yaml --out runs/line_head
#   pitchcal export-weights runs/line_head/model.safetensors src/pitchcal/data/default_keypoints.safetensors
channels: 32
codec: {stride: 4, sigma: 1.0, scheme: ridge, ridge_threshold: 0.5, min_cells: 6}
data:
  input_wh: [480, 270]
  synthetic_seed: 21       # synthetic frames no keypoint model was trained on
  render_at_input_size: true
  synth: {supersample: 2}
  synthetic_fraction: 0.4  # 60% real, 40% synthetic, as the keypoint fine-tune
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
frames: 900
val: runs/data/real-kp32/valid
batch_size: 12
lr: 2.0e-3
lr_drop_at: [0.6, 0.85]
lr_drop: 0.25
steps: 1500
positive_weight: 20.0
presence_weight: 0.1
eval_every: 250
threads: 1
seed: 0
