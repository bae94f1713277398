"""The one strict TOML validator: the wording both the profile and the daemon config rely on."""

from __future__ import annotations

import tomllib

import pytest

from vehicle.errors import ProfileError, UsageError
from vehicle.toml_tables import Table


def test_errors_name_file_table_and_key() -> None:
    data = tomllib.loads("[geometry]\nwheel_base_m = 2.6\nhalf_track = nan\n")
    geo = Table("car.toml", "", data, ProfileError, suggest_typos=True).sub("geometry")
    with pytest.raises(ProfileError, match=r"^car\.toml: \[geometry\]\.wheelbase_m: is required "
                                           r"\(found 'wheel_base_m': a typo\?\)$"):
        geo.positive("wheelbase_m")
    with pytest.raises(ProfileError, match=r"\[geometry\]\.half_track: must be > 0, not nan"):
        geo.positive("half_track")  # NaN fails every bound


def test_unknown_keys_and_ranges() -> None:
    t = Table("d.toml", "retention", {"min_free": 5, "n": -1}, UsageError)
    with pytest.raises(UsageError, match=r"^d\.toml: \[retention\]\.n: must be an integer ≥ 0"):
        t.integer("n")
    with pytest.raises(UsageError, match=r"\[retention\]\.min_free: unknown key \(a typo\?\)"):
        t.finish()
    with pytest.raises(UsageError, match=r"\[retention\]\.x: is required$"):  # no hint asked
        t.get("x")
