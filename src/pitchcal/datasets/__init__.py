"""External labelled data sets -> pitchcal training folders.

:mod:`pitchcal.datasets.kp32`: 32-keypoint pitch datasets (YOLOv8-pose exports, the roboflow/sports layout) with a
camera fitted to each frame's labels (``pitchcal import-keypoints``), their clip split and the labels' reader.
Nothing is imported here, so ``import pitchcal.datasets.kp32`` loads that module only.
"""
