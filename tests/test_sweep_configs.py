"""The tests' sweep-config builder (tests/sweep_configs.py): its TOML parses with tomllib and gives
back the values it was given; its default is a config `load_config` accepts."""
import tomllib

import pytest

from ssct_drjit.base.errors import SSCTError
from ssct_drjit.sweeps import load_config
from sweep_configs import GRID, sweep_toml, toml_value, write_sweep


def test_the_default_is_the_minimal_valid_config(tmp_path):
    assert tomllib.loads(sweep_toml()) == {"version": 1, "grid": {"scenes": ["spheres"], "filters": ["mip"]}}
    p = write_sweep(tmp_path)
    assert p == tmp_path / "s.toml"
    sweep = load_config(p)
    assert [(c.scene, c.filter) for c in sweep.configs] == [("spheres", "mip")]
    assert sweep.name == "s"


@pytest.mark.parametrize("value", [
    "spheres", "", 'quote " and \\ backslash', "tab\tnew\nline\x7f", "ünïcode ☃ 🙂", "a#b = [c]",
    0, -3, 10**12, 0.1, 2.0, -0.0, 1e-05, 0.0001, 1e16, 1.5e300, float("inf"), float("-inf"),
    True, False, [], [1, 2], ["ssct", "sssr"], [True, False], [[1, 2], ["a"]],
    {}, {"scene": "spheres", "roughness": 0.1}, {"odd key": 1, "x.y": [2.5]},
    [{"scene": "spheres", "roughness": 0.1}, {"scene": "corridor", "roughness": 0.2}],
])
def test_values_round_trip(value):
    assert tomllib.loads(f"v = {toml_value(value)}")["v"] == value


def test_nan_and_tuples_and_unwritable_values():
    import math
    assert math.isnan(tomllib.loads(f"v = {toml_value(float('nan'))}")["v"])
    assert tomllib.loads(f"v = {toml_value((16, 12))}")["v"] == [16, 12]
    for bad in (None, b"bytes", object(), {1: "not a string key"}):
        with pytest.raises(TypeError):
            toml_value(bad)


def test_every_section_and_top_level_key_round_trips():
    kw = dict(name="b", metrics=["relmse"], masks=["glossy", "onscreen"],
              grid={"roughness": [0.05, 0.2], "res": ["16x12"], "cone_mappings": ["ggx-energy"]},
              quality={"method": ["ssct", "sssr"], "rays": [1, 4], "probe_parallax": [True, False], "growth": 1.5},
              gbuffer={"direct_spp": 2, "albedo_spp": 4}, reference={"target_rel_error": 0.0001, "full_spp": 0},
              probe={"res": 16, "at": [0.0, 1.0, 2.5]}, path={"motion": "drift", "frames": 4, "step_px": 0.5})
    got = tomllib.loads(sweep_toml(**kw))
    assert got == {"version": 1, **kw, "grid": {**GRID, **kw["grid"]}}
    assert list(got)[:4] == ["version", "name", "metrics", "masks"]


def test_what_the_defaults_leave_out_or_replace():
    assert tomllib.loads(sweep_toml(version=2, grid={"scenes": None, "filters": ["box"]})) == \
        {"version": 2, "grid": {"filters": ["box"]}}
    frames = [{"scene": "spheres", "roughness": 0.1}]
    assert tomllib.loads(sweep_toml(grid={"frames": frames})) == {"version": 1, "grid": {"filters": ["mip"], "frames": frames}}
    both = tomllib.loads(sweep_toml(grid={"frames": frames, "scenes": ["spheres"]}))["grid"]
    assert both == {"scenes": ["spheres"], "filters": ["mip"], "frames": frames}
    assert tomllib.loads(sweep_toml(version=None, grid=None, gridd=dict(GRID), quality={})) == \
        {"gridd": dict(GRID), "quality": {}}
    assert tomllib.loads(sweep_toml(quality={"layers": None, "growth": 1.5})) == \
        {"version": 1, "grid": dict(GRID), "quality": {"growth": 1.5}}


def test_built_configs_load_and_defects_are_named(tmp_path):
    sweep = load_config(write_sweep(tmp_path, filename="c.toml", name="b", grid={"roughness": [0.1, 0.2], "res": ["16x12"]},
                                    quality={"max_steps": [50, 100]}, path={"motion": "drift", "frames": 4}))
    assert sweep.name == "b" and len(sweep.configs) == 4 and dict(sweep.configs[0].path)["motion"] == "drift"
    with pytest.raises(SSCTError, match=r"unknown section \[gridd\]"):
        load_config(write_sweep(tmp_path, grid=None, gridd=dict(GRID)))
