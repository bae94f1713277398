"""`./dev bench compare`'s bookkeeping: best and median per side, the advantage's direction,
the JSON a later run compares against (no timing here: the values are given)."""

from __future__ import annotations

import json

from benchmarks.compare import Rows, print_deltas, print_table


def test_best_median_and_advantage(capsys):
    rows = Rows()
    for t, p in [(9.0, 12.0), (8.0, 13.0), (10.0, 11.0)]:
        rows.add("cpu", t, p, "µs", "lower")
    for t, p in [(100.0, 50.0), (120.0, 40.0)]:
        rows.add("speed", t, p, "msg/s", "higher")
    rows.add("lost", 0.0, 2.0, "%", "lower")
    rows.add("alone", 5.0, None, "×", "higher")
    s = rows.summary()
    assert s["cpu"]["trasse"] == {"best": 8.0, "median": 9.0, "runs": [9.0, 8.0, 10.0]}
    assert s["cpu"]["peer"]["best"] == 11.0 and s["cpu"]["advantage"] == 12.0 / 9.0
    assert s["speed"]["trasse"]["best"] == 120.0 and s["speed"]["advantage"] == 110.0 / 45.0
    assert s["lost"]["advantage"] is None and "peer" not in s["alone"]
    print_table(s)
    table = capsys.readouterr().out
    assert "trasse 0" in table and "1.33×" in table and "2.44×" in table

    baseline = {"date": "then", "summary": json.loads(json.dumps(s))}
    rows.add("cpu", 4.0, 12.0, "µs", "lower")  # medians now 8.5 (trasse) and 12.0 (peer)
    print_deltas(rows.summary(), baseline)
    deltas = capsys.readouterr().out
    assert "cpu: trasse 9 → 8.5 µs (-5.6 %); peer 12.0 → 12.0 µs (+0.0 %)" in deltas
