"""The measurements: image metrics and masks (`metrics`), the error budget (`budget`), temporal
stability (`temporal`, `video_quality`), geometric discontinuities (`discontinuity`) and a
frame's anatomy in time (`frame_bench`)."""
