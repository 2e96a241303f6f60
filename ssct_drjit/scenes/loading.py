"""Loading a scene: a built-in by name or any Mitsuba XML file, with stable parameter keys.

Mitsuba names unnamed objects `object_<memory address>` in `mi.traverse`, which changes
from run to run. Here every top-level object gets a stable name instead: its id if it
has one, else its mesh file's stem (`plate1`), else `<kind><index>` (`shape3`,
`sensor0`, `emitter1`); shapes are numbered in order of their bounding-box centre
(x, then y, then z), since Mitsuba's own order changes between runs. Overrides (`--set KEY=VALUE`)
use these stable keys.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..base.errors import SSCTError
from ..optics.lobes import glossy_flags
from .builtin import BUILTIN, SCENE_FORMAT_VERSION


@dataclass
class LoadedScene:
    name: str                        # built-in name or the XML path
    scene: object                    # mi.Scene
    params: object                   # mi.SceneParameters
    aliases: dict[str, str]          # stable key -> mi.traverse key
    content_hash: str                # hash of everything that defines the scene
    overrides: dict[str, str] = field(default_factory=dict)
    roughness_keys: tuple[str, ...] = ()

    @property
    def stable_keys(self) -> list[str]:
        return sorted(self.aliases)

    def sensor(self):
        sensors = self.scene.sensors()
        if not sensors:
            raise SSCTError(f"scene {self.name}: it has no sensor (camera)")
        return sensors[0]


def _canonical(obj):
    """JSON-able canonical form of a scene dict (transforms and bitmaps by value)."""
    import mitsuba as mi
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in sorted(obj.items())}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    if isinstance(obj, mi.ScalarTransform4f):
        return np.round(np.array(obj.matrix, dtype=np.float64), 9).tolist()
    if isinstance(obj, mi.Bitmap):
        return hashlib.sha256(np.array(obj).tobytes()).hexdigest()
    if isinstance(obj, np.ndarray):
        return hashlib.sha256(obj.tobytes()).hexdigest()
    if isinstance(obj, mi.Mesh):                   # a mesh built in code: its buffers and BSDF
        p = mi.traverse(obj)
        h = hashlib.sha256()
        for k in sorted(p.keys()):
            v = p[k]
            h.update(k.encode())
            h.update(np.asarray(v).tobytes() if hasattr(v, "__len__") else repr(v).encode())
        return h.hexdigest()
    return repr(obj)


def _xml_files(path: Path, seen: set[Path] | None = None) -> list[Path]:
    """The XML file and every file it references (includes recursively, meshes, textures)."""
    seen = set() if seen is None else seen
    path = path.resolve()
    if path in seen:
        return []
    seen.add(path)
    files = [path]
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise SSCTError(f"{path}: not valid XML ({e})") from None
    for el in root.iter():
        fn = el.get("value") if el.get("name") == "filename" else None
        fn = fn or (el.get("filename") if el.tag == "include" else None)
        if fn and "$" not in fn:
            ref = (path.parent / fn)
            if ref.suffix == ".xml" and el.tag == "include":
                files += _xml_files(ref, seen)
            elif ref.is_file():
                files.append(ref.resolve())
    return files


def _hash_files(files: list[Path], base: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(set(files)):
        try:
            rel = f.relative_to(base)
        except ValueError:
            rel = f
        h.update(str(rel).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def _mesh_stem(shape) -> str | None:
    m = re.search(r'name = "([^"]+)"', str(shape))
    stem = Path(m.group(1)).stem if m else None
    return stem if stem and re.fullmatch(r"[\w.-]+", stem) else None


def _bbox_key(shape):
    b = shape.bbox()
    c = [round(float((b.min[i] + b.max[i]) / 2), 6) for i in range(3)]
    e = [round(float(b.max[i] - b.min[i]), 6) for i in range(3)]
    return (c, e)


def _stable_aliases(scene, params) -> dict[str, str]:
    """stable key -> traverse key, for every parameter of the scene."""
    hierarchy = params.hierarchy
    top_name: dict[int, str] = {}
    groups = [("shape", list(scene.shapes())), ("sensor", list(scene.sensors())),
              ("emitter", list(scene.emitters()))]
    integ = scene.integrator()
    if integ is not None:
        groups.append(("integrator", [integ]))
    # Mitsuba loads in parallel: its shape order changes between runs. Number unnamed
    # shapes by their bounding-box centre (x, y, z) instead, which is a property of the scene.
    groups[0] = ("shape", sorted(groups[0][1], key=_bbox_key))
    stems = [_mesh_stem(s) for s in groups[0][1]]
    used: set[str] = set()
    for kind, objs in groups:
        unnamed = 0
        for i, obj in enumerate(objs):
            ident = obj.id()
            if ident and not re.fullmatch(r"(object_\d+|_unnamed_\d+)", ident):
                name = ident
            elif kind == "shape" and stems[i] and stems.count(stems[i]) == 1:
                name = stems[i]
            else:
                name = f"{kind}{unnamed}"
                unnamed += 1
            while name in used:
                name += "_"
            used.add(name)
            top_name[id(obj)] = name
    aliases = {}
    for key, (_, _, node, _) in params.properties.items():
        first, _, rest = key.partition(".")
        if not re.fullmatch(r"object_\d+", first):
            aliases[key] = key
            continue
        n = node
        while n in hierarchy and hierarchy[n][1] > 1:
            n = hierarchy[n][0]
        name = top_name.get(id(n))
        aliases[f"{name}.{rest}" if name and rest else (name or key)] = key
    return aliases


def parse_overrides(pairs: list[str] | None) -> dict[str, str]:
    """['KEY=VALUE', ...] -> {KEY: VALUE}; a malformed pair is an error naming it."""
    out = {}
    for p in pairs or []:
        key, sep, value = p.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise SSCTError(f"--set '{p}': expected KEY=VALUE, e.g. floor-bsdf.alpha=0.1")
        out[key.strip()] = value.strip()
    return out


def _resolve_key(loaded: LoadedScene, key: str) -> str:
    for cand in (key, key + ".value"):
        if cand in loaded.aliases:
            return loaded.aliases[cand]
        if cand in loaded.params.properties:
            return cand
    glossy = ", ".join(loaded.roughness_keys) or "none"
    raise SSCTError(f"scene {loaded.name}: unknown parameter '{key}' "
                    f"(roughness keys: {glossy}; `ssct scene info` lists all)")


def apply_overrides(loaded: LoadedScene, overrides: dict[str, str]) -> None:
    import mitsuba as mi
    for key, text in overrides.items():
        real = _resolve_key(loaded, key)
        old = loaded.params[real]
        try:
            values = [float(v) for v in text.replace(",", " ").split()]
        except ValueError:
            raise SSCTError(f"--set {key}={text}: value must be a number or "
                            "comma-separated numbers") from None
        if not all(math.isfinite(v) for v in values):
            raise SSCTError(f"--set {key}={text}: value must be finite")
        try:
            if isinstance(old, (float, int)):
                new = type(old)(values[0]) if len(values) == 1 else None
            elif isinstance(old, mi.Float):
                new = mi.Float(values[0]) if len(values) == 1 else None
            else:
                new = type(old)(*values) if len(values) > 1 else type(old)(values[0])
            if new is None:
                raise TypeError("expects one number")
            loaded.params[real] = new
        except (TypeError, RuntimeError, ValueError) as e:
            raise SSCTError(f"--set {key}={text}: cannot assign to a "
                            f"{type(old).__name__} ({e})") from None
    loaded.params.update()
    loaded.overrides.update(overrides)


def roughness_overrides(roughness_keys, roughness) -> dict[str, str]:
    """The overrides `load_scene(..., roughness=)` applies: every roughness key set to it."""
    return {k: str(roughness) for k in roughness_keys}


def check_source(source: str) -> str:
    """`source` if it names a built-in scene or an existing Mitsuba .xml file; else a one-line
    SSCTError naming the choices (cheap: nothing is loaded)."""
    source = str(source)
    if source in BUILTIN:
        return source
    path = Path(source)
    if path.suffix.lower() != ".xml":
        raise SSCTError(f"unknown scene '{source}': use a built-in name ({', '.join(BUILTIN)}) "
                        f"or a Mitsuba .xml file")
    if not path.is_file():
        raise SSCTError(f"{source}: no such scene file")
    return source


def check_roughness(value, where: str = "--roughness") -> float | None:
    """`value` as a float (None stays None) if it is a GGX alpha in [0, 1], else SSCTError naming `where`."""
    if value is None:
        return None
    try:
        alpha = float(value)
    except (TypeError, ValueError):
        alpha = math.nan
    if not 0.0 <= alpha <= 1.0:
        raise SSCTError(f"{where}: must lie in [0, 1] (a GGX alpha), got {value}")
    return alpha


def load_scene(source: str, overrides: dict[str, str] | None = None,
               roughness: float | None = None, variant: str | None = None) -> LoadedScene:
    """Load a built-in scene by name or a Mitsuba XML file, then apply overrides.

    `roughness` sets every roughness key of the scene (GGX alpha) before `overrides`.
    """
    check_roughness(roughness)
    from ..base.variant import use_variant
    mi = use_variant(variant)
    overrides = dict(overrides or {})
    if source in BUILTIN:
        spec = BUILTIN[source]
        d = spec.factory(mi, float(roughness)) if spec.roughness_arg and roughness is not None else spec.factory(mi)
        content = json.dumps({"builtin": source, "version": SCENE_FORMAT_VERSION,
                              "dict": _canonical(d)}, sort_keys=True)
        content_hash = hashlib.sha256(content.encode()).hexdigest()
        try:
            scene = mi.load_dict(d)
        except Exception as e:  # noqa: BLE001
            raise SSCTError(f"built-in scene {source} failed to load ({e})") from None
        name, rkeys = source, spec.roughness_keys
    else:
        path = Path(check_source(source))
        content_hash = _hash_files(_xml_files(path), path.resolve().parent)
        try:
            scene = mi.load_file(str(path))
        except Exception as e:  # noqa: BLE001
            msg = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
            raise SSCTError(f"{path}: Mitsuba could not load it ({msg})") from None
        name, rkeys = str(path), ()
    params = mi.traverse(scene)
    loaded = LoadedScene(name=name, scene=scene, params=params,
                         aliases=_stable_aliases(scene, params), content_hash=content_hash)
    if not rkeys:           # a scene file's: named as --set takes them, without a trailing '.value'
        rkeys = tuple(sorted({_short_key(k) for k in loaded.aliases
                              if re.search(r"\.(alpha|alpha_u|alpha_v|roughness)(\.value)?$", k)
                              and _is_glossy_param(loaded, k)}))
    loaded.roughness_keys = rkeys
    # a built-in with roughness_arg got it in its factory (its content hash tells the alphas apart)
    if roughness is not None and not (source in BUILTIN and BUILTIN[source].roughness_arg):
        if not rkeys:
            raise SSCTError(f"scene {name}: --roughness given but it has no roughness parameter")
        apply_overrides(loaded, roughness_overrides(rkeys, roughness))
    if overrides:
        apply_overrides(loaded, overrides)
    return loaded


def _short_key(key: str) -> str:
    """'floor-metal.alpha.value' -> 'floor-metal.alpha' (what `--set` takes: `_resolve_key`
    adds '.value' back), as a built-in scene's keys read."""
    return key[:-len(".value")] if key.endswith(".value") else key


def _owner_bsdf(loaded: LoadedScene, node):
    """The BSDF a parameter belongs to (walking up through its textures), or None."""
    import mitsuba as mi
    while node is not None and not isinstance(node, mi.BSDF):
        node = loaded.params.hierarchy.get(node, (None, 0))[0]
    return node


def _is_glossy_param(loaded: LoadedScene, stable_key: str) -> bool:
    node = _owner_bsdf(loaded, loaded.params.properties[loaded.aliases[stable_key]][2])
    return node is not None and bool(node.flags() & glossy_flags())


def scene_info(loaded: LoadedScene) -> list[dict]:
    """One row per shape: stable name, type, BSDF, glossy?, its roughness keys."""
    rows = []
    by_real = {v: k for k, v in loaded.aliases.items()}
    shape_names = {}
    for stable, real in loaded.aliases.items():
        node = loaded.params.properties[real][2]
        shape_names.setdefault(id(node), stable.split(".")[0])
    for i, shape in enumerate(loaded.scene.shapes()):
        bsdf = shape.bsdf()
        glossy = bool(bsdf.flags() & glossy_flags())
        bsdf_keys = [by_real[k] for k, (_, _, node, _) in loaded.params.properties.items()
                     if k in by_real and _owner_bsdf(loaded, node) is bsdf]
        rkeys = sorted({_short_key(k) for k in bsdf_keys if _short_key(k) in loaded.roughness_keys or
                        re.search(r"\.(alpha|alpha_u|alpha_v|roughness)(\.value)?$", k)})
        name = _shape_name(loaded, shape, i)
        rows.append({"index": i, "shape": name, "type": type(shape).__name__,
                     "emitter": shape.is_emitter(),
                     "bsdf": bsdf.id() or type(bsdf).__name__,
                     "bsdf_class": bsdf.class_name() if hasattr(bsdf, "class_name") else "",
                     "glossy": glossy, "roughness_keys": rkeys})
    return rows


def _shape_name(loaded: LoadedScene, shape, index: int) -> str:
    for stable, real in loaded.aliases.items():
        if loaded.params.properties[real][2] is shape:
            return stable.split(".")[0]
    return shape.id() or f"shape{index}"


# BSDF wrappers whose effect the GBuffer export cannot read through Mitsuba's attribute calls
UNSUPPORTED_WRAPPERS = {
    "NormalMap": "a normalmap wrapper: the GBuffer carries the unperturbed shading normal and no "
                 "roughness of the nested BSDF, the reference the normal-mapped lobe (bake the map into "
                 "vertex normals: scenes.content.grid_floor)",
    "BumpMap": "a bumpmap wrapper: the GBuffer carries the unperturbed shading normal and no roughness "
               "of the nested BSDF (bake the bumps into vertex normals)",
    "MaskBSDF": "a mask (opacity) wrapper: the GBuffer shows the masked surface where it is transparent, "
                "the reference sees through it (bake the alpha test into geometry: scenes.content.cutout)",
}


def unsupported_bsdfs(loaded: LoadedScene) -> list[str]:
    """One line per shape whose BSDF is a wrapper in UNSUPPORTED_WRAPPERS: where the GBuffer and
    the reference see different surfaces (`gbuffer.render_gbuffer` warns with them)."""
    out = []
    for shape in loaded.scene.shapes():
        b = shape.bsdf()
        name = b.class_name() if b is not None else ""
        if name in UNSUPPORTED_WRAPPERS:
            out.append(f"scene {Path(loaded.name).name}: shape '{shape.id()}' has {UNSUPPORTED_WRAPPERS[name]}")
    return out

