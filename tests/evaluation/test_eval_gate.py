"""The evaluation gates GNSS fixes with the one gate of ``trasse match``
(:class:`matcher.online.gating.GnssGate`), fed as the engine feeds it, so its gate pass rates
and its ``wheel-dgps`` / ``wheel-gps`` measurements are those of the matcher it scores; and
the simulated receivers pass that gate's 0.5 m increment test as often as the dissertation's
did (8.2.3: 40 % of the urban GPS epochs; 8.2.4: 62 % of the DGPS fixes)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from matcher.evaluation.batch import SEED_GATE, gate_fixes, measured_for
from matcher.evaluation.drives import drive_from_simulation
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.gating import GateConfig
from matcher.online.inputs import MeasurementDecoder
from vehicle.simulator.scenarios import get_scenario
from vehicle.simulator.simulate import simulate


def _drive(town, config: str, seed: int, duration_s: float = 150.0):
    path, net = town
    sim = simulate(net, get_scenario(config), seed=seed, duration_s=duration_s, map_path=path)
    return drive_from_simulation(sim, net, f"{config}-{seed}")


def _engine_gate(d, gate: GateConfig) -> tuple[int, list[tuple[int, str]]]:
    """The engine of ``trasse match`` over the drive, record by record: what its gate
    accepted and rejected (fix time, reason)."""
    engine = OnlineMatcher(d.net, EngineConfig(gate=gate))
    decoder = MeasurementDecoder(d.profile)
    diagnostics = []
    for record in d.records:
        for m in decoder.decode(record):
            engine.feed(m)
        diagnostics += [(g.t_ns, g.kind) for g in engine.diagnostics if g.kind.startswith("gnss_")]
        engine.diagnostics.clear()
    # a fix the gate re-anchors on is first found inconsistent, then accepted after all
    reanchored = {t for t, kind in diagnostics if kind == "gnss_reanchor"}
    return engine.gate.accepted, [(t, k) for t, k in diagnostics if t not in reanchored]


@pytest.mark.parametrize(("config", "corrected"), [("wheel-gps", False), ("wheel-dgps", True)])
@pytest.mark.parametrize("adaptive", [False, True])
def test_the_evaluation_gates_every_fix_as_trasse_match_does(town, config, corrected,
                                                              adaptive) -> None:
    d = _drive(town, config, seed=2)
    gate = replace(SEED_GATE, adaptive_increment=adaptive)
    outcome = gate_fixes(d, corrected, gate)
    accepted, rejected = _engine_gate(d, replace(gate, require_correction=corrected))
    assert len(outcome.rejected_by) == d.fix_t_s.size > 100
    assert int(outcome.accepted.sum()) == accepted > 5
    # fix by fix, the same verdict for the same reason
    valid_t = [f.t_ns for f in d.gnss_fixes if np.isfinite(f.lat) and np.isfinite(f.lon)]
    mine = [(t, r) for t, r in zip(valid_t, outcome.rejected_by, strict=True) if r]
    theirs = [(t, r) for t, r in rejected if t in set(valid_t)]
    assert mine == theirs
    assert outcome.counts().get("gnss_increment", 0) > 0


def test_gated_measurements_are_the_fixes_the_gate_accepts(town) -> None:
    d = _drive(town, "wheel-gps", seed=1)  # (seed 2: 7 fixes of 146 accepted, too few to say)
    outcome = gate_fixes(d, corrected=False)
    meas = measured_for(d, "wheel-gps")
    assert meas is not None
    # every measured position is an accepted fix (standstill keeps one of each stop)
    accepted = set(zip(d.fix_x[outcome.accepted].tolist(), d.fix_y[outcome.accepted].tolist(),
                       strict=True))
    assert meas.xy.shape[0] >= 10
    assert all((x, y) in accepted for x, y in meas.xy.tolist())


def test_simulated_receivers_pass_the_increment_test_as_in_the_dissertation(town) -> None:
    """Pooled over nine town drives of 4 minutes with the cheap wheels: GPS with SA near 40 %,
    DGPS near 62 % (the simulated receivers' calibration, vehicle/sensors/gnss.py). One drive
    says little: its share depends on its few correction drop-outs and SA's slow dither
    (DGPS 55–92 %, GPS 30–50 % per drive)."""
    rates: dict[str, list[tuple[float, int]]] = {"wheel-gps": [], "wheel-dgps": []}
    for seed in range(1, 10):
        for config in rates:
            o = gate_fixes(_drive(town, config, seed, 240.0), corrected=config == "wheel-dgps")
            rates[config].append((o.increment_pass_rate, len(o.rejected_by)))
    pooled = {c: sum(r * n for r, n in v) / sum(n for _r, n in v) for c, v in rates.items()}
    assert 0.33 <= pooled["wheel-gps"] <= 0.45, pooled
    assert 0.53 <= pooled["wheel-dgps"] <= 0.68, pooled
