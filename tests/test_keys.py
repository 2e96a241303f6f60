"""One owner of content keys and the cache layout (ssct_drjit/base/keys.py): a reference's and a
probe's key hold the code their pixels depend on, and every reader and writer of the cache
uses the same layout."""
import numpy as np

from ssct_drjit.base import keys


def test_digest_is_canonical_json():
    assert keys.digest({"b": 1, "a": [1, 2]}) == keys.digest({"a": [1, 2], "b": 1})
    assert len(keys.digest([1], 16)) == 16 and keys.digest([1]) != keys.digest([2])


def test_probe_and_reference_keys_hold_the_integrators_code(mi, monkeypatch):
    """The probe renders with the reference's integrator (reference/integrator.py): a change there
    gives probes new keys as it gives references."""
    from ssct_drjit.pipeline import CI_GBUFFER, FrameSpec, prepare_frame
    from ssct_drjit.probe import ProbeParams, probe_key
    from ssct_drjit.reference import ReferenceParams, cache_key
    assert all("reference/integrator.py" in keys.CACHED[k].code for k in ("probe", "reference"))
    g = prepare_frame(FrameSpec("dome", 0.1, (8, 6), gbuffer=CI_GBUFFER), with_reference=False,
                      with_probe=False).gbuffer
    before = (probe_key(g, ProbeParams(), g.camera.origin), cache_key(g, ReferenceParams()))
    real = keys.PACKAGE

    class Edited:             # ssct_drjit/ with the integrator changed by one byte
        def __truediv__(self, name):
            p = real / name
            if name != "reference/integrator.py":
                return p
            return type("F", (), {"read_bytes": lambda self: p.read_bytes() + b"#"})()
    monkeypatch.setattr(keys, "PACKAGE", Edited())
    after = (probe_key(g, ProbeParams(), g.camera.origin), cache_key(g, ReferenceParams()))
    assert after[0] != before[0] and after[1] != before[1]


def test_every_module_in_a_key_exists():
    for c in keys.CACHED.values():
        missing = [m for m in c.code if not (keys.PACKAGE / m).is_file()]
        assert not missing, f"{c.name}'s key names modules that do not exist: {missing}"


def test_the_layout_is_the_one_every_reader_and_writer_uses(tmp_path):
    ref = keys.location("reference", "abcdef", tmp_path)
    assert ref == tmp_path / "ab" / "abcdef"
    assert keys.files("probe", "abcdef", tmp_path) == [tmp_path / "probes" / "ab" / "abcdef.exr"]
    assert not keys.is_cached("reference", "abcdef", tmp_path)
    ref.mkdir(parents=True)
    for p in keys.files("reference", "abcdef", tmp_path):
        p.write_bytes(b"x")
    assert keys.is_cached("reference", "abcdef", tmp_path)
    assert np.all([p.parent == ref for p in keys.files("reference", "abcdef", tmp_path)])
