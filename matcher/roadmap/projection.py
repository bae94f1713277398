"""A local conformal metric plane per map, and back to WGS84 for output (diss. §3.2, L477).

The one projection of trasse, (lon, lat) in the argument order of pyproj's ``always_xy``, for
the maps, the matcher and the accuracy measures alike; :class:`LinearisedProjection` is its
fast scalar form for the online engine.

Czommer projected the GDF geographic coordinates with a transverse Mercator (Gauss-Krüger 3°
zone). Zones do not fit a world-wide benchmark, so each map gets its own transverse Mercator
centred on its bounding-box centre: conformal (headings and curvatures survive), scale error
below 1e-4 within ±90 km of the centre, x east and y north in metres. Headings measured in this
plane are grid headings; they differ from true headings by the meridian convergence, which is
below 0.1° within 10 km of the centre at mid latitudes (use :meth:`convergence` if it matters).
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike
from pyproj import CRS, Transformer


class LocalProjection:
    """Transverse Mercator on WGS84 centred at (lon0, lat0): ``to_xy`` and ``to_lonlat``."""

    def __init__(self, lon0: float, lat0: float) -> None:
        self.lon0 = float(lon0)
        self.lat0 = float(lat0)
        self._tmerc = tmerc = (f"+proj=tmerc +lat_0={self.lat0:.9f} +lon_0={self.lon0:.9f} "
                               "+k=1 +x_0=0 +y_0=0 +ellps=WGS84")
        # the pipelines Transformer.from_crs("EPSG:4326" <-> self.crs, always_xy) resolves to,
        # given directly: the same results bit for bit, without its ~30 ms database search each
        self._forward = Transformer.from_pipeline(
            f"+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step {tmerc}")
        self._inverse = Transformer.from_pipeline(
            f"+proj=pipeline +step +inv {tmerc} +step +proj=unitconvert +xy_in=rad +xy_out=deg")

    @cached_property
    def crs(self) -> CRS:
        """The plane as a pyproj CRS (for export to other tools)."""
        return CRS.from_proj4(self._tmerc + " +units=m +no_defs")

    @classmethod
    def for_bbox(cls, min_lon: float, min_lat: float, max_lon: float, max_lat: float
                 ) -> LocalProjection:
        """Projection centred on a bounding box (the map's own, so distortion is smallest)."""
        return cls(0.5 * (min_lon + max_lon), 0.5 * (min_lat + max_lat))

    def to_xy(self, lon: ArrayLike, lat: ArrayLike):
        """(x, y) metres east/north of the centre; arrays in, arrays out, scalars in, floats out."""
        x, y = self._forward.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return _like_input(x, lon), _like_input(y, lat)

    def to_lonlat(self, x: ArrayLike, y: ArrayLike):
        """(lon, lat) in degrees WGS84 of plane coordinates (the inverse of :meth:`to_xy`)."""
        lon, lat = self._inverse.transform(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return _like_input(lon, x), _like_input(lat, y)

    def convergence(self, lon: float, lat: float) -> float:
        """Meridian convergence in radians at a point: grid heading − true heading (CCW)."""
        lon_r = math.radians(lon - self.lon0)
        return math.atan(math.tan(lon_r) * math.sin(math.radians(lat)))

    def __repr__(self) -> str:
        return f"LocalProjection(lon0={self.lon0:.6f}, lat0={self.lat0:.6f})"


class LinearisedProjection:
    """A :class:`LocalProjection` linearised around a reference point that follows the vehicle:
    the online engine's per-fix ``to_xy`` and per-output ``to_lonlat``, scalars only.

    A full pyproj transform per fix and per output costs more than the matching itself; over
    ±500 m a conformal projection is affine to a few centimetres (the Jacobian is a forward
    difference over 1e-4°), so it is taken once per reference point (refreshed when the
    vehicle moves ``span_deg`` away)."""

    def __init__(self, projection: LocalProjection, span_deg: float = 0.005) -> None:
        self.projection = projection
        self.span = span_deg
        self._ref: tuple[float, float, float, float] | None = None  # lon, lat, x, y
        self._jac = (1.0, 0.0, 0.0, 1.0)
        self._inv = (1.0, 0.0, 0.0, 1.0)

    def _reference(self, lon: float, lat: float) -> None:
        p = self.projection
        x0, y0 = (float(v) for v in p.to_xy(lon, lat))
        h = 1e-4
        x1, y1 = (float(v) for v in p.to_xy(lon + h, lat))
        x2, y2 = (float(v) for v in p.to_xy(lon, lat + h))
        a, b, c, d = (x1 - x0) / h, (x2 - x0) / h, (y1 - y0) / h, (y2 - y0) / h
        det = a * d - b * c
        self._ref = (lon, lat, x0, y0)
        self._jac = (a, b, c, d)
        self._inv = (d / det, -b / det, -c / det, a / det)

    def to_xy(self, lon: float, lat: float) -> tuple[float, float]:
        ref = self._ref
        if ref is None or abs(lon - ref[0]) > self.span or abs(lat - ref[1]) > self.span:
            self._reference(float(lon), float(lat))
            ref = self._ref
        a, b, c, d = self._jac
        dl, dp = lon - ref[0], lat - ref[1]
        return ref[2] + a * dl + b * dp, ref[3] + c * dl + d * dp

    def to_lonlat(self, x: float, y: float) -> tuple[float, float]:
        ref = self._ref
        if ref is not None:
            a, b, c, d = self._inv
            dx, dy = x - ref[2], y - ref[3]
            lon, lat = ref[0] + a * dx + b * dy, ref[1] + c * dx + d * dy
            if abs(lon - ref[0]) <= self.span and abs(lat - ref[1]) <= self.span:
                return lon, lat
        lon, lat = self.projection.to_lonlat(x, y)
        return float(lon), float(lat)


def _like_input(values, template):
    """Return a Python float when the caller passed a scalar, else a float64 array."""
    if np.ndim(template) == 0:
        return float(np.asarray(values))
    return np.asarray(values, dtype=float)
