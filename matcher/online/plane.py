"""The map plane near the vehicle for the online engine: every fix goes into it and every
output back to WGS84, so the map's projection is linearised around the vehicle."""

from __future__ import annotations

__all__ = ["LinearisedProjection"]


class LinearisedProjection:
    """The map projection linearised around a reference point that follows the vehicle.

    A full pyproj transform per fix and per output costs more than the matching itself; over
    ±500 m a conformal projection is affine to about a centimetre, so the Jacobian is
    taken once per reference point (refreshed when the vehicle moves away)."""

    def __init__(self, projection, span_deg: float = 0.005) -> None:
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
