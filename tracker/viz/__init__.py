"""Views of a track: the Rerun recording (:mod:`tracker.viz.rerun`, its layout
:mod:`tracker.viz.rerun_layout`) and the comparison's plot (:mod:`tracker.viz.plots`)."""
