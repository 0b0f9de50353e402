"""Motion data: readers of recordings (:mod:`tracker.data.io`), recordings prepared as bone
directions and pose pairs (:mod:`tracker.data.dataset`), procedural motions
(:mod:`tracker.data.synthetic`), and the scenarios' simulated detections, also written as
a user's files (:mod:`tracker.data.simulation`)."""
