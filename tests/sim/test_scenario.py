import tomllib

import pytest

from fieldcount.config import from_mapping
from fieldcount.errors import ConfigError, InputFileError, ScenarioError
from fieldcount.sim import Scenario, load_scenario

SHIPPED = ["calm", "windy", "dense", "young", "demo"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_load(name):
    sc = load_scenario(name)
    assert sc.name == name


def test_scenarios_keep_their_stated_difficulty():
    windy, dense, young = load_scenario("windy"), load_scenario("dense"), load_scenario("young")
    assert windy.flight.gust_deg >= 3.0 and windy.video.blur_fraction >= 0.15
    assert windy.gnss.fix_type == 3 and windy.orchard.weeds_per_ha >= 2000
    assert dense.orchard.tree_spacing_m <= 3.2 and dense.orchard.sizes.large_range_m[1] >= 3.6
    lo, hi = young.orchard.sizes.small_range_m
    assert lo <= 0.8 and hi <= 1.5 and young.orchard.sizes.small == 1.0
    assert load_scenario("calm").gnss.fix_type == 6


@pytest.mark.parametrize("name", SHIPPED)
def test_scenario_toml_round_trip(name):
    sc = load_scenario(name)
    back = from_mapping(Scenario, tomllib.loads(sc.to_toml()), source="round trip")
    assert back == sc


def test_replace_validates():
    sc = load_scenario("demo")
    assert sc.replace(orchard={"rows": 2}).orchard.rows == 2
    with pytest.raises(ConfigError, match="orchard.rows"):
        sc.replace(orchard={"rows": 0})


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("[orchard]\nrowz = 3\n", "unknown key 'orchard.rowz'"),
        (
            "[flight]\naltitude_m = 1.0\n",
            "key 'flight.altitude_m': expected a number in [3.0, 500.0]",
        ),
        ("[orchard.sizes]\nsmall = 0.5\n", "key 'orchard.sizes.large'"),
        ("[telemetry]\nboot_utc = 'yesterday'\n", "key 'telemetry.boot_utc'"),
        ("[video]\nwidth = 640\n", "key 'video.height'"),
        ("seed = -1\n", "key 'seed'"),
    ],
)
def test_bad_scenarios_fail_with_one_line_naming_the_key(tmp_path, text, fragment):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert str(p) in msg and fragment in msg and "\n" not in msg


def test_missing_scenario_file(tmp_path):
    with pytest.raises(InputFileError, match="no such file"):
        load_scenario(tmp_path / "nope.toml")
