"""The commands of ``kinetrack``, one module each: ``add_parser(subparsers)`` registers
the command (its options from the groups of :mod:`tracker.app.options`) with its
``run(args) -> int`` as ``func``."""
