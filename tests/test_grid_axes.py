"""A [grid] axis is one record (sweeps/axes.py): a record added there is parsed, crossed into
the configurations, reaches TraceParams, names its configurations apart, and gets its row
columns and sort order, with no other file touched. The committed configs' configurations are
what they were (their ids name committed row files)."""
from dataclasses import replace
from pathlib import Path

import pytest
from sweep_configs import write_sweep

from ssct_drjit.base.errors import SSCTError
from ssct_drjit.sweeps import axes, load_config
from ssct_drjit.sweeps.units import config_params, frame_spec

ROOT = Path(__file__).resolve().parents[1]


def _config(tmp_path, **grid):
    return load_config(write_sweep(tmp_path, grid={"roughness": [0.1], "res": ["32x24"], **grid}))


@pytest.fixture
def marches_axis(monkeypatch):
    """'marches' as a [grid] axis (today a [quality] key): one record."""
    rec = axes.GridAxis("marches", "march", "trace", lambda: ("growing",),
                        axes._choice("marches", "march", lambda: ("growing", "hiz")),
                        lambda m: {"march": m}, ("march",), "marches")
    monkeypatch.setattr(axes, "AXES", (*axes.AXES, rec))
    return rec


def test_a_new_axis_is_one_record(tmp_path, marches_axis):
    sweep = _config(tmp_path, marches=["growing", "hiz"])
    assert [config_params(c).march for c in sweep.configs] == ["growing", "hiz"]
    ids = {c.config_id for c in sweep.configs}
    assert len(ids) == 2
    assert [axes.row_columns(c.axis_values())["march"] for c in sweep.configs] == ["growing", "hiz"]
    assert axes.sort_columns()[-1] == "march" and "marches" in axes.grid_keys()
    assert frame_spec(sweep, sweep.configs[0]).key == frame_spec(sweep, sweep.configs[1]).key   # a trace axis: one frame
    with pytest.raises(SSCTError, match="unknown march 'nope'"):
        _config(tmp_path, marches=["nope"])


def test_an_axis_a_config_does_not_name_leaves_its_configuration_id_alone(tmp_path, monkeypatch):
    before = _config(tmp_path).configs[0]
    rec = axes.GridAxis("marches", "march", "trace", lambda: ("growing",),
                        axes._choice("marches", "march", lambda: ("growing", "hiz")),
                        lambda m: {"march": m}, ("march",), "marches")
    monkeypatch.setattr(axes, "AXES", (*axes.AXES, rec))
    after = _config(tmp_path).configs[0]
    assert after.config_id == before.config_id and after.axis_values()["march"] == "growing"
    with_axis = _config(tmp_path, marches=["growing"]).configs[0]
    plain = replace(with_axis, extra=())
    assert with_axis.config_id != plain.config_id      # an explicit value is part of the key


@pytest.mark.parametrize("name", sorted(p.parent.name for p in (ROOT / "reports").glob("*/results.parquet")))
def test_the_committed_configs_name_their_committed_rows(name):
    """Each committed report's rows are the configurations its bench config makes today (their
    ids name the row files a resumed sweep keeps)."""
    import pandas as pd
    sweep = load_config(ROOT / "bench" / "configs" / f"{name}.toml")    # scenes without their assets left out
    rows = set(pd.read_parquet(ROOT / "reports" / name / "results.parquet", columns=["config_id"]).config_id)
    ids = {c.config_id for c in sweep.configs}
    assert ids and ids <= rows, f"{len(ids - rows)} of {len(ids)} configurations name no committed row"


def test_a_frame_axis_reaches_the_frame(tmp_path):
    sweep = _config(tmp_path)
    c = sweep.configs[0]
    assert frame_spec(sweep, c).res == (32, 24) and c.axis_values()["res"] == (32, 24)
    assert axes.row_columns(c.axis_values()) == {"scene": "spheres", "content": "flat", "roughness": 0.1,
                                                 "width": 32, "height": 24, "filter": "mip",
                                                 "cone_mapping": "ggx-energy"}


def test_the_cone_mapping_default_comes_from_trace_params():
    from ssct_drjit.trace import TraceParams
    assert axes.by_key("cone_mappings").default() == (TraceParams().cone_mapping,)


@pytest.mark.parametrize("grid, says", [
    ({"roughness": ["rough"]}, "[grid] roughness (or 'scene'): must lie in [0, 1]"),
    ({"res": ["big"]}, "res 'big'"),
    ({"cone_mappings": ["x"]}, "unknown cone mapping 'x'"),
])
def test_axis_checks_name_the_key(tmp_path, grid, says):
    with pytest.raises(SSCTError) as e:
        load_config(write_sweep(tmp_path, grid=grid))
    assert says in str(e.value) and "\n" not in str(e.value)
