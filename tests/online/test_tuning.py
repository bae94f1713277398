"""Every number of the online engine and its gate lives in one documented config
(:class:`matcher.online.tuning.EngineTuning`, :class:`matcher.online.gating.GateConfig`), and a
value given there is the one the engine runs with."""

from __future__ import annotations

import ast
import dataclasses
import math
import re
from pathlib import Path

import pytest

import matcher.online.calibration as calibration_module
import matcher.online.config as config_module
import matcher.online.decision as decision_module
import matcher.online.emit as emit_module
import matcher.online.engine as engine_module
import matcher.online.fitting as fitting_module
import matcher.online.gating as gating_module
import matcher.online.gnss_offset as gnss_offset_module
import matcher.online.hypotheses as hypotheses_module
import matcher.online.state as state_module
import matcher.online.tuning as tuning_module
from matcher.evaluation.drives import drive_from_simulation
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.gating import GateConfig, GnssGate
from matcher.online.inputs import MeasurementDecoder
from matcher.online.tuning import EngineTuning
from matcher.roadmap import load_map
from vehicle.records import FixQuality, GnssFix
from vehicle.simulator.scenarios import get_scenario
from vehicle.simulator.simulate import simulate
from vehicle.town import write_town

_UPPER = re.compile(r"^_[A-Z][A-Z0-9_]*$")
#: the engine's modules: the façade, its config, and the parts it is made of
ENGINE_MODULES = [engine_module, config_module, state_module, fitting_module, decision_module,
                  hypotheses_module, emit_module, calibration_module, gnss_offset_module]


def _numeric(value: ast.expr) -> bool:
    """A number, or an expression with a number in it (math.radians(60.0), 25.0 + 30.0, a
    dict or tuple of numbers), or a value taken from elsewhere (DECISION.x)."""
    if isinstance(value, (ast.Attribute, ast.Name)):
        return True
    return any(isinstance(n, ast.Constant) and type(n.value) in (int, float)
               for n in ast.walk(value))


@pytest.mark.parametrize("module", [*ENGINE_MODULES, gating_module],
                         ids=lambda m: m.__name__.rpartition(".")[2])
def test_no_module_level_tunables(module) -> None:
    tree = ast.parse(Path(module.__file__).read_text())
    found = []
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else \
            [node.target] if isinstance(node, ast.AnnAssign) else []
        for t in targets:
            if isinstance(t, ast.Name) and _UPPER.match(t.id) and node.value is not None \
                    and _numeric(node.value):
                found.append(f"{t.id} (line {node.lineno})")
    assert not found, (f"module-level tunables in {module.__name__}: {found}; make them fields "
                       "of EngineTuning (matcher/online/tuning.py) or GateConfig")


def test_every_tuning_field_is_documented_and_used() -> None:
    """Each field has a ``#:`` comment (its own, or its group's just above), and the engine
    reads each one: no dead numbers. (The parts read the shared state as ``st``, the state's
    own code as ``self``.)"""
    source = "\n".join(Path(m.__file__).read_text() for m in ENGINE_MODULES)
    tuning_lines = Path(tuning_module.__file__).read_text().splitlines()
    names = [f.name for f in dataclasses.fields(EngineTuning)]
    assert len(names) >= 50
    unused = [n for n in names if not re.search(rf"\b(self|st)\._tuning\.{n}\b", source)]
    assert not unused, f"EngineTuning fields the engine never reads: {unused}"
    for n in names:
        k = next(i for i, ln in enumerate(tuning_lines) if ln.strip().startswith(f"{n}:"))
        while k > 0 and not tuning_lines[k - 1].strip().startswith("#:"):
            k -= 1
            assert re.match(r"\s+[a-z_0-9]+:", tuning_lines[k]), f"{n} has no #: comment"
        assert k > 0


def test_config_carries_the_tuning_and_stays_a_value() -> None:
    cfg = EngineConfig()
    assert cfg.tuning == EngineTuning()
    assert hash(cfg) == hash(EngineConfig())  # hashable, and equal configs hash alike
    other = EngineConfig(tuning=EngineTuning(dr_sigma_inflation=3.0))
    assert other != cfg
    assert dataclasses.asdict(other)["tuning"]["dr_sigma_inflation"] == 3.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.tuning.dr_sigma_inflation = 1.0  # type: ignore[misc]


@pytest.fixture(scope="module")
def gyro_wheel_drive(tmp_path_factory):
    path = write_town(tmp_path_factory.mktemp("town") / "town.osm")
    net = load_map(path)
    sim = simulate(net, get_scenario("gyro-wheel"), seed=3, duration_s=60.0, map_path=path)
    return net, drive_from_simulation(sim, net, "gyro-wheel")


def _run(net, d, start, tuning: EngineTuning):
    from matcher.evaluation.batch import start_for

    eng = OnlineMatcher(net, EngineConfig(start=start or start_for(d), tuning=tuning))
    decoder = MeasurementDecoder(d.profile)
    out = []
    for r in d.records:
        for m in decoder.decode(r):
            out.extend(eng.feed(m))
    return out


def test_a_tuning_field_given_in_the_config_changes_the_engine(gyro_wheel_drive) -> None:
    """Dead reckoning only, the reported along-track σ is the filter's times
    ``dr_sigma_inflation`` and nothing else reads it: tripling the default 2 makes every
    reported σ 1.5 times larger and leaves the positions as they were."""
    net, d = gyro_wheel_drive
    base = _run(net, d, None, EngineTuning())
    wide = _run(net, d, None, EngineTuning(dr_sigma_inflation=3.0))
    assert len(base) > 20 and len(wide) == len(base)
    assert all(m.method in ("dead_reckoning", "heading_image", "curvature_image") for m in base)
    assert [(m.lat, m.lon) for m in wide] == [(m.lat, m.lon) for m in base]
    for a, b in zip(base, wide, strict=True):
        assert b.along_sigma_m == pytest.approx(1.5 * a.along_sigma_m, rel=1e-12)


def test_a_gate_field_changes_the_gate() -> None:
    """The receiver's course gives the first fix its heading above ``min_course_speed_mps``
    (3 m/s by default); raised above the fix's speed, the fix has none."""
    fix = GnssFix(1_000_000_000, "gps", 48.0, 9.0, quality=FixQuality.DGPS, satellites=8,
                  hdop=1.0, speed_mps=10.0, course_deg=90.0)

    def to_xy(lon, lat):
        return (lon - 9.0) * 74_000.0, (lat - 48.0) * 111_000.0

    default = GnssGate(to_xy).fix(fix)
    assert default is not None and default.heading == pytest.approx(0.0, abs=1e-12)  # east
    strict = GnssGate(to_xy, GateConfig(min_course_speed_mps=12.0)).fix(fix)
    assert strict is not None and strict.heading is None
    assert math.isfinite(GateConfig().course_sigma_rad)
