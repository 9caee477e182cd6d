"""The typed TOML mechanism (hilbase.params): each kind of key, each refusal with its one-line message."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from hilbase import params as hparams
from hilbase.errors import UserError
from hilbase.params import param


@dataclass(frozen=True, kw_only=True)
class Stop:
    at_s: float = param(lo=0.0, hi=100.0, unit="s", doc="required: no default")
    side: str = param("left", choices=("left", "right"), doc="a string choice")
    lane: int | None = param(None, choices=(-1, 0, 1), doc="an optional integer choice")
    hold: float | bool | None = param(None, doc="a number or a boolean")
    length_m: float = param(4.5, 2.0, 20.0, "m", "named otherwise in the file", key="body_length_m")

    def check(self) -> None:
        if self.hold is not None and self.lane is None:
            raise UserError("'hold' needs 'lane'")


@dataclass(frozen=True)
class Profile:
    t_s: tuple[float, ...] = param((0.0,), 0.0, None, "s", "breakpoints", increasing=True)
    v_mps: tuple[float, ...] = param((0.0,), 0.0, 70.0, "m/s", "any order")

    def check(self) -> None:
        if len(self.t_s) != len(self.v_mps):
            raise UserError("'t_s' and 'v_mps' must have the same length")


@dataclass(frozen=True, kw_only=True)
class Route:
    name: str = param(doc="required string")
    laps: int = param(1, 1, 10, "-", "an integer")
    note: str | None = None
    profile: Profile = Profile()
    stops: tuple[Stop, ...] = ()


GOOD = """
name = "ring"
laps = 3
[profile]
t_s = [0.0, 5, 10.0]
v_mps = [1.0, 2.0, 2.0]
[[stops]]
at_s = 10
side = "right"
lane = -1
hold = true
body_length_m = 5.0
[[stops]]
at_s = 20.0
hold = 2.5
lane = 0
"""


def _load(tmp_path, text):
    p = tmp_path / "route.toml"
    p.write_text(text)
    return hparams.load(Route, p)


def test_a_good_file_loads_with_every_kind_of_key(tmp_path):
    r = _load(tmp_path, GOOD)
    assert r.name == "ring" and r.laps == 3 and r.note is None
    assert r.profile == Profile((0.0, 5.0, 10.0), (1.0, 2.0, 2.0))
    assert isinstance(r.profile.t_s[1], float)
    assert r.stops == (Stop(at_s=10.0, side="right", lane=-1, hold=True, length_m=5.0),
                       Stop(at_s=20.0, lane=0, hold=2.5))
    assert _load(tmp_path, 'name = "bare"') == Route(name="bare")  # only the required key


@pytest.mark.parametrize("change, message", [
    (('name = "ring"', ""), "missing key 'name'"),
    (("at_s = 20.0", ""), "missing key 'stops[1].at_s'"),
    (("laps = 3", "laps = 2.5"), "'laps' must be an integer, got 2.5"),
    (("laps = 3", "laps = 11"), "'laps' = 11 is out of range [1, 10] -"),
    (('name = "ring"', "name = 1"), "'name' must be a string, got 1"),
    (('name = "ring"', 'name = "ring"\nnote = true'), "'note' must be a string, got True"),
    (("t_s = [0.0, 5, 10.0]", "t_s = [0.0, 10.0, 10.0]"), "'profile.t_s' breakpoints must be strictly increasing"),
    (("t_s = [0.0, 5, 10.0]", "t_s = []"), "'profile.t_s' must be a non-empty array, got []"),
    (("t_s = [0.0, 5, 10.0]", "t_s = 5.0"), "'profile.t_s' must be a non-empty array, got 5.0"),
    (("v_mps = [1.0, 2.0, 2.0]", "v_mps = [1.0, 80.0, 2.0]"),
     "'profile.v_mps[1]' = 80.0 is out of range [0.0, 70.0] m/s"),
    (("v_mps = [1.0, 2.0, 2.0]", 'v_mps = [1.0, "x", 2.0]'), "'profile.v_mps[1]' must be a number, got 'x'"),
    (("v_mps = [1.0, 2.0, 2.0]", "v_mps = [1.0, nan, 2.0]"), "'profile.v_mps[1]' must be finite, got nan"),
    (("v_mps = [1.0, 2.0, 2.0]", "v_mps = [1.0]"), "'profile.t_s' and 'profile.v_mps' must have the same length"),
    (('side = "right"', 'side = "up"'), "'stops[0].side' = 'up' is unknown; use one of: left, right"),
    (("lane = -1", "lane = 2"), "'stops[0].lane' = 2 is unknown; use one of: -1, 0, 1"),
    (("lane = -1", "lane = true"), "'stops[0].lane' must be an integer, got True"),
    (("hold = true", 'hold = "yes"'), "'stops[0].hold' must be a number or true or false, got 'yes'"),
    (("lane = 0", ""), "'stops[1].hold' needs 'stops[1].lane'"),
    (("body_length_m = 5.0", "body_length_m = 1.0"), "'stops[0].body_length_m' = 1.0 is out of range [2.0, 20.0] m"),
    (("body_length_m = 5.0", "length_m = 5.0"),
     "unknown key 'stops[0].length_m' (known: at_s, side, lane, hold, body_length_m)"),
    (('name = "ring"', 'name = "ri\\u001bng"'), "'name' contains the control character U+001B; remove it"),
])
def test_each_refusal_is_one_line_naming_the_full_key(tmp_path, change, message):
    assert change[0] in GOOD
    with pytest.raises(UserError) as e:
        _load(tmp_path, GOOD.replace(*change, 1))
    assert str(e.value) == f"{tmp_path / 'route.toml'}: {message}"


@pytest.mark.parametrize("text, message", [
    ('name = "ring"\nprofile = 1', "'profile' must be a table"),
    ('name = "ring"\nstops = [1]', "'stops' must be an array of tables ([[stops]])"),
    ('name = "ring"\n[[stops]]\nat_s = 1.0\n[stops.x]',
     "unknown key 'stops[0].x' (known: at_s, side, lane, hold, body_length_m)"),
])
def test_tables_must_be_tables(tmp_path, text, message):
    with pytest.raises(UserError) as e:
        _load(tmp_path, text)
    assert str(e.value) == f"{tmp_path / 'route.toml'}: {message}"


@dataclass(frozen=True)
class Grumpy:
    x: float = 1.0

    def check(self) -> None:
        raise UserError("something is off")


@dataclass(frozen=True)
class HoldsGrumpy:
    inner: Grumpy = Grumpy()


def test_a_check_naming_no_key_of_its_table_is_prefixed_with_the_table():
    with pytest.raises(UserError, match=r"^inner: something is off$"):
        hparams.from_mapping(HoldsGrumpy, {"inner": {"x": 2.0}})


def test_listing_names_keys_as_the_file_does():
    rows = {key: value for key, value, *_ in hparams.describe(Stop(at_s=1.0))}
    assert "body_length_m" in rows and "length_m" not in rows
