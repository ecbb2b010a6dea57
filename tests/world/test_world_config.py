"""Configuration: clear errors naming the key, and every shipped scenario loads."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from core.config import Config, ConfigError, from_dict, load
from world.state import init_state

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))


@pytest.mark.parametrize("data,key", [
    ({"world": {"grid": -5}}, "world.grid"),
    ({"world": {"grid": 0}}, "world.grid"),
    ({"world": {"grid": "big"}}, "world.grid"),
    ({"world": {"grid": 64.0}}, "world.grid"),
    ({"world": {"ticks": True}}, "world.ticks"),
    ({"train": {"fusion_lambda": 1.5}}, "train.fusion_lambda"),
    ({"train": {"fusion_lambda": -0.1}}, "train.fusion_lambda"),
    ({"fire": {"humidity_pct": 150}}, "fire.humidity_pct"),
    ({"fire": {"humidity_pct": math.nan}}, "fire.humidity_pct"),
    ({"fire": {"wind_speed_ms": "fast"}}, "fire.wind_speed_ms"),
    ({"pheromone": {"evap_fire": 1.0}}, "pheromone.evap_fire"),
    ({"pheromone": {"evap_cov": 0.0}}, "pheromone.evap_cov"),
    ({"vegetation": {"density": 1.2}}, "vegetation.density"),
    ({"vegetation": {"kind": "jungle"}}, "vegetation.kind"),
    ({"terrain": {"kind": "cliff"}}, "terrain.kind"),
    ({"drones": {"return_when_empty": 1}}, "drones.return_when_empty"),
    ({"drones": {"count": -1}}, "drones.count"),
    ({"fire": {"colour": "red"}}, "fire.colour"),
    ({"world": {"ignitions": [[5, 5], [64, 3]], "grid": 64}}, "world.ignitions"),
    ({"world": {"ignitions": [[5, -1]], "grid": 64}}, "world.ignitions"),
    ({"world": {"ignitions": [[5, 5, 5]]}}, "world.ignitions"),
    ({"world": {"ignitions": -3}}, "world.ignitions"),
    ({"vegetation": {"fuel_factor": {"grass": 1.0, "shrub": 1.0}}}, "vegetation.fuel_factor"),
    ({"vegetation": {"burn_ticks": {"grass": 0, "shrub": 5, "forest": 5}}}, "vegetation.burn_ticks"),
    ({"train": {"hidden": [64, 0]}}, "train.hidden"),
])
def test_bad_values_raise_config_error_naming_the_key(data, key):
    with pytest.raises(ConfigError) as err:
        from_dict(data)
    assert key in str(err.value)


def test_unknown_section_is_named():
    with pytest.raises(ConfigError, match="weather"):
        from_dict({"weather": {"rain": 1}})
    with pytest.raises(ConfigError, match="weather"):
        Config().replace(weather={"rain": 1})


def test_replace_validates_and_does_not_mutate():
    cfg = Config()
    with pytest.raises(ConfigError, match="world.grid"):
        cfg.replace(world={"grid": "big"})
    new = cfg.replace(world={"grid": 64}, fire={"humidity_pct": 10})
    assert new.world.grid == 64 and cfg.world.grid == 300
    assert new.fire.humidity_pct == 10.0 and isinstance(new.fire.humidity_pct, float)


def test_load_reports_missing_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[world\ngrid = 3")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load(bad)
    wrong = tmp_path / "wrong.toml"
    wrong.write_text("[fire]\nhumidity_pct = 150\n")
    with pytest.raises(ConfigError, match="fire.humidity_pct"):
        load(wrong)


def test_load_overrides_skip_none_and_win_over_the_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[world]\ngrid = 80\nticks = 33\n")
    cfg = load(f, {"world": {"grid": 90, "ticks": None}, "drones": {"count": None}})
    assert cfg.world.grid == 90 and cfg.world.ticks == 33 and cfg.drones.count == Config().drones.count


def test_too_many_drones_for_the_base_is_a_config_error():
    cfg = Config().replace(world={"grid": 40, "ignitions": 0}, drones={"count": 200, "base_radius": 3.0})
    with pytest.raises(ConfigError, match="drones.count"):
        init_state(cfg, 0)


def test_defaults_match_the_paper():
    cfg = Config()
    assert (cfg.world.grid, cfg.world.ticks, cfg.drones.count) == (300, 600, 50)
    assert (cfg.drones.detect_radius, cfg.drones.suppress_radius, cfg.drones.payload) == (3, 2, 40)
    assert (cfg.heuristic.w_cov, cfg.heuristic.w_fire, cfg.heuristic.w_sep) == (1.0, 2.0, 10.0)
    assert cfg.pheromone.cap == 5.0 and cfg.train.fusion_lambda == 0.5


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.name for p in SCENARIOS])
def test_every_scenario_loads_with_its_values(path):
    cfg = load(path)
    assert isinstance(cfg, Config)
    data = tomllib.loads(path.read_text())
    assert data, path
    for section, values in data.items():
        for key, value in values.items():
            assert getattr(getattr(cfg, section), key) == value, f"{section}.{key}"


def test_scenarios_are_present():
    names = {p.name for p in SCENARIOS}
    assert {"default.toml", "incline.toml", "wet_day.toml"} <= names
