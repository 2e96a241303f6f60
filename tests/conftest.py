import os
from pathlib import Path

import pytest

# shared/ lies beside the repository (../shared), in a developer's checkout and in CI's clone
SHARED = Path(os.environ.get("SSCT_SHARED_DIR", Path(__file__).resolve().parents[2] / "shared"))
SCENES = SHARED / "scenes"


ROOT = Path(__file__).resolve().parents[1]
TEST_CACHE = ROOT / ".cache" / "test-references"


@pytest.fixture(scope="session", autouse=True)
def _test_reference_cache():
    """Tests never read or fill the user's reference cache (subprocesses inherit this): they
    keep their own between runs, $SSCT_TEST_CACHE_DIR or .cache/test-references in the
    repository (ignored by git). Its keys hold everything a reference depends on, the
    reference code included (`reference.cache_key`), so a changed reference renders again."""
    os.environ["SSCT_CACHE_DIR"] = os.environ.get("SSCT_TEST_CACHE_DIR") or str(TEST_CACHE)
    yield


@pytest.fixture(scope="session")
def mi():
    import ssct_drjit
    return ssct_drjit.use_variant(os.environ.get("SSCT_TEST_VARIANT"))


@pytest.fixture(scope="session")
def shared_scenes():
    if not SCENES.is_dir():
        pytest.skip(f"third-party scenes not found at {SCENES} (../shared/scenes beside the repo, "
                    "or $SSCT_SHARED_DIR): the tests that read them are skipped")
    return SCENES


def skip_without_assets(name: str) -> None:
    """Skip (with the reason) a built-in scene that reads ../shared/scenes/assets where it is absent."""
    from ssct_drjit.scenes import assets_missing
    why = assets_missing(name)
    if why:
        pytest.skip(why)


def pytest_report_header(config):
    from ssct_drjit.base import llvm_target
    return f"LLVM target: {llvm_target.requested()} (${llvm_target.ENV_VAR}; `make test-isa` runs each)"


# what renders: Mitsuba's scene loading and rendering, and the suite's own render entry points
# (mitsuba.load_dict is checked by what it builds: the tracer's SSSR samples a Mitsuba GGX BSDF)
RENDER_ENTRY_POINTS = (("mitsuba", ("load_file", "load_string", "render")),
                       ("ssct_drjit.scenes", ("load_scene",)),
                       ("ssct_drjit.gbuffer", ("render_gbuffer", "render_layer1", "with_layer1")),
                       ("ssct_drjit.gbuffer.render", ("render_gbuffer", "render_layer1", "with_layer1")),
                       ("ssct_drjit.reference", ("render_reference", "get_reference")),
                       ("ssct_drjit.reference.render", ("render_reference",)),
                       ("ssct_drjit.reference.storage", ("render_reference", "get_reference")),
                       ("ssct_drjit.probe", ("render_probe", "get_probe")),
                       ("ssct_drjit.probe.bake", ("render_probe", "get_probe")))


class RenderCalled(AssertionError):
    """A test that must read committed inputs rendered something."""


@pytest.fixture
def no_mitsuba(monkeypatch, mi):
    """Every way to load a scene or render made to fail for the test's duration: the golden and
    threshold tests read committed inputs (tests/data) and must pass without them."""
    import importlib
    for module, names in RENDER_ENTRY_POINTS:
        m = importlib.import_module(module)
        for name in names:
            def fail(*a, _n=f"{module}.{name}", **k):
                raise RenderCalled(f"{_n} called: this test reads committed inputs and renders nothing")
            monkeypatch.setattr(m, name, fail)
    load_dict = mi.load_dict
    rendering = (mi.Scene, mi.Integrator, mi.Sensor, mi.Shape, mi.Emitter)

    def guarded_load_dict(d, *a, **k):
        obj = load_dict(d, *a, **k)
        if isinstance(obj, rendering):
            raise RenderCalled(f"mitsuba.load_dict built a {type(obj).__name__}: this test reads committed "
                               "inputs and renders nothing")
        return obj
    monkeypatch.setattr(importlib.import_module("mitsuba"), "load_dict", guarded_load_dict)
    yield
