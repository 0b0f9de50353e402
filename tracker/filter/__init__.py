"""The particle filter and what it is made of.

- :mod:`tracker.filter.particle`: the filter, :class:`~tracker.filter.particle.ParticleFilter`
  (run a sequence, or start and step a stream), the algorithm that puts the parts below
  together;
- :mod:`tracker.filter.records`: where a track starts, its running state and what it
  reports (:class:`~tracker.filter.records.TrackResult`, the particle history);
- :mod:`tracker.filter.state`: the particles, everything one particle carries, selected
  and copied together;
- :mod:`tracker.filter.model`: the model the filter samples, motion prior, keypoint
  likelihood, body and root model, with its draws and log-densities;
- :mod:`tracker.filter.proposals`: how a frame's particles are proposed and weighted
  (bootstrap, detection-driven root, annealed, partitioned);
- :mod:`tracker.filter.moves`: Metropolis-Hastings rejuvenation after resampling
  (resample-move);
- :mod:`tracker.filter.resampling`: resampling schemes and log-weight bookkeeping;
- :mod:`tracker.filter.root`: the root's motion model, and
  :mod:`tracker.filter.root_proposal` its detection-driven proposal;
- :mod:`tracker.filter.laplace`: the Laplace (locally optimal) proposal of the root
  translation;
- :mod:`tracker.filter.initialise`: where a track starts, from the detections;
- :mod:`tracker.filter.recovery`: lost-track detection and re-seeding;
- :mod:`tracker.filter.smoother`: the offline particle smoother;
- :mod:`tracker.filter.monocular`: the one-camera experiments.
"""
