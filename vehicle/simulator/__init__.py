"""The drive simulator: routes on a road map, a kinematic car, sensor models, the logger's output.

Entry points: :func:`vehicle.simulator.simulate.simulate` (a :class:`Simulation` in memory),
:func:`vehicle.simulator.simulate.write_mcap` (a trasse recording with ground truth), the
presets of :mod:`vehicle.simulator.scenarios`, and the live bench of
:mod:`vehicle.simulator.live`; ``trasse simulate`` (:mod:`trasse.cli_simulate`) wraps them.
"""
