"""Building blocks of the built-in scenes (Mitsuba scene-dict fragments, world space in metres,
y up): camera, materials, rectangles, boxes, floors."""
from __future__ import annotations


def _look_at(mi, origin, target, up=(0, 1, 0)):
    return mi.ScalarTransform4f().look_at(origin=list(origin), target=list(target), up=list(up))


def _sensor(mi, origin, target, fov, up=(0, 1, 0), near=0.01, far=1000.0, res=(256, 256)):
    return {"type": "perspective", "fov": fov, "fov_axis": "x", "near_clip": near, "far_clip": far,
            "to_world": _look_at(mi, origin, target, up),
            "film": {"type": "hdrfilm", "width": res[0], "height": res[1],
                     "rfilter": {"type": "box"}, "pixel_format": "rgb"},
            "sampler": {"type": "independent", "sample_count": 64}}


def _diffuse(rgb):
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(rgb)}}


def _metal(alpha, rgb=(0.8, 0.8, 0.8)):
    """GGX conductor ('none' = perfect reflector scaled by rgb): F0 = rgb."""
    return {"type": "roughconductor", "distribution": "ggx", "alpha": alpha, "material": "none",
            "specular_reflectance": {"type": "rgb", "value": list(rgb)}}


def _checker(mi, c0, c1, scale_u, scale_v=None):
    """Diffuse checkerboard with scale_u x scale_v cells over the shape's uv square."""
    return {"type": "diffuse", "reflectance": {
        "type": "checkerboard", "color0": {"type": "rgb", "value": list(c0)},
        "color1": {"type": "rgb", "value": list(c1)},
        "to_uv": mi.ScalarTransform4f().scale([scale_u, scale_v or scale_u, 1])}}


def _rect(mi, center, scale, rotate_axis=None, angle=0.0, bsdf=None, emitter=None):
    t = mi.ScalarTransform4f().translate(list(center))
    if rotate_axis is not None:
        t = t @ mi.ScalarTransform4f().rotate(list(rotate_axis), angle)
    t = t @ mi.ScalarTransform4f().scale(list(scale))
    d = {"type": "rectangle", "to_world": t}
    if bsdf is not None:
        d["bsdf"] = bsdf
    if emitter is not None:
        d["emitter"] = emitter
    return d


def _floor(mi, size, bsdf_id, y=0.0, center=(0, 0)):
    """Rectangle in the y=y plane facing +y."""
    return _rect(mi, (center[0], y, center[1]), (size, size, 1), (1, 0, 0), -90.0,
                 bsdf={"type": "ref", "id": bsdf_id})


def _box(mi, center, half, bsdf):
    t = mi.ScalarTransform4f().translate(list(center)) @ mi.ScalarTransform4f().scale(list(half))
    return {"type": "cube", "to_world": t, "bsdf": bsdf}
