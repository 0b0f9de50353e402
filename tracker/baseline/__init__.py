"""What a user would do instead of the particle filter: robust triangulation of the
detections (:mod:`tracker.baseline.triangulation`) and per-joint Kalman, RTS and
Savitzky-Golay smoothing (:mod:`tracker.baseline.smoothing`)."""
