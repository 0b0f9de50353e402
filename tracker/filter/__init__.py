"""The particle filter and what it is made of: the filter (:mod:`tracker.filter.particle`),
resampling (:mod:`tracker.filter.resampling`), the root's motion model
(:mod:`tracker.filter.root`) and its detection-driven proposal
(:mod:`tracker.filter.root_proposal`), initialisation from detections
(:mod:`tracker.filter.initialise`), lost-track recovery (:mod:`tracker.filter.recovery`),
the particle smoother (:mod:`tracker.filter.smoother`) and the one-camera experiments
(:mod:`tracker.filter.monocular`)."""
