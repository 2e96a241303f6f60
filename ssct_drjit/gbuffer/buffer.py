"""The GBuffer: what SSCT reads, exported from Mitsuba through its AOV machinery.

All arrays are HxW (scalars) or HxWx3, float32, row 0 at the top of the image.
Geometry is in view space (Mitsuba camera space: x left, y up, z forward, see camera.py).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Camera
from ..base.errors import SSCTError
from ..base.exr import read_exr, write_exr

RGB = ("R", "G", "B")
XYZ = ("X", "Y", "Z")

# channel layer -> component suffixes ('' for a single channel), in file order
LAYERS: dict[str, tuple[str, ...]] = {
    "depth": ("",),
    "normal": XYZ,
    "emission": RGB,
    "direct": RGB,
    "glossy_albedo": RGB,
    "roughness": ("",),
    "f0": RGB,
    "albedo": RGB,
}

# the second layer (`render_gbuffer(layers=2)`): channel "layer1.<name>[.<c>]"
LAYER1: dict[str, tuple[str, ...]] = {
    "depth": ("",),
    "normal": XYZ,
    "direct": RGB,
}
LAYER1_PREFIX = "layer1."

NORMAL_TOLERANCE = 1e-3   # | |n| - 1 | allowed on surface pixels


def channel_names(layer: str, comps: tuple[str, ...] | None = None) -> list[str]:
    comps = LAYERS[layer] if comps is None else comps
    return [layer if not c else f"{layer}.{c}" for c in comps]


@dataclass
class Layer1:
    """The second surface along each pixel-centre camera ray: the next hit behind layer 0
    (what depth peeling gives a rasteriser). View space, like layer 0.

    `direct` is the direct light the surface reflects toward the side its normal faces
    (its outside): a back face (the far side of a closed object) is seen by reflected rays
    from outside, never by the camera."""
    depth: np.ndarray          # HxW view-space z, inf where the ray leaves the scene after layer 0
    normal: np.ndarray         # HxWx3 unit shading normal, view space, as the scene orients it (not flipped)
    direct: np.ndarray         # HxWx3 direct illumination reflected to the outside (no emission)

    def slab_back(self, camera: Camera, depth0: np.ndarray) -> np.ndarray:
        """HxW depth of the back of layer 0's slab where layer 1 closes it: where layer 1 is a
        back face (normal pointing away from the camera) behind a layer-0 surface; +inf
        elsewhere (no layer 1, or a front face of another object: the `thickness` rule then).
        The tracer applies the same rule on the device (`trace.skips.upload`)."""
        px, py = camera.pixel_grid()
        d = camera.pixel_to_view(px, py, np.ones_like(depth0, dtype=np.float64))
        back = np.sum(self.normal.astype(np.float64) * d, axis=-1) > 0
        ok = np.isfinite(self.depth) & np.isfinite(depth0) & (depth0 > 0) & (self.depth > depth0) & back
        return np.where(ok, self.depth, np.inf).astype(np.float32)


@dataclass
class GBuffer:
    """One frame's GBuffer (view space, linear radiance)."""
    depth: np.ndarray          # HxW view-space z (scene units), inf where no surface
    normal: np.ndarray         # HxWx3 unit shading normal, view space; 0 where no surface
    emission: np.ndarray       # HxWx3 emitted radiance toward the camera
    direct: np.ndarray         # HxWx3 direct illumination reflected toward the camera (no emission)
    glossy_albedo: np.ndarray  # HxWx3 directional albedo of the glossy+delta reflection lobe
    roughness: np.ndarray      # HxW GGX alpha of the glossy lobe, 0 where none
    f0: np.ndarray             # HxWx3 specular reflectance at normal incidence, 0 where no lobe
    albedo: np.ndarray         # HxWx3 directional albedo of the diffuse lobe
    camera: Camera
    scene: dict = field(default_factory=dict)   # {'hash':..., 'name':..., 'overrides':{...}}
    meta: dict = field(default_factory=dict)    # sample counts, seed, timings
    layer1: Layer1 | None = None                # the second layer (render_gbuffer(layers=2)), or None

    @property
    def layers(self) -> int:
        return 1 if self.layer1 is None else 2

    @property
    def height(self) -> int:
        return self.depth.shape[0]

    @property
    def width(self) -> int:
        return self.depth.shape[1]

    @property
    def surface_mask(self) -> np.ndarray:
        return np.isfinite(self.depth) & (self.depth > 0)

    @property
    def glossy_mask(self) -> np.ndarray:
        """Pixels with a glossy (or mirror) reflection lobe.

        Decided by F0 (deterministic) as well as the sampled albedo: with few albedo samples a
        GGX lobe can draw only below-horizon directions (weight 0) at a glossy pixel."""
        return self.surface_mask & ((self.glossy_albedo.max(axis=-1) > 0) | (self.f0.max(axis=-1) > 0))

    def layer(self, name: str) -> np.ndarray:
        return getattr(self, name)

    def channels(self) -> dict[str, np.ndarray]:
        out = {}
        for layer, comps in LAYERS.items():
            a = self.layer(layer)
            if comps == ("",):
                out[layer] = a
            else:
                for i, c in enumerate(comps):
                    out[f"{layer}.{c}"] = a[..., i]
        if self.layer1 is not None:
            for layer, comps in LAYER1.items():
                a = getattr(self.layer1, layer)
                for name, i in zip(channel_names(LAYER1_PREFIX + layer, comps), range(len(comps))):
                    out[name] = a if comps == ("",) else a[..., i]
        return out

    def content_key(self) -> str:
        """Hex digest of what the tracer reads: every channel's bytes, shape and dtype, both
        layers, and the camera. Two GBuffers share a key only if their content is equal, so a
        per-process cache keyed by it (a pre-filter, an exact rung) can never hand one frame's
        result to another. Computed on each call (about 1 ms per MB of channels)."""
        import hashlib
        h = hashlib.blake2b(digest_size=16)
        for name, a in sorted(self.channels().items()):
            a = np.ascontiguousarray(a)
            h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
            h.update(a.data)
        h.update(self.camera.to_json().encode())
        return h.hexdigest()

    def view_positions(self) -> np.ndarray:
        """HxWx3 view-space surface points (inf where no surface)."""
        px, py = self.camera.pixel_grid()
        return self.camera.pixel_to_view(px, py, self.depth)


def save_gbuffer(g: GBuffer, path: str | Path) -> Path:
    """Write `g` as one multi-channel EXR (atomic: temporary file, then rename)."""
    attrs = {
        "ssct.camera": g.camera.to_json(),
        "ssct.scene": json.dumps(g.scene),
        "ssct.meta": json.dumps(g.meta),
    }
    return write_exr(path, g.channels(), attrs)


def load_gbuffer(path: str | Path) -> GBuffer:
    """Read a GBuffer EXR and validate it; errors name the file and the channel."""
    path = Path(path)
    channels, header = read_exr(path)
    if "ssct.camera" not in header:
        raise SSCTError(f"{path}: header attribute 'ssct.camera' is missing (not an ssct GBuffer?)")
    camera = Camera.from_json(str(header["ssct.camera"]), where=f"{path}: ssct.camera")
    shape = (camera.height, camera.width)
    # An external GBuffer may lack glossy_albedo: it is then looked up in the GGX albedo
    # table (brdf_table) from roughness, f0 and the view angle, if those are present.
    albedo_from_table = (not any(n in channels for n in channel_names("glossy_albedo"))
                         and all(n in channels for n in channel_names("roughness") + channel_names("f0")))
    layers = {}
    for layer in LAYERS:
        if layer == "glossy_albedo" and albedo_from_table:
            continue
        for name in channel_names(layer):
            if name not in channels:
                raise SSCTError(f"{path}: channel '{name}' is missing")
        layers[layer] = _read_layer(path, channels, channel_names(layer), shape, float32=layer == "depth")
    depth = layers["depth"]
    _check_geometry(path, "", depth, layers["normal"])
    if albedo_from_table:
        layers["glossy_albedo"] = table_glossy_albedo(camera, depth, layers["normal"],
                                                      layers["roughness"], layers["f0"])
    for layer in LAYERS:
        if layer != "depth" and np.isinf(layers[layer]).any():
            raise SSCTError(f"{path}: channel '{layer}' has Inf values")
    try:
        scene = json.loads(str(header.get("ssct.scene", "{}")))
        meta = json.loads(str(header.get("ssct.meta", "{}")))
    except ValueError as e:
        raise SSCTError(f"{path}: header attribute 'ssct.scene'/'ssct.meta' is not JSON ({e})") from None
    if albedo_from_table:
        meta["glossy_albedo_source"] = "table"
    layer1 = _load_layer1(path, channels, shape)
    return GBuffer(camera=camera, scene=scene, meta=meta, layer1=layer1, **layers)


def _read_layer(path: Path, channels: dict, names: list[str], shape, float32: bool = False) -> np.ndarray:
    """The channels `names` of a file as one float32 HxW (or HxWxC) array: shape, dtype
    (float16 allowed unless `float32`) and NaN checked, errors naming file and channel."""
    arrays = []
    for name in names:
        a = channels[name]
        if a.shape != shape:
            raise SSCTError(f"{path}: channel '{name}' has shape {a.shape}, camera says {shape}")
        if a.dtype not in (np.float32, np.float16) or (float32 and a.dtype != np.float32):
            want = "float32" if float32 else "float32 or float16"
            raise SSCTError(f"{path}: channel '{name}' is {a.dtype}, expected {want}")
        nan = int(np.isnan(a).sum())
        if nan:
            raise SSCTError(f"{path}: channel '{name}' has {nan} NaN pixel(s)")
        arrays.append(a.astype(np.float32))
    return arrays[0] if len(arrays) == 1 else np.stack(arrays, axis=-1)


def _check_geometry(path: Path, prefix: str, depth: np.ndarray, normal: np.ndarray) -> None:
    """Depth > 0 or +inf; unit normals where depth is finite (channel names with `prefix`)."""
    bad = int(((depth <= 0) | (np.isinf(depth) & (depth < 0))).sum())
    if bad:
        raise SSCTError(f"{path}: channel '{prefix}depth' has {bad} pixel(s) <= 0 (expected > 0 or +inf)")
    norm = np.linalg.norm(normal, axis=-1)
    bad = int((np.abs(norm - 1) > NORMAL_TOLERANCE)[np.isfinite(depth)].sum())
    if bad:
        raise SSCTError(f"{path}: channel '{prefix}normal' has {bad} non-unit normal(s) on surface pixels")


def _load_layer1(path: Path, channels: dict, shape) -> Layer1 | None:
    """The `layer1.*` channels of a GBuffer file (all or none), validated like layer 0's."""
    names = {layer: channel_names(LAYER1_PREFIX + layer, comps) for layer, comps in LAYER1.items()}
    present = [n for ns in names.values() for n in ns if n in channels]
    if not present:
        return None
    arrays = {}
    for layer, ns in names.items():
        for name in ns:
            if name not in channels:
                raise SSCTError(f"{path}: channel '{name}' is missing (a second layer needs every "
                                f"layer1.* channel; found {present[0]})")
        arrays[layer] = _read_layer(path, channels, ns, shape)
    _check_geometry(path, LAYER1_PREFIX, arrays["depth"], arrays["normal"])
    if np.isinf(arrays["direct"]).any():
        raise SSCTError(f"{path}: channel 'layer1.direct' has Inf values")
    return Layer1(**arrays)


def table_glossy_albedo(camera: Camera, depth: np.ndarray, normal: np.ndarray,
                        roughness: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """HxWx3 glossy albedo from the GGX table (`brdf_table.directional_albedo`) at the view
    cosine |dot(N, -V)| (V from the pixel centre through its depth); 0 where there is no
    surface or no glossy lobe (f0 = 0)."""
    from ..optics.brdf_table import directional_albedo
    surface = np.isfinite(depth) & (depth > 0)
    px, py = camera.pixel_grid()
    p = camera.pixel_to_view(px, py, np.where(surface, depth, 1.0))
    v = p / np.linalg.norm(p, axis=-1, keepdims=True)
    cos = np.abs(np.sum(normal.astype(np.float64) * -v, axis=-1))
    lobe = surface & (f0.max(axis=-1) > 0)
    a = directional_albedo(np.where(lobe, roughness, 0.0), np.where(lobe, cos, 1.0), f0)
    return np.where(lobe[..., None], a, 0.0).astype(np.float32)
