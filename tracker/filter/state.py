"""The particles of a filter: everything one particle carries, moved together.

A particle is a root (rotation, translation and their per-frame velocities, with the
root of the frame before, :class:`tracker.filter.root.RootState`) and one direction per
bone in the body frame, with the directions of the two frames before: a second-order
prior's memory, and the past the transition density of the moves is evaluated from.
Resampling, the partitioned stages and re-seeding select or copy particles, and every
one of them goes through :class:`ParticleState`, so that no part of a particle is left
behind.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from tracker.filter.root import RootState

__all__ = ["ParticleState"]


@dataclass(eq=False)
class ParticleState:
    """Every particle of a filter at one frame ``t``.

    Attributes
    ----------
    root : RootState
        Rotation ``(N, 3, 3)``, translation ``(N, 3)`` (metres), ``omega (N, 3)`` and
        ``velocity (N, 3)`` per frame, and ``previous``, the root of frame ``t - 1``
        when the root model drew this one (None at the first frame and for a given root).
    directions : ndarray, shape (N, B, 3)
        Bone directions ``x_t`` in the body frame.
    previous : ndarray, shape (N, B, 3)
        Bone directions ``x_{t-1}`` (the initial ones at the first frame).
    before : ndarray, shape (N, B, 3)
        Bone directions ``x_{t-2}`` (the initial ones at the first two frames).
    """

    root: RootState
    directions: np.ndarray
    previous: np.ndarray
    before: np.ndarray

    @classmethod
    def at_rest(cls, root: RootState, directions: np.ndarray) -> "ParticleState":
        """Particles whose past is their present: ``previous`` and ``before`` are copies
        of ``directions`` (a second-order prior starts at rest)."""
        directions = np.asarray(directions, dtype=float)
        return cls(root, directions, directions.copy(), directions.copy())

    @property
    def n(self) -> int:
        """The number of particles."""
        return int(self.directions.shape[0])

    def take(self, idx: np.ndarray) -> "ParticleState":
        """The particles ``idx`` (indices or a boolean mask), every field with them.

        Parameters
        ----------
        idx : ndarray of int, shape (M,), or of bool, shape (N,)

        Returns
        -------
        ParticleState
            ``M`` particles (new arrays), the root's ``previous`` selected alike.
        """
        return ParticleState(self.root.take(idx), self.directions[idx], self.previous[idx], self.before[idx])

    def copy(self) -> "ParticleState":
        """Copies of the bone arrays (the root is shared: nothing writes into it)."""
        return ParticleState(self.root, self.directions.copy(), self.previous.copy(), self.before.copy())

    def copy_bones(self, bones, source: "ParticleState", idx: np.ndarray) -> None:
        """Overwrite, in place, the bones ``bones`` of every particle (their directions
        and past) with those of ``source``'s particles ``idx``.

        Parameters
        ----------
        bones : sequence of int
            Bone indices.
        source : ParticleState
        idx : ndarray of int, shape (N,)
            Particle ``i`` receives the bones of ``source`` particle ``idx[i]``.
        """
        rows = np.asarray(idx)[:, None]
        self.directions[:, bones] = source.directions[rows, bones]
        self.previous[:, bones] = source.previous[rows, bones]
        self.before[:, bones] = source.before[rows, bones]

    def advanced(self, directions: np.ndarray) -> "ParticleState":
        """The next frame's particles: ``directions`` as ``x_{t+1}``, the past shifted by
        one frame (``x_t`` becomes ``previous``, ``x_{t-1}`` ``before``); the root kept."""
        return ParticleState(self.root, directions, self.directions, self.previous)

    def with_root(self, root: RootState) -> "ParticleState":
        """The same bones on another root."""
        return replace(self, root=root)

    def with_directions(self, directions: np.ndarray) -> "ParticleState":
        """Other directions ``x_t`` with the same past and root (a move's candidate)."""
        return replace(self, directions=directions)
