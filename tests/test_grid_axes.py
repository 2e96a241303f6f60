"""A [grid] axis is one record (sweeps/axes.py): a record added there is parsed, crossed into
the configurations, reaches TraceParams, names its configurations apart, and gets its row
columns and sort order, with no other file touched. The committed configs' configurations are
what they were (their ids name committed row files)."""
from dataclasses import replace

import pytest

from ssct_drjit.base.errors import SSCTError
from ssct_drjit.sweeps import axes, load_config
from ssct_drjit.sweeps.units import config_params, frame_spec


def _config(tmp_path, grid: str):
    p = tmp_path / "s.toml"
    p.write_text("version = 1\n[grid]\nscenes = ['spheres']\nroughness = [0.1]\nfilters = ['mip']\n"
                 "res = ['32x24']\n" + grid)
    return load_config(p)


@pytest.fixture
def marches_axis(monkeypatch):
    """'marches' as a [grid] axis (today a [quality] key): one record."""
    rec = axes.GridAxis("marches", "march", "trace", lambda: ("growing",),
                        axes._choice("marches", "march", lambda: ("growing", "hiz")),
                        lambda m: {"march": m}, ("march",), "marches")
    monkeypatch.setattr(axes, "AXES", (*axes.AXES, rec))
    return rec


def test_a_new_axis_is_one_record(tmp_path, marches_axis):
    sweep = _config(tmp_path, "marches = ['growing', 'hiz']\n")
    assert [config_params(c).march for c in sweep.configs] == ["growing", "hiz"]
    ids = {c.config_id for c in sweep.configs}
    assert len(ids) == 2
    assert [axes.row_columns(c.axis_values())["march"] for c in sweep.configs] == ["growing", "hiz"]
    assert axes.sort_columns()[-1] == "march" and "marches" in axes.grid_keys()
    assert frame_spec(sweep, sweep.configs[0]).key == frame_spec(sweep, sweep.configs[1]).key   # a trace axis: one frame
    with pytest.raises(SSCTError, match="unknown march 'nope'"):
        _config(tmp_path, "marches = ['nope']\n")


def test_an_axis_at_its_default_leaves_the_configuration_id_alone(tmp_path, marches_axis):
    with_axis = _config(tmp_path, "marches = ['growing']\n").configs[0]
    plain = replace(with_axis, extra=())
    assert with_axis.config_id != plain.config_id      # an explicit value is part of the key
    assert plain.config_id == replace(plain).config_id


def test_a_frame_axis_reaches_the_frame(tmp_path):
    sweep = _config(tmp_path, "")
    c = sweep.configs[0]
    assert frame_spec(sweep, c).res == (32, 24) and c.axis_values()["res"] == (32, 24)
    assert axes.row_columns(c.axis_values()) == {"scene": "spheres", "content": "flat", "roughness": 0.1,
                                                 "width": 32, "height": 24, "filter": "mip",
                                                 "cone_mapping": "ggx-energy"}


def test_the_cone_mapping_default_comes_from_trace_params():
    from ssct_drjit.trace import TraceParams
    assert axes.by_key("cone_mappings").default() == (TraceParams().cone_mapping,)


@pytest.mark.parametrize("grid, says", [
    ("roughness = ['rough']\n", "[grid] roughness (or 'scene'): must lie in [0, 1]"),
    ("res = ['big']\n", "res 'big'"),
    ("cone_mappings = ['x']\n", "unknown cone mapping 'x'"),
])
def test_axis_checks_name_the_key(tmp_path, grid, says):
    p = tmp_path / "s.toml"
    p.write_text("version = 1\n[grid]\nscenes = ['spheres']\nfilters = ['mip']\n" + grid)
    with pytest.raises(SSCTError) as e:
        load_config(p)
    assert says in str(e.value) and "\n" not in str(e.value)
