"""Synthetic broadcast frames with exact ground truth (numpy/OpenCV only, no torch).

``render_frame(seed, index, config)`` and ``iter_frames(seed, start, config)`` give :class:`SynthFrame` objects
(image, SoccerNet annotation, true camera, exact keypoints and lines); ``write_split`` writes a SoccerNet-style
folder. Cameras come from a sampler fitted to real broadcast poses (:mod:`pitchcal.synth.cameras`), scenes from
:mod:`pitchcal.synth.scene`, and :func:`render_camera` renders any camera with a scene (e.g. a sequence).
:mod:`pitchcal.synth.annotator` simulates what a SoccerNet annotator would click for a known camera (the frames'
annotations, and the labels of fitted real frames).
"""

from __future__ import annotations

from pitchcal.synth.cameras import CameraSamplerConfig, ViewKind, sample_camera
from pitchcal.synth.frames import SynthConfig, SynthFrame, iter_frames, render_frame
from pitchcal.synth.render import Rendered, render_camera
from pitchcal.synth.scene import Scene, SceneConfig, sample_scene

__all__ = [
    "CameraSamplerConfig",
    "Rendered",
    "Scene",
    "SceneConfig",
    "SynthConfig",
    "SynthFrame",
    "ViewKind",
    "iter_frames",
    "render_camera",
    "render_frame",
    "sample_camera",
    "sample_scene",
]
