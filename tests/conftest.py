import os
from pathlib import Path

import pytest

# shared/ lies beside the repository (../shared), in a developer's checkout and in CI's clone
SHARED = Path(os.environ.get("SSCT_SHARED_DIR", Path(__file__).resolve().parents[2] / "shared"))
SCENES = SHARED / "scenes"


@pytest.fixture(scope="session", autouse=True)
def _private_reference_cache(tmp_path_factory):
    """Tests never read or fill the user's reference cache (subprocesses inherit this):
    a fresh one per session, or $SSCT_TEST_CACHE_DIR, a cache kept for tests only (the
    mutation bench shares one between its runs)."""
    own = os.environ.get("SSCT_TEST_CACHE_DIR")
    os.environ["SSCT_CACHE_DIR"] = own or str(tmp_path_factory.mktemp("reference-cache"))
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
