"""Views of a track: the Rerun recording (:mod:`tracker.viz.rerun`)."""
