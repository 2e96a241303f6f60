"""The standard set's committed table (reports/standard/) is made on the frames `ssct export
--standard` writes: bench/configs/standard.toml holds exchange.STANDARD's frames, resolution and
GBuffer/reference settings (the same frame keys, so the same references), and every built-in
method; the [grid] `frames` key it needs refuses what it cannot read."""
from pathlib import Path

import pytest

from ssct_drjit.outside import exchange
from ssct_drjit.base.errors import SSCTError
from ssct_drjit.sweeps import load_config
from ssct_drjit.sweeps.units import frame_spec
from ssct_drjit.trace.methods import registry
from sweep_configs import write_sweep

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bench" / "configs" / "standard.toml"


def test_the_standard_config_is_the_exported_set():
    sweep = load_config(CONFIG)
    assert sweep.name == "standard"      # reports/standard/, by the reports' naming
    keys = [frame_spec(sweep, c).key for c in sweep.configs]
    assert sorted(set(keys)) == sorted(s.key for s in exchange.STANDARD.specs())
    pairs = {(c.scene, c.roughness) for c in sweep.configs}
    assert pairs == set(exchange.STANDARD.frames)


def test_the_standard_config_runs_every_built_in_method():
    sweep = load_config(CONFIG)
    builtin = {n for n, m in registry().items() if m.source == "built-in"}
    assert builtin <= {dict(c.quality).get("method", "ssct") for c in sweep.configs}


def _write(tmp_path, **grid) -> Path:
    """A [grid] of these keys (`frames` in place of the default scenes), filter mip, at 32x24."""
    return write_sweep(tmp_path, grid={**grid, "res": ["32x24"]})


def test_grid_frames_are_pairs_not_a_product(tmp_path):
    sweep = load_config(_write(tmp_path, frames=[{"scene": "spheres", "roughness": 0.1},
                                                 {"scene": "corridor", "roughness": 0.2}]))
    assert [(c.scene, c.roughness) for c in sweep.configs] == [("spheres", 0.1), ("corridor", 0.2)]


def test_a_single_grid_value_reads_as_a_list_of_one(tmp_path):
    sweep = load_config(_write(tmp_path, scenes="spheres", roughness=0.1))
    assert [(c.scene, c.roughness) for c in sweep.configs] == [("spheres", 0.1)]


@pytest.mark.parametrize("grid, says", [
    ({"frames": [{"scene": "spheres", "roughness": 0.1}], "scenes": ["spheres"]}, "replaces"),
    ({"frames": [{"scene": "spheres"}]}, "frames[0]"),
    ({"frames": []}, "non-empty 'frames'"),
    ({"frames": 5}, "non-empty 'frames'"),
    ({"frames": [{"scene": "spheres", "roughness": 2.0}]}, "[0, 1]"),
    ({"frames": [{"scene": "nowhere.xml", "roughness": 0.1}]}, "nowhere.xml"),
])
def test_grid_frames_errors_name_the_key(tmp_path, grid, says):
    with pytest.raises(SSCTError, match=None) as e:
        load_config(_write(tmp_path, **grid))
    assert says in str(e.value) and "\n" not in str(e.value)


def test_the_standard_config_runs_every_built_in_pre_filter():
    from ssct_drjit.prefilter import PREFILTERS
    sweep = load_config(CONFIG)
    assert set(PREFILTERS) <= {c.filter for c in sweep.configs}


def test_the_standard_report_section_names_every_frame():
    import pandas as pd

    from ssct_drjit.report.standard import is_standard, standard_md
    df = pd.read_parquet(ROOT / "reports" / "standard" / "results.parquet")
    assert is_standard(df) and not is_standard(df[df.scene != "spheres"])
    md = standard_md(df)
    for spec in exchange.STANDARD.specs():
        assert f"| {exchange.frame_id(spec)} |" in md          # the folder names `ssct export --standard` writes


def test_a_median_cell_states_its_own_n_where_frames_lack_its_mask():
    """One frame (veach-plates) has no onscreen value: the onscreen median is over 12 frames,
    and says so, while the row's n counts 13."""
    import pandas as pd

    from ssct_drjit.report.standard import standard_md
    df = pd.read_parquet(ROOT / "reports" / "standard" / "results.parquet")
    on = df[(df.metric == "relmse") & (df["mask"] == "onscreen")]
    assert set(on[on.value.isna()].scene) == {"veach-plates"}          # the frame without onscreen pixels
    row = next(ln for ln in standard_md(df).splitlines() if ln.startswith("| SSCT mip |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "13"
    assert cells[3].endswith("(n 12)") and "(n " not in cells[2]
