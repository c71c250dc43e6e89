"""What the hand-over needs to know of the two models, as small typed objects.

The coupling reads no scene: ``cases`` builds these from one (``cases.handover_site``), a
user's script from anything else.

* :class:`Frame` ties the nearshore frame to the offshore one:
  x_off = origin + R(theta) x_near, R = [[cos, -sin], [sin, cos]] (theta in degrees,
  counter-clockwise); velocities turn with R too, u_near = R^T u_off.
* :class:`HandoverLine` is the coupling line in offshore coordinates, where the series is
  sampled, with the frame and the arrival threshold.
* :class:`NearshoreFace` is the nearshore box the inflow enters (through its +x face), its
  particle spacing and the bed z_b(xy) under the buffer.
* :class:`HandoverSite` joins them with the offshore grid's extent and cell and the end of
  the nearshore window.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np


class Frame:
    """x_off = origin + R(theta) x_near in plan (theta in degrees, counter-clockwise)."""

    def __init__(self, origin=(0.0, 0.0), rotation=0.0):
        self.origin = np.asarray(origin, dtype=float).reshape(2)
        self.theta = math.radians(float(rotation))
        c, s = math.cos(self.theta), math.sin(self.theta)
        self.R = np.array([[c, -s], [s, c]])

    def to_offshore(self, xy):
        return self.origin + np.atleast_2d(np.asarray(xy, dtype=float)) @ self.R.T

    def to_nearshore(self, xy):
        return (np.atleast_2d(np.asarray(xy, dtype=float)) - self.origin) @ self.R

    def velocity_to_nearshore(self, u, v):
        c, s = self.R[0, 0], self.R[1, 0]
        return c * u + s * v, -s * u + c * v


@dataclass(frozen=True)
class HandoverLine:
    """The coupling line (offshore plan points, m; ``axis``: "x" for a line x = const, "y" or
    "polyline"), the frame that puts the nearshore model on it, and when the nearshore model
    starts: the first series time at which |eta| on its part of the line exceeds
    ``threshold`` (m). ``samples``: points along the line (0: one offshore cell apart);
    ``profile``: the buffer's velocity profile."""
    points: tuple
    axis: str = "polyline"
    origin: tuple = (0.0, 0.0)
    rotation: float = 0.0
    threshold: float = 1e-3
    samples: int = 0
    profile: str = "uniform"

    @property
    def frame(self) -> Frame:
        return Frame(self.origin, self.rotation)


@dataclass(frozen=True)
class NearshoreFace:
    """The nearshore box [domain_min, domain_max] (m, nearshore frame; 2D is x-z) whose +x face
    the inflow enters, its open faces, particle spacing (m), and the bed z_b(xy) under the
    buffer (``bed``: a function of plan points (k, dim-1), None for a flat floor, read from the
    floor's wall particles; ``bed_follows``: the buffer's rows follow it)."""
    dimension: int
    domain_min: tuple
    domain_max: tuple
    spacing: float
    open: tuple = ("top",)
    bed: Callable | None = None
    bed_follows: bool = False


@dataclass(frozen=True)
class HandoverSite:
    """The hand-over: the line, the nearshore face, the offshore grid's extent (x0, x1, y0, y1)
    and cell ``offshore_dx`` (m), and the nearshore window's end ``end_time`` (s)."""
    line: HandoverLine
    near: NearshoreFace
    offshore_extent: tuple
    offshore_dx: float
    end_time: float
