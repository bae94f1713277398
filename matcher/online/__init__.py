"""The online matcher: the engine the appliance runs while driving, and on files.

Data flows one way: :mod:`~matcher.online.source` (recording → records) →
:mod:`~matcher.online.inputs` (CAN through the vehicle profile → odometry, yaw rate; fixes) →
:mod:`~matcher.online.gating` (GNSS plausibility, fusion, dead reckoning; diss. 8.2.3–8.2.4) →
:mod:`~matcher.online.engine` (route alternatives over a sliding window, profile and coordinate
matching, route decision; ch. 6, 8.4.3) → :mod:`~matcher.online.outputs` (MCAP, CSV, GeoJSON,
route).
:mod:`~matcher.online.timeref` estimates the clock relations between streams (8.1).
"""
