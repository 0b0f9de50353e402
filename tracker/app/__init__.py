"""The ``kinetrack`` command (:mod:`tracker.app.cli`) and what only it uses: the
``triangulate`` command (:mod:`tracker.app.triangulate`), the comparison grid
(:mod:`tracker.app.tracking`), its resumable store (:mod:`tracker.app.runstore`) and its
schedulers (:mod:`tracker.app.schedulers`).  Nothing outside this folder imports it."""
