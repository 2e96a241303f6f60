"""The sweeps wing: a TOML experiment config -> the configurations to run (`config`), what each
runs on (`units`), how it is scored (`score`), its row files and the table (`rows`), the dry run's
estimate (`estimate`), and the two executors: this process (`local.run_sweep`) and a Dask
cluster (`cluster.distributed_sweep`).

One row per (scene, roughness, resolution, filter, cone mapping, quality settings, metric,
mask). Each configuration's rows are written as one file (`rows/<config_id>.json`, via a
temporary file and a rename) the moment it finishes, so a killed sweep, run again, computes
only the configurations that have no file, and the final table (Parquet + CSV, rebuilt from
the row files) has neither duplicates nor gaps. A configuration's group (scene, roughness,
resolution) names its frame (`frame_spec`): one GBuffer and reference shared by every
configuration of the group. With a `[path]` section every configuration is a camera path
instead (`paths`): its group's unit is the path's frames (a `paths.PathSpec`), its rows hold
the still metrics' mean, 95th percentile and max over the frames and the temporal metrics, and
beside its row file it writes paths/<config_id>.webp (the video) and .json (per-frame curves).
"""
from .config import (CONFIG_VERSION, GRID_KEYS, QUALITY_KEYS, TOP_LEVEL, Config, Sweep, irrelevant_keys,
                     load_config)
from .estimate import CALIBRATION_PATH_FRAMES, CALIBRATION_PIXELS, dry_run
from .local import run_sweep
from .rows import build_table, current_names, plan, prepare_outdir, status, write_rows
from .score import ConfigOutput, budget_columns, config_rows, path_reference_columns, score_config, score_path_config
from .units import code_version, config_params, frame_spec, prepare_group, still_spec

__all__ = ["CONFIG_VERSION", "GRID_KEYS", "QUALITY_KEYS", "TOP_LEVEL", "Config", "Sweep", "irrelevant_keys",
           "load_config", "CALIBRATION_PATH_FRAMES", "CALIBRATION_PIXELS", "dry_run", "run_sweep", "build_table",
           "current_names", "plan", "prepare_outdir", "status", "write_rows", "ConfigOutput", "budget_columns", "config_rows",
           "path_reference_columns", "score_config", "score_path_config", "code_version", "config_params",
           "frame_spec", "prepare_group", "still_spec"]
