"""The compiled GNSS-only engine (``_kernels.fix_gnss_only``, ``epoch_gnss_only``, the light
epoch, the coordinate output, the match, route growth and position) against the same engine
run on the Python forms of all of them (tests/oracles/gnss_fix.py and the oracles it uses),
bit for bit: every output, the route, every diagnostic and the epoch count, on real Kubicka
tracks (re-initialisations, a revival in 00000016, fixes off the road in 00000081, a stop)
and on ones made hostile (receiver rejections, a jump, a standing car's jitter, repeated
times)."""

from __future__ import annotations

import math
import random

import pytest

import matcher.online.emit as emit_module
import matcher.online.hypotheses as hypotheses_module
from matcher.online.alternatives import Alternative, EdgeGeometryCache
from matcher.online.emit import Emit
from matcher.online.engine import OnlineMatcher
from matcher.roadmap import load_map
from matcher.roadmap.kubicka import load_kubicka_track
from tests.oracles import alternatives as alt_oracle
from tests.oracles import gnss_fix, gnss_match
from vehicle.records import FixQuality, GnssFix


def run(net, fixes: list[GnssFix]) -> tuple:
    engine = OnlineMatcher(net)
    outs = [o for f in fixes for o in engine.feed(f)]
    return (outs, engine.route(), [(d.t_ns, d.kind, d.message) for d in engine.diagnostics],
            engine.epochs)


def python_forms(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every compiled GNSS-only step replaced by its Python form."""
    monkeypatch.setattr(OnlineMatcher, "_fix_gnss_only",
                        lambda self, fix: gnss_fix.fix_gnss_only(self, fix))
    monkeypatch.setattr(hypotheses_module, "match_gnss_only", gnss_match.match_gnss_only)
    monkeypatch.setattr(hypotheses_module, "extend_alternatives",
                        alt_oracle.extend_alternatives)
    monkeypatch.setattr(Emit, "_output", lambda self, t_ns, alts, method, standing=False:
                        self._output_general(t_ns, alts, method, standing))
    monkeypatch.setattr(emit_module, "located_edges",
                        lambda alts: [a.locate(a.s)[0] for a in alts])
    monkeypatch.setattr(EdgeGeometryCache, "route_position",
                        lambda self, alt, s: alt_oracle.route_position(self, alt, s))
    monkeypatch.setattr(Alternative, "locate", alt_oracle.locate)
    monkeypatch.setattr(Alternative, "add_residual", gnss_match.add_residual)
    monkeypatch.setattr(emit_module, "_compass_deg",
                        lambda heading: float((90.0 - math.degrees(heading)) % 360.0))
    monkeypatch.setattr(EdgeGeometryCache, "position",
                        lambda self, e, offset: alt_oracle.position(self, e, offset))
    monkeypatch.setattr(EdgeGeometryCache, "segments", lambda self, e: self._segments.get(
        e) or self._segments.setdefault(e, alt_oracle.edge_sides(*self.get(e))))


def hostile(fixes: list[GnssFix], seed: int) -> list[GnssFix]:
    rng = random.Random(seed)
    out = []
    for k, f in enumerate(fixes):
        roll = rng.random()
        if roll < 0.03:
            out.append(GnssFix(f.t_ns, f.port, f.lat, f.lon, f.quality, hdop=9.0))
        elif roll < 0.05:
            out.append(GnssFix(f.t_ns, f.port, math.nan, f.lon, f.quality))
        elif roll < 0.07:
            out.append(GnssFix(f.t_ns, f.port, f.lat + 0.01, f.lon, f.quality))  # a jump
        elif roll < 0.09 and k:  # the car stands: the receiver's jitter
            for j in range(1, 4):
                out.append(GnssFix(f.t_ns + j * 10**8, f.port, f.lat + rng.gauss(0, 5e-6),
                                   f.lon + rng.gauss(0, 5e-6), f.quality))
            continue
        else:
            out.append(f)
    return out


@pytest.mark.shared
@pytest.mark.parametrize(("track", "seed"), [("00000033", None), ("00000008", None),
                                             ("00000015", None), ("00000016", None),
                                             ("00000081", None), ("00000017", 5),
                                             ("00000022", 6)])
def test_compiled_gnss_only_engine_is_the_python_one_to_the_bit(shared_data, monkeypatch,
                                                                 track, seed):
    folder = shared_data / "kubicka" / track
    net = load_map(folder)
    tr = load_kubicka_track(folder)
    fixes = [GnssFix(round(t * 1e9), "kubicka", float(lat), float(lon), FixQuality.GPS)
             for lon, lat, t in zip(tr.lon, tr.lat, tr.t, strict=True)]
    if seed is not None:
        fixes = hostile(fixes, seed)
    compiled = run(net, fixes)
    python_forms(monkeypatch)
    python = run(load_map(folder), fixes)
    assert compiled[0] == python[0]
    assert compiled[1:] == python[1:]
    assert len(compiled[0]) > 0.8 * len(fixes)
    if seed is not None:
        kinds = {d[1] for d in compiled[2]}
        assert {"gnss_hdop", "gnss_invalid", "gnss_jump"} <= kinds
