"""The `scenes` stage: the built-in procedural library (`builtin`) and the loading of a built-in
or a Mitsuba XML file with stable parameter keys, overrides and a content hash (`loading`).
"""
from .builtin import (BUILTIN, CONTENT_SCENES, CORE_SCENES, DOME_CENTRE, assets_missing, content_class, DOME_RADIUS, MARCH_SCENES, SCENE_FORMAT_VERSION, VEACH_LIGHTS,
                      VEACH_PLATES, BuiltinScene, scene_cbox_glossy, scene_corridor, scene_dome, scene_look_down,
                      scene_mirror_wall, scene_occluders, scene_roughness_map, scene_spheres, scene_veach_plates)
from .loading import LoadedScene, apply_overrides, check_roughness, load_scene, parse_overrides, scene_info

__all__ = ["BUILTIN", "CONTENT_SCENES", "CORE_SCENES", "assets_missing", "content_class", "DOME_CENTRE", "DOME_RADIUS", "MARCH_SCENES", "SCENE_FORMAT_VERSION", "VEACH_LIGHTS",
           "VEACH_PLATES", "BuiltinScene", "scene_cbox_glossy", "scene_corridor", "scene_dome",
           "scene_look_down", "scene_mirror_wall", "scene_occluders", "scene_roughness_map", "scene_spheres",
           "scene_veach_plates", "LoadedScene", "apply_overrides", "check_roughness", "load_scene", "parse_overrides", "scene_info"]
