"""The tracing methods (TraceParams.method): one record per method, read from the method's own
file, which declares everything about itself:

- `NAME` (str), `HELP` (one line), `Settings` (a dataclass of the settings only it reads, each
  a `base.settings.setting` with its help and choices, and `check()` for its bounds: built-in methods' settings
  become TraceParams fields, so the CLI flags, sweep keys, row columns and docs list them; the
  other methods' configurations ignore them, and sweeps hold such keys at their defaults; a
  plug-in's `Settings` or `SETTINGS` tuple may only name existing TraceParams fields),
  `EXCLUSIVE` (those of its settings another method must leave at their default; optional),
  `RANK` (a built-in's place in the registry's order; plug-ins follow in the order they are
  named; optional),
  `READS_CONES` (False: level 0 only, so the filter and cone mapping do not act; default True),
  `MAX_LAYERS` (1 or 2; default 2), `label(s, short=False)` (its name in reports, from a
  configuration's settings `s`, attributes as in TraceParams);
- the kernel interface: `lanes(params) -> int` (adjacent lanes per traced pixel), `prepare(idx,
  params, T) -> (lanes, extra)`, `kernel(frame, screen, opaque, shape, extra, mark=None, key="")`
  (per lane, returning `screen.lane_outputs`), optionally `frozen` (its `dr.freeze`, called with
  key=repr(shape); made here when absent), and `finish(out, idx, lanes, extra, f, screen, T,
  params, mode)` (per-lane outputs -> per-pixel ones).

Built-in methods are the modules of this package that declare a `NAME` (`builtin_modules`: a new
method is one file); others are plug-ins, loaded on first use from
$SSCT_METHODS (comma-separated module names or .py files; `ssct --methods FILE` sets it) and from
the Python entry point group `ssct_eval.methods`, and then run through `trace`, `ssct run`,
`ssct trace`, sweeps and reports like the built-in ones.
"""
from __future__ import annotations

import ast
import importlib
import importlib.util
import os
from dataclasses import dataclass, fields
from pathlib import Path

from ..base.errors import SSCTError
from ..base.settings import setting

ENV_VAR = "SSCT_METHODS"
ENTRY_POINTS = "ssct_eval.methods"
DEFAULT = "ssct"                     # TraceParams.method's default: the poster's


def builtin_modules() -> tuple[str, ...]:
    """The modules of this package that declare a method (a top-level string `NAME`), by their
    `RANK` (read from the source: nothing is imported)."""
    found = []
    for path in sorted(Path(__file__).parent.glob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        top = {t.id: n.value for n in tree.body if isinstance(n, ast.Assign) for t in n.targets
               if isinstance(t, ast.Name)}
        if isinstance(top.get("NAME"), ast.Constant) and isinstance(top["NAME"].value, str):
            rank = top["RANK"].value if isinstance(top.get("RANK"), ast.Constant) else 100
            found.append((rank, path.stem))
    return tuple(name for _, name in sorted(found))


BUILTIN = builtin_modules()          # ('ssct', 'sssr', 'ssct_bilateral', 'ssct_subcones', 'ssct_coverage')


@dataclass
class Settings:
    """Which method traces (a TraceParams field)."""
    method: str = setting(DEFAULT, "tracing method: a name of the method registry (`ssct methods` lists them with their help; plug-ins: $SSCT_METHODS)", place=19)

    def check(self) -> None:
        get(self.method)                  # one line naming the known methods when unknown


def own_settings(mod) -> tuple[str, ...]:
    """The settings a method module declares as its own: its `Settings` dataclass's fields, else
    its `SETTINGS` tuple (plug-ins written before `Settings`)."""
    cls = getattr(mod, "Settings", None)
    return tuple(f.name for f in fields(cls)) if cls is not None else tuple(getattr(mod, "SETTINGS", ()))
REQUIRED = ("NAME", "HELP", "label", "lanes", "prepare", "kernel", "finish")
KERNEL_INTERFACE = ("prepare", "kernel", "frozen", "finish")     # what `Method` hands on from its module


@dataclass(frozen=True)
class Method:
    """One method's declaration and its kernel interface."""
    name: str
    help: str
    module: object
    settings: tuple[str, ...] = ()
    exclusive: tuple[str, ...] = ()
    reads_cones: bool = True
    max_layers: int = 2
    source: str = "built-in"

    def lanes(self, params) -> int:
        return int(self.module.lanes(params))

    def label(self, s, short: bool = False) -> str:
        return str(self.module.label(s, short))

    def __getattr__(self, name):
        """The kernel interface (`prepare`, `kernel`, `frozen`, `finish`): the module's own."""
        if name in KERNEL_INTERFACE:
            return getattr(self.module, name)
        raise AttributeError(name)


def from_module(mod, source: str) -> Method:
    """The record of a method module; a one-line error names what it lacks."""
    missing = [a for a in REQUIRED if not hasattr(mod, a)]
    if missing:
        raise SSCTError(f"method module {source}: lacks {', '.join(missing)} (see ssct_drjit/trace/methods.py)")
    settings = own_settings(mod)
    exclusive = tuple(getattr(mod, "EXCLUSIVE", ()))
    if not set(exclusive) <= set(settings):      # (that they are TraceParams fields: TraceParams.validate)
        raise SSCTError(f"method module {source}: EXCLUSIVE names fields not in its settings: "
                        f"{', '.join(sorted(set(exclusive) - set(settings)))}")
    max_layers = int(getattr(mod, "MAX_LAYERS", 2))
    if max_layers not in (1, 2):
        raise SSCTError(f"method module {source}: MAX_LAYERS must be 1 or 2, got {max_layers}")
    if not hasattr(mod, "frozen"):
        import drjit as dr
        mod.frozen = dr.freeze(mod.kernel, warn_after=1000)
    return Method(str(mod.NAME), str(mod.HELP), mod, settings, exclusive,
                  bool(getattr(mod, "READS_CONES", True)), max_layers, source)


def load_module(spec: str):
    """A method module by dotted name or .py path (a one-line error when it cannot be imported)."""
    spec = spec.strip()
    try:
        if spec.endswith(".py"):
            path = Path(spec).resolve()
            if not path.is_file():
                raise SSCTError(f"${ENV_VAR}: {spec}: no such file")
            name = f"ssct_method_{path.stem.replace('-', '_')}"
            s = importlib.util.spec_from_file_location(name, path)
            mod = importlib.util.module_from_spec(s)
            s.loader.exec_module(mod)
            return mod
        return importlib.import_module(spec)
    except SSCTError:
        raise
    except Exception as e:  # noqa: BLE001 - a plug-in's own import error, in one line
        raise SSCTError(f"${ENV_VAR}: cannot import method module {spec!r}: {type(e).__name__}: {e}") from None


_REGISTRY: dict[str, Method] = {}
_LOADED_FROM: str | None = None


def register(mod, source: str = "plug-in") -> Method:
    """Add a method module to the registry (its NAME must be new)."""
    m = from_module(mod, source)
    if m.name in _REGISTRY and _REGISTRY[m.name].module is not mod:
        raise SSCTError(f"method module {source}: method '{m.name}' exists already ({_REGISTRY[m.name].source})")
    _REGISTRY[m.name] = m
    return m


def registry() -> dict[str, Method]:
    """Every method by name: the built-in ones, then the plug-ins (loaded once per value of
    $SSCT_METHODS, and from the entry point group)."""
    global _LOADED_FROM
    env = os.environ.get(ENV_VAR, "")
    if _LOADED_FROM == env:
        return _REGISTRY
    if not _REGISTRY:
        for name in BUILTIN:
            register(importlib.import_module(f"{__package__}.{name}"), "built-in")
    for spec in [s for s in env.split(",") if s.strip()]:
        register(load_module(spec), spec.strip())
    if _LOADED_FROM is None:
        from importlib.metadata import entry_points
        for ep in entry_points(group=ENTRY_POINTS):
            try:
                mod = ep.load()
            except Exception as e:  # noqa: BLE001
                raise SSCTError(f"entry point {ENTRY_POINTS}:{ep.name}: cannot load ({type(e).__name__}: {e})") from None
            register(mod, f"entry point {ep.name}")
    _LOADED_FROM = env
    return _REGISTRY


def names() -> tuple[str, ...]:
    return tuple(registry())


def get(name: str) -> Method:
    """A method by name; a one-line error lists the known ones."""
    reg = registry()
    if name not in reg:
        raise SSCTError(f"method: unknown method '{name}', choose one of {', '.join(reg)}"
                        f" (plug-ins: ${ENV_VAR})")
    return reg[name]


def owners(setting: str) -> list[str]:
    """The methods that read `setting` (it is in their SETTINGS)."""
    return [m.name for m in registry().values() if setting in m.settings]


def method_settings() -> set[str]:
    """Every TraceParams field some method claims as its own."""
    return {k for m in registry().values() for k in m.settings}
