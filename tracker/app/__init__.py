"""The ``kinetrack`` command (:mod:`tracker.app.cli`) and what only it uses: one module
per command (:mod:`tracker.app.commands`, and :mod:`tracker.app.triangulate`), the option
groups they share (:mod:`tracker.app.options`), console output
(:mod:`tracker.app.console`), priors fitted by name (:mod:`tracker.app.fitting`), the
comparison grid (:mod:`tracker.app.tracking`), its resumable store
(:mod:`tracker.app.runstore`) and its schedulers (:mod:`tracker.app.schedulers`).  Nothing
outside this folder imports it."""
