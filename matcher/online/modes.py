"""The names of the engine's matching methods and fix modes, apart from the engine.

Each command's parser offers them as choices (:mod:`matcher.online.settings`); importing the
engine for two tuples of names would cost every ``--help`` the engine's imports.
"""

from __future__ import annotations

__all__ = ["FIX_MODES", "METHODS"]

#: ``EngineConfig.method``: auto, or one image forced (see :mod:`matcher.online.engine`)
METHODS = ("auto", "heading", "curvature", "coordinates")
#: ``EngineConfig.fix_mode``: fixes drive the matching, or are one more observation (dr)
FIX_MODES = ("gnss", "dr")
