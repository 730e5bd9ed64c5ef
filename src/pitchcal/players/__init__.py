"""From a tracker's output to players in metres: read detections, project them with a video's cameras, smooth
the tracks, draw minimaps.

The steps, one module each: :mod:`~pitchcal.players.detections` (CSV and MOT readers, 0-based frames, foot
points), :mod:`~pitchcal.players.cameras` (a cameras.jsonl with its gaps interpolated, checks against the video),
:mod:`~pitchcal.players.project` (pixels -> metres with ``outside_image`` / ``off_pitch`` / ``no_camera`` flags),
:mod:`~pitchcal.players.tracks` (Kalman / RTS smoothing, speed, distance), :mod:`~pitchcal.players.minimap` and
:mod:`~pitchcal.players.video` (:func:`calibrate_video`: a whole video in one call, every frame with a camera).
:mod:`~pitchcal.players.files` holds the file-to-file steps of the ``project``, ``minimap`` and ``tracks``
commands. numpy, SciPy and OpenCV; no torch.

Example::

    from pitchcal.players import TrackConfig, load_cameras, project_detections, read_detections, smooth_tracks

    cams = load_cameras("out/cameras.jsonl")             # frames between calibrated ones interpolated
    det = read_detections("tracker.txt", format="mot")    # MOT: 1-based frames, foot = bottom centre of the box
    proj = project_detections(det, cams)                  # proj.xyz metres, proj.no_camera, proj.off_pitch, ...
    tracks = smooth_tracks(det.track_id, det.frame, proj.xyz[:, :2], TrackConfig(fps=25))
"""

from pitchcal.players.cameras import (
    CameraSeries,
    check_same_video,
    load_camera,
    load_cameras,
    video_fingerprint,
)
from pitchcal.players.detections import Detections, PlayersInputError, read_detections, read_table
from pitchcal.players.minimap import MinimapPoints, render_minimaps
from pitchcal.players.project import OFF_PITCH_MARGIN_M, Projection, inverse_points, project_detections
from pitchcal.players.tracks import TrackConfig, Tracks, smooth_tracks
from pitchcal.players.video import VideoCameras, calibrate_video, calibrator_detector, complete_cameras_file
from pitchcal.video.interpolate import MAX_GAP, interpolate_camera, interpolate_cameras

__all__ = [
    "MAX_GAP",
    "OFF_PITCH_MARGIN_M",
    "CameraSeries",
    "Detections",
    "MinimapPoints",
    "PlayersInputError",
    "Projection",
    "TrackConfig",
    "Tracks",
    "VideoCameras",
    "calibrate_video",
    "calibrator_detector",
    "check_same_video",
    "complete_cameras_file",
    "interpolate_camera",
    "interpolate_cameras",
    "inverse_points",
    "load_camera",
    "load_cameras",
    "project_detections",
    "read_detections",
    "read_table",
    "render_minimaps",
    "smooth_tracks",
    "video_fingerprint",
]
