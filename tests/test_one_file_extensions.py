"""A new method with a setting of its own, or a new pre-filter, is one file, dropped into a copy
of the package: a method file's `Settings` become a TraceParams field with its check, a CLI
flag, a sweep key, a row column, a line of docs/methods.md's generated table and a setting the
numpy twin knows it does not read (other methods must leave it at its default); a pre-filter
file's record reaches the registry, the CLI's choices, the memory estimate and the trace."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

METHOD = '''"""SSCT with a gain of its own (a test method: the kernel is SSCT's)."""
from __future__ import annotations

from dataclasses import dataclass

from ..base.errors import SSCTError
from ..base.settings import setting
from . import ssct as _ssct

NAME = "ssct-gain"
HELP = "SSCT with a gain (test)"
RANK = 9
EXCLUSIVE = ("gain",)


@dataclass
class Settings:
    gain: float = setting(1.0, "ssct-gain: factor on the reflection")

    def check(self) -> None:
        if not self.gain > 0:
            raise SSCTError(f"gain: must be > 0, got {self.gain}")


def label(s, short: bool = False) -> str:
    return f"SSCT gain {s.gain:g}"


lanes, prepare, kernel, finish = _ssct.lanes, _ssct.prepare, _ssct.kernel, _ssct.finish
'''

PROBE = '''
import json, sys
from ssct_drjit.base.errors import SSCTError
from ssct_drjit.trace import TraceParams
from ssct_drjit.sweeps import QUALITY_KEYS
from ssct_drjit.testing import numpy_tracer
from ssct_drjit.report.docs import method_settings
out = {"fields": list(TraceParams.field_names()), "quality": list(QUALITY_KEYS),
       "unused": numpy_tracer.UNUSED.get("gain"), "docs": method_settings(None)}
errors = []
for kw in ({"method": "ssct-gain", "gain": -1.0}, {"gain": 2.0}):
    try:
        TraceParams(**kw).validate()
        errors.append("")
    except SSCTError as e:
        errors.append(str(e))
out["errors"] = errors
out["ok"] = TraceParams(method="ssct-gain", gain=2.0).validate().gain
print(json.dumps(out))
'''


def test_a_method_file_with_a_setting_of_its_own_is_all_it_takes(tmp_path):
    pkg = tmp_path / "ssct_drjit"
    shutil.copytree(ROOT / "ssct_drjit", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (pkg / "trace" / "ssct_gain.py").write_text(METHOD)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["fields"][-1] == "gain" and "gain" in out["quality"]      # a field, a sweep key (and a row column)
    assert out["unused"] == "method 'ssct-gain'"
    assert "`ssct-gain` | SSCT with a gain (test) | `gain` (1.0): ssct-gain: factor on the reflection" in out["docs"]
    assert out["errors"] == ["gain: must be > 0, got -1.0",
                             "gain: only method 'ssct-gain' reads it, not 'ssct' (got gain=2.0)"]
    assert out["ok"] == 2.0
    h = subprocess.run([sys.executable, "-m", "ssct_drjit.cli", "trace", "--help"], capture_output=True,
                       text=True, env=env, timeout=300, cwd=tmp_path)
    assert h.returncode == 0 and "--gain GAIN" in h.stdout, h.stderr[-2000:]
    m = subprocess.run([sys.executable, "-m", "ssct_drjit.cli", "methods"], capture_output=True, text=True,
                       env=env, timeout=300, cwd=tmp_path)
    assert m.returncode == 0 and "ssct-gain" in m.stdout and "own settings: gain" in m.stdout, m.stdout


FILTER = '''"""A test pre-filter: MIP's builds under another name and rank."""
from __future__ import annotations

from .levels import mip_texel_size
from .mip import mip_device, mip_edge_device, mip_edge_steps, mip_steps
from .record import FilterMethod

RECORDS = (FilterMethod("box", "Box", 9, mip_texel_size, lambda k: 0.0 if k == 0 else 2.0 ** (k - 1),
                        texels=lambda w, h, levels: 2.0 * w * h, device=mip_device, edge_device=mip_edge_device,
                        steps=mip_steps, edge_steps=mip_edge_steps),)
'''

FILTER_PROBE = '''
import json, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import ssct_drjit
ssct_drjit.use_variant()
from ssct_drjit.prefilter import PREFILTERS, question
from ssct_drjit.preflight import prefilter_texels
from ssct_drjit.trace import TraceParams, trace
from synthetic import box_scene
g = box_scene(32, 24)
box, mip = trace(g, TraceParams(filter="box")), trace(g, TraceParams(filter="mip"))
print(json.dumps({"names": list(PREFILTERS), "question": list(question()),
                  "texels": prefilter_texels("box", 32, 24),
                  "same": bool(np.array_equal(box.reflection, mip.reflection))}))
'''


def test_a_pre_filter_file_is_all_it_takes(tmp_path):
    """A new pre-filter is its own file in prefilter/ (its numpy twin aside): the registry, the
    CLI's choices, the memory estimate and the trace take it from its record."""
    pkg = tmp_path / "ssct_drjit"
    shutil.copytree(ROOT / "ssct_drjit", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (pkg / "prefilter" / "box.py").write_text(FILTER)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    r = subprocess.run([sys.executable, "-c", FILTER_PROBE, str(ROOT / "tests")], capture_output=True, text=True,
                       env=env, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["names"] == ["mip", "gaussian", "gaussian-pyramid", "box"] and out["question"] == ["mip", "gaussian"]
    assert out["texels"] == 2.0 * 32 * 24 and out["same"]         # MIP's builds: MIP's image
    h = subprocess.run([sys.executable, "-m", "ssct_drjit.cli", "trace", "--help"], capture_output=True,
                       text=True, env=env, timeout=300, cwd=tmp_path)
    assert h.returncode == 0 and "{mip,gaussian,gaussian-pyramid,box}" in h.stdout, h.stderr[-2000:]
