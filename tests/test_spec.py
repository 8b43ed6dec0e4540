"""Arena files: the shipped facts, and every validation error by its message."""
from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest

from iaes_jax.arena import SpecError, builtin_arenas, load_arena, parse_arena

ENVS = Path(__file__).resolve().parents[1] / "envs"


def epuck_doc() -> dict:
    with open(ENVS / "webots_epuck.toml", "rb") as fh:
        return tomllib.load(fh)


def test_builtin_arenas_are_listed_and_load():
    arenas = builtin_arenas()
    assert {"webots_epuck", "firebird_v"} <= set(arenas)
    for name in arenas:
        assert load_arena(name).name == name


def test_webots_facts_are_encoded():
    spec = load_arena("webots_epuck")
    assert spec.size == (1.5, 1.5)
    assert [b.center for b in spec.boxes] == [(0.8809, 0.9961), (0.7688, 0.5589), (0.2711, 0.5337)]
    assert [b.size for b in spec.boxes] == [(0.1, 0.1)] * 3
    assert spec.boxes[0].angle == pytest.approx(1.0472, abs=1e-4)
    assert spec.light_position == (0.7349, 0.7785, 0.65)
    assert spec.light_intensity == 1.6 and spec.light_attenuation == (0.0, 0.0, 1.0)
    assert (spec.robot_radius, spec.wheel_radius, spec.axle, spec.max_wheel_speed) == (0.037, 0.02, 0.052, 6.28)
    assert spec.control_period == 0.3 and spec.substeps == 10
    assert spec.ir_lookup.values[0] == 4095 and spec.ir_lookup.inputs[-1] == 0.07
    assert [s.name for s in spec.ir_sensors] == ["ps6", "ps0", "ps1"]
    assert spec.ir_kind == "proximity" and spec.light_kind == "brightness"


def test_firebird_facts_and_kinds():
    spec = load_arena("firebird_v")
    assert spec.size == (2.0, 2.0) and spec.boxes == ()
    assert spec.light_position[:2] == (1.0, 1.0)
    assert spec.ir_lookup.inputs[-1] == 0.8
    assert spec.light_lookup.values == (255.0, 0.0)
    assert spec.ir_kind == "distance" and spec.light_kind == "darkness"
    assert "robot.radius" in spec.assumed


def test_a_path_works_where_a_name_does(tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text((ENVS / "webots_epuck.toml").read_text())
    assert load_arena(str(path)).boxes == load_arena("webots_epuck").boxes


def test_unknown_arena_name():
    with pytest.raises(SpecError, match=r"unknown arena 'nowhere': expected one of .*webots_epuck"):
        load_arena("nowhere")


def test_missing_file():
    with pytest.raises(SpecError, match=r"missing\.toml: no such arena file"):
        load_arena("missing.toml")


def test_not_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("name = \n")
    with pytest.raises(SpecError, match=r"bad\.toml: not valid TOML"):
        load_arena(path)


def _error(doc) -> str:
    with pytest.raises(SpecError) as info:
        parse_arena(doc, "arena.toml")
    return str(info.value)


def test_unknown_key_is_a_typo():
    doc = epuck_doc()
    doc["robot"]["raduis"] = 0.03
    assert re.match(r"arena\.toml: unknown key 'robot\.raduis': expected one of axle, max_wheel_speed, "
                    r"radius, wheel_radius", _error(doc))


def test_unknown_top_level_key():
    doc = epuck_doc()
    doc["lights"] = {}
    assert "unknown key 'lights'" in _error(doc)


def test_missing_key():
    doc = epuck_doc()
    del doc["light"]["intensity"]
    assert _error(doc) == "arena.toml: missing key 'light.intensity'"


def test_box_outside_the_arena():
    doc = epuck_doc()
    doc["boxes"][1]["center"] = [1.48, 0.5]
    msg = _error(doc)
    assert msg.startswith("arena.toml: key 'boxes[1].center': expected a box inside the arena [0, 1.5] x [0, 1.5]")


def test_negative_radius():
    doc = epuck_doc()
    doc["robot"]["radius"] = -0.01
    assert _error(doc) == "arena.toml: key 'robot.radius': expected a number > 0, got -0.01"


def test_non_monotonic_lookup_inputs():
    doc = epuck_doc()
    doc["ir"]["lookup"][3][0] = 0.001
    assert "key 'ir.lookup': expected a monotonic lookup table: distance (m) strictly increasing" in _error(doc)


def test_non_monotonic_lookup_values():
    doc = epuck_doc()
    doc["ir"]["lookup"][4][1] = 5000.0
    assert "key 'ir.lookup': expected a monotonic lookup table: values all non-increasing" in _error(doc)


def test_lookup_row_shape():
    doc = epuck_doc()
    doc["light_sensor"]["lookup"] = [[1.0, 4095.0]]
    assert "key 'light_sensor.lookup': expected a list of at least 2 rows" in _error(doc)


def test_wrong_type():
    doc = epuck_doc()
    doc["timing"]["substeps"] = 2.5
    assert _error(doc) == "arena.toml: key 'timing.substeps': expected an integer >= 1, got 2.5"


def test_too_few_substeps_for_the_speed():
    doc = epuck_doc()
    doc["timing"]["substeps"] = 1
    assert "key 'timing.substeps': expected enough sub-steps" in _error(doc)


def test_sensor_off_the_body():
    doc = epuck_doc()
    doc["ir"]["sensors"][0]["position"] = [0.1, 0.0]
    assert "key 'ir.sensors[0].position': expected a point on the body" in _error(doc)


def test_exactly_three_ir_sensors():
    doc = epuck_doc()
    doc["ir"]["sensors"].pop()
    assert "key 'ir.sensors': expected exactly 3 IR sensors" in _error(doc)


def test_assumed_names_real_keys():
    doc = epuck_doc()
    doc["assumed"].append("robot.colour")
    assert "key 'assumed': expected names of keys of this file, got 'robot.colour'" in _error(doc)


def test_light_must_hang_above_the_floor():
    doc = epuck_doc()
    doc["light"]["position"] = [0.7, 0.7, 0.0]
    assert "key 'light.position': expected a point above the arena" in _error(doc)


def test_angles_are_stored_in_radians():
    spec = load_arena("webots_epuck")
    assert spec.ir_sensors[0].angle == pytest.approx(math.radians(49.0))
