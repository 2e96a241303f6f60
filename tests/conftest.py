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


def pytest_report_header(config):
    from ssct_drjit import llvm_target
    return f"LLVM target: {llvm_target.requested()} (${llvm_target.ENV_VAR}; `make test-isa` runs each)"
