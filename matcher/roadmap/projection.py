"""A local conformal metric plane per map, and back to WGS84 for output (diss. §3.2, L477).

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
        tmerc = (f"+proj=tmerc +lat_0={self.lat0:.9f} +lon_0={self.lon0:.9f} +k=1 +x_0=0 "
                 "+y_0=0 +ellps=WGS84")
        # the pipelines Transformer.from_crs("EPSG:4326" <-> self.crs, always_xy) resolves to,
        # given directly: the same results bit for bit, without its ~30 ms database search each
        self._forward = Transformer.from_pipeline(
            f"+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step {tmerc}")
        self._inverse = Transformer.from_pipeline(
            f"+proj=pipeline +step +inv {tmerc} +step +proj=unitconvert +xy_in=rad +xy_out=deg")

    @cached_property
    def crs(self) -> CRS:
        """The plane as a pyproj CRS (for export to other tools)."""
        return CRS.from_proj4(
            f"+proj=tmerc +lat_0={self.lat0:.9f} +lon_0={self.lon0:.9f} +k=1 +x_0=0 +y_0=0 "
            "+ellps=WGS84 +units=m +no_defs"
        )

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


def _like_input(values, template):
    """Return a Python float when the caller passed a scalar, else a float64 array."""
    if np.ndim(template) == 0:
        return float(np.asarray(values))
    return np.asarray(values, dtype=float)
