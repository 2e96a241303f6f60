"""The GBuffer stage: the camera, the sampling settings, the `ssct_gbuffer` integrator, the
GBuffer dataclass with its EXR files, and its rendering with Mitsuba.

`integrator` is not imported here: it needs a Mitsuba variant (`base.variant.plugin_module` loads it
where the stage renders).
"""
from .buffer import (LAYER1, LAYER1_PREFIX, LAYERS, NORMAL_TOLERANCE, RGB, XYZ, GBuffer, Layer1,
                     channel_names, load_gbuffer, save_gbuffer, table_glossy_albedo)
from .camera import Camera
from .render import (GEOMETRY_AOVS, camera_sensor, path_sensor, pixel_centre_rays, pixel_centre_sensor,
                     render_gbuffer, render_layer1, scene_camera, with_layer1)
from .settings import DEFAULT_GBUFFER, DEPTH_LAYERS, GBufferSettings

__all__ = ["LAYER1", "LAYER1_PREFIX", "LAYERS", "NORMAL_TOLERANCE", "RGB", "XYZ", "GBuffer", "Layer1",
           "channel_names", "load_gbuffer", "save_gbuffer", "table_glossy_albedo", "Camera",
           "GEOMETRY_AOVS", "camera_sensor", "path_sensor", "pixel_centre_rays", "pixel_centre_sensor",
           "render_gbuffer", "render_layer1", "scene_camera", "with_layer1",
           "DEFAULT_GBUFFER", "DEPTH_LAYERS", "GBufferSettings"]
