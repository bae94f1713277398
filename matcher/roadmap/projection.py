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

The plane is PROJ's ``+proj=tmerc +lat_0 +lon_0 +k=1 +ellps=WGS84`` (:attr:`LocalProjection.crs`
for other tools), computed here with numpy instead of through pyproj: importing pyproj and
setting up its transformers cost about 60 ms of the ~0.25 s ``trasse match`` takes to start,
more than a whole map load. The formula is the one PROJ uses by default for tmerc (Poder and
Engsager's), in the form of Karney (2011), "Transverse Mercator with an accuracy of a few
nanometers", J. Geodesy 85:475-485: Krüger's series to sixth order in the third flattening
(eqs. 35-36), the conformal latitude in closed form (eqs. 7-9) and its inverse by Newton's
method (eqs. 19-21). Within ±90 km of the centre it agrees with pyproj to well below a
micrometre (``tests/roadmap/test_projection.py`` compares both over the maps' extents).
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from pyproj import CRS

# WGS84 (the ellipsoid of GNSS fixes and of OSM)
_A = 6378137.0
_F = 1 / 298.257223563
_E = math.sqrt(_F * (2 - _F))  # first eccentricity
_E2M = 1 - _E * _E  # 1 - e²
_N = _F / (2 - _F)  # third flattening
#: rectifying radius (Karney 2011 eq. 14), the scale of the series' plane
_RECT = _A / (1 + _N) * (1 + _N ** 2 / 4 + _N ** 4 / 64 + _N ** 6 / 256)


def _poly(*terms: tuple[int, int]) -> float:
    """Σ (num/den) nᵏ over (k, num/den) pairs: one coefficient of Krüger's series."""
    return math.fsum(c * _N ** k for k, c in terms)


#: α_j of Karney 2011 eq. 35 (conformal sphere → transverse Mercator), j = 1..6
_ALPHA = (
    _poly((1, 1 / 2), (2, -2 / 3), (3, 5 / 16), (4, 41 / 180), (5, -127 / 288),
          (6, 7891 / 37800)),
    _poly((2, 13 / 48), (3, -3 / 5), (4, 557 / 1440), (5, 281 / 630), (6, -1983433 / 1935360)),
    _poly((3, 61 / 240), (4, -103 / 140), (5, 15061 / 26880), (6, 167603 / 181440)),
    _poly((4, 49561 / 161280), (5, -179 / 168), (6, 6601661 / 7257600)),
    _poly((5, 34729 / 80640), (6, -3418889 / 1995840)),
    _poly((6, 212378941 / 319334400)),
)
#: β_j of Karney 2011 eq. 36 (the inverse series)
_BETA = (
    _poly((1, 1 / 2), (2, -2 / 3), (3, 37 / 96), (4, -1 / 360), (5, -81 / 512),
          (6, 96199 / 604800)),
    _poly((2, 1 / 48), (3, 1 / 15), (4, -437 / 1440), (5, 46 / 105), (6, -1118711 / 3870720)),
    _poly((3, 17 / 480), (4, -37 / 840), (5, -209 / 4480), (6, 5569 / 90720)),
    _poly((4, 4397 / 161280), (5, -11 / 504), (6, -830251 / 7257600)),
    _poly((5, 4583 / 161280), (6, -108847 / 3991680)),
    _poly((6, 20648693 / 638668800)),
)


def _sin_series(coeffs: tuple[float, ...], xi: np.ndarray, eta: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Real and imaginary part of Σ c_j sin(2jζ), j = 1.., ζ = ξ + iη, by Clenshaw's
    recurrence in real arithmetic (Karney 2011 §3; numpy's complex sin and cos have no
    vectorised loops and cost five times more)."""
    sin_r, cos_r = np.sin(2 * xi), np.cos(2 * xi)
    sinh_i, cosh_i = np.sinh(2 * eta), np.cosh(2 * eta)
    # w = 2 cos 2ζ = a + ib; b_k = w b_(k+1) - b_(k+2) + c_k
    a, b = 2 * cos_r * cosh_i, -2 * sin_r * sinh_i
    hr1 = hi1 = hr2 = hi2 = 0.0
    hr: np.ndarray | float = 0.0
    hi: np.ndarray | float = 0.0
    for c in reversed(coeffs):
        hr, hi = a * hr1 - b * hi1 - hr2 + c, b * hr1 + a * hi1 - hi2
        hr2, hi2, hr1, hi1 = hr1, hi1, hr, hi
    # times sin 2ζ = sin 2ξ cosh 2η + i cos 2ξ sinh 2η
    s_r, s_i = sin_r * cosh_i, cos_r * sinh_i
    return s_r * hr - s_i * hi, s_r * hi + s_i * hr


def _conformal_tan(tau: np.ndarray) -> np.ndarray:
    """tan χ of the conformal latitude χ, given τ = tan φ (Karney 2011 eqs. 7-9)."""
    sigma = np.sinh(_E * np.arctanh(_E * tau / np.hypot(1.0, tau)))
    return tau * np.hypot(1.0, sigma) - sigma * np.hypot(1.0, tau)


def _geodetic_tan(taup: np.ndarray) -> np.ndarray:
    """τ = tan φ of the conformal latitude's tangent τ': Newton's method from τ'/(1 − e²)
    (Karney 2011 eqs. 19-21; two steps reach double precision, the third is for margin)."""
    tau = taup / _E2M
    for _ in range(3):
        taupi = _conformal_tan(tau)
        tau = tau + ((taup - taupi) / np.hypot(1.0, taupi)
                     * (1 + _E2M * tau * tau) / (_E2M * np.hypot(1.0, tau)))
    return tau


def _forward(lam: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ξ, η), the transverse Mercator plane in units of the rectifying radius (northing,
    easting), of longitude ``lam`` from the central meridian and latitude ``phi`` (radians;
    Karney 2011 eqs. 10-11)."""
    taup = _conformal_tan(np.tan(phi))
    cos_lam = np.cos(lam)
    xip = np.arctan2(taup, cos_lam)
    etap = np.arcsinh(np.sin(lam) / np.hypot(taup, cos_lam))
    d_xi, d_eta = _sin_series(_ALPHA, xip, etap)
    return xip + d_xi, etap + d_eta


class LocalProjection:
    """Transverse Mercator on WGS84 centred at (lon0, lat0): ``to_xy`` and ``to_lonlat``."""

    def __init__(self, lon0: float, lat0: float) -> None:
        self.lon0 = float(lon0)
        self.lat0 = float(lat0)
        # northing of the centre from the equator (so y is 0 there)
        self._y0 = _RECT * float(_forward(np.float64(0.0), np.radians(self.lat0))[0])

    @property
    def proj4(self) -> str:
        """The plane as a PROJ string (what :attr:`crs` is built from)."""
        return (f"+proj=tmerc +lat_0={self.lat0!r} +lon_0={self.lon0!r} +k=1 +x_0=0 "
                "+y_0=0 +ellps=WGS84 +units=m +no_defs")

    @cached_property
    def crs(self) -> CRS:
        """The plane as a pyproj CRS (for export to other tools)."""
        from pyproj import CRS

        return CRS.from_proj4(self.proj4)

    @classmethod
    def for_bbox(cls, min_lon: float, min_lat: float, max_lon: float, max_lat: float
                 ) -> LocalProjection:
        """Projection centred on a bounding box (the map's own, so distortion is smallest)."""
        return cls(0.5 * (min_lon + max_lon), 0.5 * (min_lat + max_lat))

    def to_xy(self, lon: ArrayLike, lat: ArrayLike):
        """(x, y) metres east/north of the centre; arrays in, arrays out, scalars in, floats out."""
        xi, eta = _forward(np.radians(np.asarray(lon, dtype=float) - self.lon0),
                           np.radians(np.asarray(lat, dtype=float)))
        return _like_input(_RECT * eta, lon), _like_input(_RECT * xi - self._y0, lat)

    def to_lonlat(self, x: ArrayLike, y: ArrayLike):
        """(lon, lat) in degrees WGS84 of plane coordinates (the inverse of :meth:`to_xy`;
        Karney 2011 eqs. 11 and 18 with the β series)."""
        xi = (np.asarray(y, dtype=float) + self._y0) / _RECT
        eta = np.asarray(x, dtype=float) / _RECT
        d_xi, d_eta = _sin_series(_BETA, xi, eta)
        xip, etap = xi - d_xi, eta - d_eta
        sinh_eta, cos_xi = np.sinh(etap), np.cos(xip)
        tau = _geodetic_tan(np.sin(xip) / np.hypot(sinh_eta, cos_xi))
        lon = self.lon0 + np.degrees(np.arctan2(sinh_eta, cos_xi))
        lon = np.where(lon > 180, lon - 360, np.where(lon < -180, lon + 360, lon))  # as PROJ
        return _like_input(lon, x), _like_input(np.degrees(np.arctan(tau)), y)

    def convergence(self, lon: float, lat: float) -> float:
        """Meridian convergence in radians at a point: grid heading − true heading (CCW)."""
        lon_r = math.radians(lon - self.lon0)
        return math.atan(math.tan(lon_r) * math.sin(math.radians(lat)))

    def __repr__(self) -> str:
        return f"LocalProjection(lon0={self.lon0:.6f}, lat0={self.lat0:.6f})"


class LinearisedProjection:
    """A :class:`LocalProjection` linearised around a reference point that follows the vehicle:
    the online engine's per-fix ``to_xy`` and per-output ``to_lonlat``, scalars only.

    A full transform per fix and per output costs more than the matching itself; over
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
        h = 1e-4
        xs, ys = self.projection.to_xy(np.array([lon, lon + h, lon]),
                                       np.array([lat, lat, lat + h]))
        (x0, x1, x2), (y0, y1, y2) = xs.tolist(), ys.tolist()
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
