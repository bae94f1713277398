"""The turn test near an alternative in plain Python, as ``Hypotheses._turns_like_near`` had it
before ``matcher/online/_kernels.c`` (section 14, ``turns_like``) took its loop over: the
oracle ``tests/online/test_turn_oracle.py`` checks the C against, bit for bit."""

from __future__ import annotations

import math

from matcher.online.alternatives import Alternative, EdgeGeometryCache


def turns_like_near(geometry: EdgeGeometryCache, alt: Alternative, base: float,
                    turned: float, dr_heading: float | None, slacks: tuple[float, ...],
                    limit: float, max_mismatch: float) -> bool:
    """The route at the alternative's position plus some slack turned by ``turned`` (rad,
    within ``limit``) over the last ``base`` metres, and points within ``max_mismatch`` of
    ``dr_heading`` when that is given."""
    heading = geometry.heading
    remainder, tau = math.remainder, math.tau
    tail = alt.link
    for slack in slacks:
        s = alt.s + slack
        link = tail  # Alternative.locate(s)
        while link.parent is not None and link.start_s > s:
            link = link.parent
        h1 = heading(link.edge, min(max(s - link.start_s, 0.0), link.length))
        s0 = s - base
        if s0 > s:  # (a base below zero: locate from the route's end again)
            link = tail
        while link.parent is not None and link.start_s > s0:
            link = link.parent
        h0 = heading(link.edge, min(max(s0 - link.start_s, 0.0), link.length))
        if abs(remainder((h1 - h0) - turned, tau)) <= limit and (
                dr_heading is None or abs(remainder(h1 - dr_heading, tau))
                <= max_mismatch):
            return True
    return False
