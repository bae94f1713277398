"""Foxglove's well-known messages for the map: ``foxglove.LocationFix`` and ``foxglove.GeoJSON``.

Pure functions from trasse's records to the JSON objects of Foxglove's published schemas
(foxglove-sdk ``schemas/jsonschema``; registered in :data:`vehicle.layout.JSON_SCHEMAS`), so
Foxglove's Map panel draws the matched position (``/match/fix``), the simulated truth
(``/truth/fix``) and the matched route with the candidate roads near the car
(``/match/route``) beside the raw fixes, without knowing trasse's own schemas.

* Covariance (ENU, m², row major): the matcher's σ along the road (``along_sigma_m``, §6.1)
  and across it, rotated by the road's heading. The matcher is two-dimensional, so the
  vertical variance is 0 and the type is ``APPROXIMATED`` (1), not ``KNOWN``.
* ``heading`` is radians clockwise from north (Foxglove's convention, the compass bearing);
  ``velocity`` is ENU m/s where a speed is known (the truth).
* ``metadata`` carries what the Raw Messages panel should show beside the position (way,
  edge, method, decided…) as Foxglove's key/value pairs (strings).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from vehicle.records import MatchedPosition, TruthPose

_NS = 1_000_000_000
#: foxglove.PositionCovarianceType
UNKNOWN, APPROXIMATED, DIAGONAL_KNOWN, KNOWN = 0, 1, 2, 3
#: colours (foxglove.Color, 0..1) the Map panel draws each topic in
MATCH_COLOR = {"r": 0.0, "g": 0.75, "b": 0.25, "a": 1.0}
TRUTH_COLOR = {"r": 0.1, "g": 0.35, "b": 1.0, "a": 1.0}

LatLon = tuple[float, float]


def timestamp(t_ns: int) -> dict[str, int]:
    """foxglove ``time``: whole seconds and nanoseconds (both non-negative)."""
    if t_ns < 0:
        raise ValueError(f"Foxglove time cannot be negative: {t_ns} ns")
    return {"sec": t_ns // _NS, "nsec": t_ns % _NS}


def enu_covariance(heading_deg: float | None, along_sigma_m: float,
                   cross_sigma_m: float) -> list[float]:
    """3×3 ENU covariance (row major) of σ ``along`` the heading and ``cross`` to it; without a
    heading the larger σ is taken in every horizontal direction."""
    a2, c2 = along_sigma_m ** 2, cross_sigma_m ** 2
    if heading_deg is None or not math.isfinite(heading_deg):
        v = max(a2, c2)
        return [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, 0.0]
    h = math.radians(heading_deg)
    ue, un = math.sin(h), math.cos(h)  # along the road: compass heading → east, north
    ee = a2 * ue * ue + c2 * un * un
    nn = a2 * un * un + c2 * ue * ue
    en = (a2 - c2) * ue * un
    return [ee, en, 0.0, en, nn, 0.0, 0.0, 0.0, 0.0]


def _pairs(meta: Mapping[str, Any]) -> list[dict[str, str]]:
    return [{"key": k, "value": "" if v is None else str(v)} for k, v in meta.items()]


def location_fix(t_ns: int, lat: float, lon: float, *, frame_id: str, altitude_m: float = 0.0,
                 covariance: Sequence[float] | None = None,
                 covariance_type: int = APPROXIMATED, heading_deg: float | None = None,
                 speed_mps: float | None = None, color: Mapping[str, float] | None = None,
                 metadata: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A ``foxglove.LocationFix`` JSON object; optional fields only where they are known."""
    if covariance is None:
        covariance, covariance_type = [0.0] * 9, UNKNOWN
    if len(covariance) != 9:
        raise ValueError(f"position_covariance needs 9 values, got {len(covariance)}")
    msg: dict[str, Any] = {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "latitude": float(lat),
        "longitude": float(lon),
        "altitude": float(altitude_m),
        "position_covariance": [float(x) for x in covariance],
        "position_covariance_type": int(covariance_type),
    }
    if heading_deg is not None and math.isfinite(heading_deg):
        msg["heading"] = math.radians(heading_deg % 360.0)
        if speed_mps is not None and math.isfinite(speed_mps):
            h = math.radians(heading_deg)
            msg["velocity"] = {"x": speed_mps * math.sin(h), "y": speed_mps * math.cos(h),
                               "z": 0.0}
    if color is not None:
        msg["color"] = {k: float(color[k]) for k in ("r", "g", "b", "a")}
    if metadata:
        msg["metadata"] = _pairs(metadata)
    return msg


def matched_fix(m: MatchedPosition, cross_sigma_m: float, *,
                frame_id: str = "match") -> dict[str, Any]:
    """``/match/fix``: the matched position with its along/cross-track σ as covariance."""
    return location_fix(
        m.t_ns, m.lat, m.lon, frame_id=frame_id,
        covariance=enu_covariance(m.heading_deg, m.along_sigma_m, cross_sigma_m),
        covariance_type=APPROXIMATED, heading_deg=m.heading_deg, color=MATCH_COLOR,
        metadata={"way_id": m.way_id, "edge_id": m.edge_id, "s_m": f"{m.s_m:.3f}",
                  "along_sigma_m": f"{m.along_sigma_m:.3f}",
                  "cross_sigma_m": f"{cross_sigma_m:.3f}", "method": m.method,
                  "decided": str(m.decided).lower(), "p": f"{m.p:.4f}",
                  "confidence": f"{m.confidence:.3f}", "alternatives": m.alternatives})


def truth_fix(pose: TruthPose, *, frame_id: str = "truth") -> dict[str, Any]:
    """``/truth/fix``: the simulated true position (exact: covariance 0, ``KNOWN``)."""
    return location_fix(
        pose.t_ns, pose.lat, pose.lon, frame_id=frame_id, covariance=[0.0] * 9,
        covariance_type=KNOWN, heading_deg=pose.heading_deg, speed_mps=pose.speed_mps,
        color=TRUTH_COLOR,
        metadata={"way_id": pose.way_id, "s_m": f"{pose.s_m:.3f}",
                  "speed_mps": f"{pose.speed_mps:.3f}"})


@dataclass(frozen=True, slots=True)
class RoadLine:
    """One road piece to draw: its points (lat, lon) and what it is on the map."""

    points: Sequence[LatLon]
    edge_id: int | None = None
    way_id: int | None = None


def _line(points: Sequence[LatLon], properties: dict[str, Any]) -> dict[str, Any]:
    if len(points) < 2:
        raise ValueError("a road line needs at least two points")
    return {"type": "Feature", "properties": properties,
            "geometry": {"type": "LineString",
                         # GeoJSON (RFC 7946) is longitude first
                         "coordinates": [[float(lon), float(lat)] for lat, lon in points]}}


def route_geojson(route: Iterable[RoadLine], candidates: Iterable[RoadLine] = ()
                  ) -> dict[str, Any]:
    """``/match/route``: a ``foxglove.GeoJSON`` message, a FeatureCollection of the matched
    route's edges (``role`` ``route``) and the candidate roads near the car (``candidate``)."""
    features = [_line(r.points, {"role": "route", "edge_id": r.edge_id, "way_id": r.way_id,
                                 "style": {"color": "#00c040", "weight": 6, "opacity": 0.8}})
                for r in route]
    features += [_line(c.points, {"role": "candidate", "edge_id": c.edge_id,
                                  "way_id": c.way_id,
                                  "style": {"color": "#ff9900", "weight": 3, "opacity": 0.6}})
                 for c in candidates]
    collection = {"type": "FeatureCollection", "features": features}
    return {"geojson": json.dumps(collection, separators=(",", ":"), allow_nan=False)}
