"""A tracing method outside the package (tests/test_plugin_method.py): the exact mirror ray's hit,
its level-0 colour, no cone. Everything the suite needs to know about it is declared here."""
from dataclasses import replace


from ssct_drjit.trace import ssct
from ssct_drjit.trace.screen import hit_colour

NAME = "mirror-hit"
HELP = "test plug-in: the mirror ray's hit, its level-0 colour (no cone)"
SETTINGS: tuple = ()
READS_CONES = False            # a zero cone reads level 0 only: the filter and cone mapping do not act
MAX_LAYERS = 2
lanes, prepare, finish = ssct.lanes, ssct.prepare, ssct.finish


def label(s, short: bool = False) -> str:
    return "mirror hit" if short else "Mirror hit"


def kernel(frame, screen, opaque, shape, extra=None, mark=None, key: str = ""):
    """SSCT's cone with its half-angle clamped to 0: the mirror ray."""
    zero = replace(opaque, max_cone_angle=opaque.max_cone_angle * 0.0)
    return ssct.cone(frame, screen, zero, shape, mark, hit_colour)
