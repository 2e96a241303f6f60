"""Camera paths: a scene and a camera motion, traced and referenced frame by frame,
scored still (per frame) and in time (`temporal`).

A path moves the scene's first sensor from its authored pose (`motion_cameras`); the step per
frame is in pixels of screen motion, read at the median view depth z of frame 0 (z_m):
- 'pan': the camera turns about its up axis by step px x (2 tan(fov_x / 2) / W) radians a frame;
- 'orbit': the camera circles the point z_m ahead of it, about the world-up through it, by the
  same angle (that point stays centred, nearer and farther ones move);
- 'dolly': the camera moves forward by step px x z_m x 2 / W a frame (a point at z_m on the
  image's side edge moves step px);
- 'drift': the camera moves sideways by step px x z_m x 2 tan(fov_x / 2) / W a frame (a point at
  z_m moves step px; sub-pixel steps barely move the true reflection, so what SSCT changes is its
  instability).
`prepare_path` makes frame k's `pipeline.Frame` at camera k (GBuffer, reference cached by
camera as every reference, masks), and with floor 'seeds' a second reference per frame with the
next seed; `score_path` traces every frame with one TraceParams (`pipeline.score`) and scores
each frame (the still metrics) and each frame pair (`temporal.temporal_score`, and HDR-FLIP of
the frame SSCT shows against the one it would show had it changed as the reference did) over
the masks. Each frame's two references have seeds of their own (`reference_seeds`: a sample
pattern is keyed by seed and launch order, so with one seed a near-static pair's noise
would cancel until a glossy pixel came or went). The temporal noise floor is, with
floor 'seeds', half the temporal error of the second reference's change against the first's
(measured), with floor 'variance' what the references' per-pixel variance puts into an
uncorrelated change (an upper bound: bilinear weights, not their squares).
With floor 'seeds' a method's temporal error is also measured against the second reference's
change: the difference between two methods measured against each reference gives two samples
of what the references' noise puts into that difference (`report.temporal`'s verdict).
`render_path` does both for several filters (`ssct path`).

Files: `spec` (parameters, motions, `PathSpec`, `prepare_path`), `score` (`score_path`,
`render_path`), `animation` (the side-by-side animation and the curves).
"""
from .animation import ERROR_MAP_MAX, animation_frames, series, webp_bytes
from .score import TEMPORAL_METRICS, PathResult, PathScore, render_path, score_path
from .spec import (FLOORS, MAX_PATH_FRAMES, MOTIONS, PathParams, PathSpec, PreparedPath, motion_cameras,
                   prepare_path, reference_seeds, set_camera)

__all__ = ["ERROR_MAP_MAX", "animation_frames", "series", "webp_bytes", "TEMPORAL_METRICS", "PathResult",
           "PathScore", "render_path", "score_path", "FLOORS", "MAX_PATH_FRAMES", "MOTIONS", "PathParams",
           "PathSpec", "PreparedPath", "motion_cameras", "prepare_path", "reference_seeds", "set_camera"]
