"""The shortcuts that keep a start without GNSS inside its epoch budget give the very bits of
the code they replace: per-edge cached headings against ``EdgeGeometryCache.position``, the
one-loop turn test against :meth:`_turns_like` at each slack, and the memos of the route
headings and of the measured profile's last curve against a fresh computation, at every
call on a real Monaco drive from a start 15 m off."""

from __future__ import annotations

import math

import pytest

from matcher.online.alternatives import EdgeGeometryCache
from matcher.online.profilefit import last_curve_end
from tests.online.monaco_start import MAP, started_drive


@pytest.fixture(scope="module")
def monaco(shared_data):
    from matcher.roadmap import load_map

    path = shared_data / "osm" / MAP
    return path, load_map(path)


def test_cached_heading_is_position_heading_bit_for_bit(monaco):
    _path, net = monaco
    geo = EdgeGeometryCache(net)
    checked = 0
    for e in range(0, int(net.edge_length.size), 7):
        oo = net.edge_point_offsets(e)
        offsets = [-1.0, 0.0, float(oo[-1]) + 1.0, math.nan]
        offsets += [float(o) for o in oo] + [float(o) for o in 0.5 * (oo[1:] + oo[:-1])]
        for o in offsets:
            h = geo.heading(e, o)
            ref = geo.position(e, o)[2]
            assert h == ref or (math.isnan(h) and math.isnan(ref)), (e, o)
            checked += 1
    assert checked > 1000


def test_fast_paths_equal_their_references_on_a_drive_without_gnss(monaco, tmp_path):
    engine, drive = started_drive(*monaco, tmp_path)
    hyp, fit = engine.hyp, engine.fit
    outcomes: list[bool] = []
    fast_turn, fast_headings, fast_curve_end = (hyp._turns_like_near, fit._route_headings,
                                                fit._last_curve_end)

    def turn(alt, base, turned, dr_heading):
        got = fast_turn(alt, base, turned, dr_heading)
        ref = any(hyp._turns_like(alt, alt.s + slack, base, turned, dr_heading)
                  for slack in hyp.state._tuning.turn_slacks_m)
        assert got == ref
        outcomes.append(got)
        return got

    hits = []

    def headings(links):
        before = getattr(fit, "_headings_memo", None)
        size = -1 if before is None else len(before)
        got = fast_headings(links)
        memo = fit._headings_memo
        hits.append(memo is before and len(memo) == size)  # taken from the memo
        fit._headings_memo = {}
        ref = fast_headings(links)  # made afresh
        fit._headings_memo = memo
        for a, b in zip(got, ref, strict=True):
            assert (a is None and b is None) or a.tobytes() == b.tobytes()
        return got

    def curve_end(measured, method):
        got = fast_curve_end(measured, method)
        assert got == last_curve_end(measured[0], measured[1], method == "curvature")
        return got

    hyp._turns_like_near, fit._route_headings, fit._last_curve_end = turn, headings, curve_end
    epochs = sum(len(engine.feed(m)) for m in drive)
    assert epochs > 50
    # both verdicts of the turn test were compared, and routes did share a chain's headings
    assert len(outcomes) > 500 and any(outcomes) and not all(outcomes)
    assert sum(hits) > 10
