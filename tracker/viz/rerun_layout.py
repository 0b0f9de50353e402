"""Layout of a Rerun recording: the time-series catalogue, the 3D framing and the blueprint.

:class:`tracker.viz.rerun.RerunLogger` writes the data; this module decides how the viewer
shows it.  Everything here is pure computation on numbers the logger has gathered, so it can
be tested without writing a file.

**Time series.**  Each scalar logged under ``metrics/<name>`` gets its own time-series view
(one quantity, one y-axis, one unit); their time axes are linked.  :data:`SERIES` names the
quantities the filter logs; any other name is titled from itself, its unit read from a suffix
(``_mm``, ``_px``, ``_m``, ``_s``, ``_deg``, ``_rad``): ``foot_skate_mm`` becomes
"foot skate (mm)".  Frame flags (``flags/<name>``, e.g. re-seeded frames) share one view.

**Framing.**  Rerun frames a 3D view on everything in it, cameras included, which leaves the
person a small figure among the camera frusta.  :func:`frame_scene` instead aims the eye at
the space the tracked skeleton occupied (robust bounds over the frames, at least a standing
person) from a distance at which that space fills :data:`FILL` of the view's height, from
between the first cameras, slightly above.  Likewise each camera view shows the region of
its image the projected skeletons occupied (:func:`frame_image`), with a legend row on top
(:func:`legend_positions`), rather than the whole image with the person a speck in it.

Written against rerun-sdk 0.41.0 (``rerun.blueprint``: ``Spatial3DView(eye_controls=,
line_grid=)``, ``Spatial2DView(visual_bounds=)``, ``TimeSeriesView(axis_y=, axis_x=,
plot_legend=)``); the blueprint API moves between releases.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

#: Rerun's default vertical field of view of a 3D view, degrees (its ``Eye::DEFAULT_FOV_Y``).
VIEWER_FOV_Y_DEG = 55.0
#: Fraction of the 3D view's height the framed space fills.
FILL = 0.8
#: The smallest space framed, metres (x, y, z; Y up): a standing person.
MIN_EXTENT_M = (0.8, 1.8, 0.8)
#: Elevation of the eye above the target's horizontal plane, degrees.
EYE_ELEVATION_DEG = 20.0
#: Spacing of the 3D view's floor grid, metres.
GRID_SPACING_M = 0.5
#: Padding of a camera view around the person's projections, a fraction of their size.
IMAGE_PAD = 0.15
#: Room above them for the legend row, a fraction of the region shown.
LEGEND_ROW = 0.08
#: The smallest region of an image a camera view shows, a fraction of its shorter side.
MIN_IMAGE_FRACTION = 0.25
#: The narrowest region a camera view shows, width over height.
MIN_IMAGE_ASPECT = 1.0
#: World up (the recording's ``RIGHT_HAND_Y_UP``).
UP = (0.0, 1.0, 0.0)


@dataclass(frozen=True)
class SeriesSpec:
    """How one time series is titled and drawn.

    Parameters
    ----------
    title : str
        The quantity, e.g. ``"ESS"``.
    unit : str
        Its unit, e.g. ``"mm"``; empty for a pure number.
    colour : (int, int, int)
        Line colour, RGB.
    y_from_zero : bool
        Start the y-axis at 0 (a non-negative quantity).
    """

    title: str
    unit: str = ""
    colour: tuple[int, int, int] = (200, 200, 200)
    y_from_zero: bool = False

    @property
    def label(self) -> str:
        """``"title (unit)"``, or the title alone without a unit."""
        return f"{self.title} ({self.unit})" if self.unit else self.title


#: The filter's time series, by the name they are logged under (``metrics/<name>``).
SERIES: dict[str, SeriesSpec] = {
    "ess": SeriesSpec("ESS", "particles", (230, 160, 60), y_from_zero=True),
    "log_evidence": SeriesSpec("log-evidence per frame", "nats", (80, 200, 160)),
    "mpjpe_mm": SeriesSpec("MPJPE", "mm", (220, 80, 200), y_from_zero=True),
    "reprojection_px": SeriesSpec("reprojection error", "px", (120, 170, 255), y_from_zero=True),
    "acceptance": SeriesSpec("acceptance of the moves", "fraction", (170, 220, 90), y_from_zero=True),
}

@dataclass(frozen=True)
class FlagSpec:
    """How one frame flag (``flags/<name>``, a marker on each flagged frame) is drawn.

    Parameters
    ----------
    title : str
        Its name in the legend and the view's title, e.g. ``"re-seeded"``.
    marker : str
        Rerun marker shape (``rerun.components.MarkerShape``).
    colour : (int, int, int)
        RGB.
    """

    title: str
    marker: str
    colour: tuple[int, int, int]


#: The filter's frame flags, by the keyword they are passed with: ``reseeded``, part of the
#: cloud re-seeded from the detections after the frame; ``degenerate``, the frame's weights
#: were unusable and the particles carried forward.
FLAGS: dict[str, FlagSpec] = {
    "reseeded": FlagSpec("re-seeded", "diamond", (255, 210, 60)),
    "degenerate": FlagSpec("degenerate", "cross", (255, 70, 70)),
}


def flag_spec(name: str) -> FlagSpec:
    """The :class:`FlagSpec` of the flag ``name`` (:data:`FLAGS`, else a plain one)."""
    return FLAGS.get(name, FlagSpec(name.replace("_", " "), "circle", (200, 200, 200)))


_UNIT_SUFFIXES = (("_mm", "mm"), ("_px", "px"), ("_m", "m"), ("_s", "s"), ("_deg", "degrees"),
                  ("_rad", "radians"))


def series_spec(name: str) -> SeriesSpec:
    """The :class:`SeriesSpec` of the scalar logged as ``metrics/<name>``.

    Parameters
    ----------
    name : str
        The keyword it was logged with, e.g. ``"mpjpe_mm"``.

    Returns
    -------
    SeriesSpec
        From :data:`SERIES`, else titled from ``name`` with the unit of its suffix.
    """
    if name in SERIES:
        return SERIES[name]
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix) and len(name) > len(suffix):
            return SeriesSpec(name[: -len(suffix)].replace("_", " "), unit)
    return SeriesSpec(name.replace("_", " "))


@dataclass(frozen=True)
class Framing:
    """Where the 3D view's eye starts.

    Parameters
    ----------
    target : (3,) array
        The point looked at and orbited, metres.
    position : (3,) array
        The eye, metres.
    """

    target: np.ndarray
    position: np.ndarray

    def eye_controls(self) -> rrb.EyeControls3D:
        """These as Rerun's orbital eye, world Y up."""
        return rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=self.position,
                                 look_target=self.target, eye_up=UP)


def frame_scene(
    lo: np.ndarray,
    hi: np.ndarray,
    camera_centres: Sequence[np.ndarray] = (),
    fill: float = FILL,
    fov_y_deg: float = VIEWER_FOV_Y_DEG,
) -> Framing:
    """Aim the 3D eye at the box ``[lo, hi]`` so that it fills ``fill`` of the view's height.

    Parameters
    ----------
    lo, hi : (3,) arrays
        Corners of the space to frame, metres; widened about its centre to at least
        :data:`MIN_EXTENT_M`.
    camera_centres : sequence of (3,) arrays
        Camera positions.  The eye looks from the horizontal bisector of the directions to
        the first two (one: its direction; none: +Z), :data:`EYE_ELEVATION_DEG` above the
        horizontal, so that the 3D view is a view no single camera gives.
    fill : float
        Fraction of the vertical field of view the box's bounding sphere spans.
    fov_y_deg : float
        The viewer's vertical field of view, degrees.

    Returns
    -------
    Framing
    """
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    target = 0.5 * (lo + hi)
    extent = np.maximum(hi - lo, MIN_EXTENT_M)
    radius = 0.5 * float(np.linalg.norm(extent))
    distance = radius / math.tan(0.5 * math.radians(fov_y_deg) * fill)

    up = np.asarray(UP)
    directions = []                                   # horizontal, unit, towards each camera
    for c in list(camera_centres)[:2]:
        d = np.asarray(c, dtype=float) - target
        d -= (d @ up) * up
        if np.linalg.norm(d) > 1e-9:
            directions.append(d / np.linalg.norm(d))
    heading = np.sum(directions, axis=0) if directions else np.zeros(3)
    if np.linalg.norm(heading) < 1e-9:   # no camera, or two facing each other
        heading = directions[0] if directions else np.array([0.0, 0.0, 1.0])
    heading = heading / np.linalg.norm(heading)
    elevation = math.radians(EYE_ELEVATION_DEG)
    direction = math.cos(elevation) * heading + math.sin(elevation) * up
    return Framing(target=target, position=target + distance * direction)


def time_series_view(name: str, origin: str, y_range: tuple[float, float] | None = None,
                     legend: bool = False,
                     frames: tuple[int, int] | None = None) -> rrb.TimeSeriesView:
    """One quantity's time-series view: titled with its unit, its y-axis its own.

    Parameters
    ----------
    name : str
        View title.
    origin : str
        The entity plotted (``metrics/<name>``, or ``flags``).
    y_range : (float, float), optional
        The initial y range (default: fitted to the data).
    legend : bool
        Show the legend (a view of one series is named by its title instead).
    frames : (int, int), optional
        Show these frames on the time axis, whatever frames hold data (for sparse series:
        flags on a few frames).  Without it the time axis is linked to the other plots'
        (zooming one zooms all).

    Returns
    -------
    rerun.blueprint.TimeSeriesView
    """
    if frames is None:
        axis_x = rrb.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal)
    else:
        boundary = rr.encodings.TimeRangeBoundary.absolute
        axis_x = rrb.TimeAxis(link=rrb.components.LinkAxis.Independent,
                              view_range=rr.encodings.TimeRange(start=boundary(seq=frames[0]),
                                                                end=boundary(seq=frames[1])))
    return rrb.TimeSeriesView(
        origin=origin, name=name,
        axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range),
        axis_x=axis_x,
        plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftBottom, visible=legend),
    )


def y_range(spec: SeriesSpec, lo: float, hi: float) -> tuple[float, float] | None:
    """The initial y range of a series spanning ``[lo, hi]``, with 5% headroom.

    From 0 for a non-negative quantity (:attr:`SeriesSpec.y_from_zero`); ``None`` (Rerun
    fits the data) when a bound is not finite.
    """
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return None
    if spec.y_from_zero and lo >= 0:
        return (0.0, float(hi * 1.05) if hi > 0 else 1.0)
    pad = 0.05 * (hi - lo) if hi > lo else max(1.0, 0.05 * abs(hi))
    return (float(lo - pad), float(hi + pad))


def frame_image(lo: np.ndarray | None, hi: np.ndarray | None,
                size: tuple[int, int]) -> tuple[list[float], list[float]]:
    """The region of a camera image its 2D view shows.

    The box ``[lo, hi]`` (pixels) the person's projections occupied, at least
    :data:`MIN_IMAGE_FRACTION` of the image's shorter side, padded by :data:`IMAGE_PAD` of
    its size on each side and by :data:`LEGEND_ROW` more on top for the legend, then widened
    to :data:`MIN_IMAGE_ASPECT` (a standing person's box is tall and narrow; the legend's
    row needs the width); the whole image without a box.

    Parameters
    ----------
    lo, hi : (2,) arrays, optional
        Corners ``(u, v)`` of the box, pixels.
    size : (int, int)
        Image ``(width, height)``.

    Returns
    -------
    x_range, y_range : [float, float]
        For ``rerun.blueprint.VisualBounds2D`` (image ``v`` grows downwards).
    """
    w, h = size
    if lo is None or hi is None or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        return [0.0, float(w)], [0.0, float(h)]
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    cu, cv = 0.5 * (lo + hi)
    hu, hv = 0.5 * np.maximum(hi - lo, MIN_IMAGE_FRACTION * min(w, h)) * (1.0 + 2.0 * IMAGE_PAD)
    top = cv - hv * (1.0 + 2.0 * LEGEND_ROW)
    hu = max(hu, 0.5 * MIN_IMAGE_ASPECT * (cv + hv - top))
    return [float(cu - hu), float(cu + hu)], [float(top), float(cv + hv)]


def legend_positions(x_range: Sequence[float], y_range: Sequence[float], n: int) -> np.ndarray:
    """Where ``n`` legend labels go in a 2D view showing ``x_range`` by ``y_range``: a row
    along its top, pixels ``(n, 2)``."""
    (x0, x1), (y0, y1) = x_range, y_range
    xs = x0 + (x1 - x0) * (0.2 + 0.28 * np.arange(n))
    return np.stack([xs, np.full(n, y0 + 0.05 * (y1 - y0))], axis=1)


def build_blueprint(
    cameras: Sequence[tuple[str, str, Sequence[Sequence[float]]]],
    series: Sequence[str],
    flags: Sequence[str] = (),
    n_particles: int | None = None,
    framing: Framing | None = None,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    frames: tuple[int, int] | None = None,
    world: str = "world",
) -> rrb.Blueprint:
    """The recording's layout.

    The 3D scene (left) beside one 2D view per camera (right), above one time-series view
    per quantity and one for the frame flags; the time panel opens on the ``frame``
    timeline at the last frame.

    Parameters
    ----------
    cameras : sequence of (name, entity path, (x_range, y_range))
        One 2D view each, titled with ``name``, showing that region of the image, pixels
        (:func:`frame_image`).
    series : sequence of str
        The scalars logged, by name (``metrics/<name>``), in the order the views appear.
    flags : sequence of str
        Frame flags logged (``flags/<name>``); one view holds them all.
    n_particles : int, optional
        The filter's particle count: the ESS axis spans ``[0, n_particles]`` and its title
        says so.
    framing : Framing, optional
        Where the 3D eye starts (default: Rerun frames everything).
    ranges : mapping of str to (float, float), optional
        Each series' logged ``(min, max)``, for its initial y range (:func:`y_range`).
    frames : (int, int), optional
        The first and last frame logged: the flags' view spans them.
    world : str
        The 3D scene's entity path.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    ranges = {} if ranges is None else ranges
    scene = rrb.Spatial3DView(
        origin=world, name="3D scene (metres)",
        eye_controls=None if framing is None else framing.eye_controls(),
        line_grid=rrb.LineGrid3D(visible=True, spacing=GRID_SPACING_M),
    )
    views_2d = [
        rrb.Spatial2DView(origin=path, name=f"{name} (px)",
                          visual_bounds=rrb.VisualBounds2D(x_range=list(x_range),
                                                           y_range=list(y_range)))
        for name, path, (x_range, y_range) in cameras
    ]
    plots = []
    for name in series:
        spec = series_spec(name)
        title = spec.label
        axis = y_range(spec, *ranges[name]) if name in ranges else None
        if name == "ess" and n_particles:
            title, axis = f"ESS (particles, of {n_particles})", (0.0, float(n_particles))
        plots.append(time_series_view(title, f"metrics/{name}", axis))
    if flags:
        flags = [f for f in FLAGS if f in flags] + [f for f in flags if f not in FLAGS]
        title = " / ".join(flag_spec(f).title for f in flags)
        plots.append(time_series_view(title, "flags", (0.0, 1.5), legend=True, frames=frames))
    top = rrb.Horizontal(scene, rrb.Grid(*views_2d), column_shares=[3, 2]) if views_2d else scene
    root = rrb.Vertical(top, rrb.Horizontal(*plots), row_shares=[3, 1]) if plots else top
    # "following" opens the recording at its last frame (also what a headless screenshot
    # shows); press play or drag the time cursor to replay it.
    return rrb.Blueprint(root,
                         rrb.TimePanel(timeline="frame", play_state="following",
                                       state="collapsed"),
                         collapse_panels=True)
