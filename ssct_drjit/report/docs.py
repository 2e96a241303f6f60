"""`ssct docs`: the parts of README.md and docs/ that are made from committed artefacts, so that no
figure in them is typed by hand.

A generated block sits between `<!-- generated: NAME -->` and `<!-- end: NAME -->` in any of
README.md and docs/*.md; `BLOCKS[NAME](root)` makes its text from the committed reports
(reports/*/results.parquet) and bench results (bench/results/*.md). `FILES` are whole pages
made from the code's own declarations: the CLI reference (argparse) and the sweep keys (the
parameter dataclasses' metadata). `stale(root)` names every block or page whose committed text
differs from what it makes (tests/test_docs.py); `write(root)` rewrites them (`make docs`).
"""
from __future__ import annotations

import re
from pathlib import Path

from .answers import (_rows, answer, content, filter_verdicts, findings_content, findings_filters,
                      findings_methods)
from .pages import code_versions

MARK = re.compile(r"(<!-- generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- end: (?P=name) -->)", re.S)
PAGES = ("README.md", "docs/*.md", "bench/README.md")          # where blocks may sit


def bench_file(name: str):
    """A block that is bench/results/NAME as committed (the bench writes it with its command)."""
    def make(root: Path) -> str:
        return (root / "bench" / "results" / name).read_text().rstrip() + "\n"
    make.__doc__ = f"bench/results/{name}, as committed."
    return make


EQUAL_TIME_SLACK = 1.15      # "Mitsuba at X's time": the largest spp whose time is within this of X's


def _pareto(root: Path, bench: str = "methods", mask: str = "glossy"):
    """bench/results/<bench>/pareto.csv, the rows of `mask`."""
    import pandas as pd
    df = pd.read_csv(root / "bench" / "results" / bench / "pareto.csv")
    return df[df["mask"] == mask]


def _one(d, series: str, rays=None):
    """The row of `series` (at `rays`, for SSSR) in one frame's rows `d`."""
    return (d[(d.series == series) & (d.rays == rays)] if rays else d[d.series == series]).iloc[0]


def _mitsuba(d):
    """One frame's Mitsuba Monte Carlo rows, by spp."""
    return d[d.series == "Mitsuba MC"].sort_values("spp")


def _at_time(mc, t):
    """Mitsuba's row at the largest spp whose time is within EQUAL_TIME_SLACK of `t`."""
    within = mc[mc.time_s <= EQUAL_TIME_SLACK * t]
    return within.iloc[-1] if len(within) else mc.iloc[0]


def methods_equal_time(metric: str):
    """A block that is bench/results/methods/pareto.csv as the equal-time table of `metric` over
    glossy pixels: per frame, the value (warm frame time) of SSCT MIP with and without the
    probe, SSSR with the ratio resolve and the probe at 1 and 8 rays, and Mitsuba's Monte Carlo
    at the largest spp whose time is within EQUAL_TIME_SLACK of SSCT + probe's and of SSSR-1's."""
    def make(root: Path) -> str:
        def cell(r) -> str:
            return f"{r[metric]:.3g} ({1e3 * r.time_s:.0f} ms)"

        out = ["| scene | alpha | SSCT mip | SSCT mip + probe | SSSR 1 ray ratio + probe | SSSR 8 rays ratio + "
               "probe | Mitsuba at SSCT+probe's time | Mitsuba at SSSR-1's time |", "|---|---|---|---|---|---|---|---|"]
        for (scene, alpha), d in _pareto(root).groupby(["scene", "roughness"], sort=True):
            mc = _mitsuba(d)

            def at(t) -> str:
                r = _at_time(mc, t)
                return f"{r.spp:.0f} spp: {cell(r)}"
            probe, sssr1 = _one(d, "SSCT mip + probe"), _one(d, "SSSR ratio + probe", 1)
            out.append(f"| {scene} | {alpha:g} | {cell(_one(d, 'SSCT mip'))} | {cell(probe)} | {cell(sssr1)} | "
                       f"{cell(_one(d, 'SSSR ratio + probe', 8))} | {at(probe.time_s)} | {at(sssr1.time_s)} |")
        return "\n".join(out) + "\n"
    make.__doc__ = f"bench/results/methods/pareto.csv: {metric} at equal time."
    return make


def _ms(x) -> str:
    return f"{1e3 * x:.0f}"


def methods_frame_times(root: Path) -> str:
    """bench/results/methods/pareto.csv: per series (and rays or spp), the median over the frames
    of the warm frame's wall and kernel time, and the wall time's range."""
    df = _pareto(root)
    keys = df.rays.where(df.series.str.startswith("SSSR"), df.spp)      # rays for SSSR, spp for Mitsuba
    out = ["| series | rays / spp | frames | wall (ms, median) | kernels (ms, median) | wall / kernels | "
           "wall (ms, range) |", "|---|---|---|---|---|---|---|"]
    order = ["SSCT mip", "SSCT mip + probe", "SSCT gaussian", "SSCT gaussian + probe", "SSSR", "SSSR ratio",
             "SSSR + probe", "SSSR ratio + probe", "Mitsuba MC"]
    for series in order + sorted(set(df.series) - set(order)):
        d = df[df.series == series]
        for k, h in d.groupby(keys[d.index].fillna(0)):
            wall, kern = h.time_s.median(), h.kernel_s.median()
            ratio = f"{wall / kern:.2f}" if kern > 0 else "-"
            out.append(f"| {series} | {f'{k:g}' if k else '-'} | {len(h)} | {_ms(wall)} | "
                       f"{_ms(kern) if kern > 0 else '-'} | {ratio} | {_ms(h.time_s.min())}-{_ms(h.time_s.max())} |")
    return "\n".join(out) + "\n"


def methods_counts(root: Path) -> str:
    """bench/results/methods/pareto.csv, glossy pixels: on how many frames each comparison the
    README reads holds, per metric, and the frames where it does not."""
    df = _pareto(root)
    frames = list(df.groupby(["scene", "roughness"], sort=True))

    def screen_best(d, m):
        s = d[~d.series.isin(["Mitsuba MC"])]
        return s.loc[s[m].idxmin()]

    def mitsuba_reaches(d, m):
        r8 = _one(d, "SSSR ratio + probe", 8)
        c = _mitsuba(d)
        c = c[c[m] <= r8[m]]
        return len(c) and c.iloc[0].time_s < r8.time_s

    claims = [
        ("the probe lowers SSCT mip's error", lambda d, m: _one(d, "SSCT mip + probe")[m] < _one(d, "SSCT mip")[m]),
        ("SSCT mip + probe beats Mitsuba at its time",
         lambda d, m: _one(d, "SSCT mip + probe")[m] < _at_time(_mitsuba(d), _one(d, "SSCT mip + probe").time_s)[m]),
        ("SSSR 1 ray ratio + probe beats SSCT mip + probe",
         lambda d, m: _one(d, "SSSR ratio + probe", 1)[m] < _one(d, "SSCT mip + probe")[m]),
        ("SSSR 1 ray ratio + probe beats Mitsuba at its time",
         lambda d, m: _one(d, "SSSR ratio + probe", 1)[m] < _at_time(_mitsuba(d), _one(d, "SSSR ratio + probe", 1).time_s)[m]),
        ("SSSR 8 rays ratio (+ probe or not) is the best screen-space configuration",
         lambda d, m: screen_best(d, m).series.startswith("SSSR ratio") and screen_best(d, m).rays == 8),
        ("Mitsuba reaches SSSR 8 rays ratio + probe's error in less time", mitsuba_reaches),
    ]
    out = ["| comparison (per frame, glossy pixels) | relMSE | HDR-FLIP |", "|---|---|---|"]
    for text, holds in claims:
        cells = []
        for m in ("relmse", "flip-hdr"):
            yes = [f"{s} {a:g}" for (s, a), d in frames if holds(d, m)]
            no = [f"{s} {a:g}" for (s, a), d in frames if not holds(d, m)]
            where = (f" (not on {', '.join(no)})" if len(no) <= len(yes) else f" (only on {', '.join(yes)})") \
                if yes and no else ""
            cells.append(f"{len(yes)} of {len(frames)}{where}")
        out.append(f"| {text} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


WITHIN_SLACK = 1.1     # "within its time" of bench/run_time_vs_error.py's summary (which reads it from here)


def _method_kind(name: str) -> str:
    """A Pareto row's method as its record (`trace.methods`) declares it: 'rays' (reads no cone:
    SSSR), 'default' (the default method), 'variant' (another cone method), or 'other' (Mitsuba's
    Monte Carlo, not a tracing method)."""
    from ..trace.methods import DEFAULT, registry
    m = registry().get(name)
    return "other" if m is None else "rays" if not m.reads_cones else "default" if m.name == DEFAULT else "variant"


def cone_pareto_counts(root: Path) -> str:
    """bench/results/cone-pareto/pareto.csv, glossy pixels: per metric, the frames where the best
    cone variant (a cone method other than the default, any filter and fallback) is better than, equal to
    (at the summary's 3 decimals) or worse than the best SSSR with the ratio resolve whose time
    is within WITHIN_SLACK of the variant's (better where no such SSSR is that fast)."""
    df = _pareto(root, "cone-pareto")
    kind = df.method.map(_method_kind)
    out = ["| best cone variant against SSSR ratio within its time | better | equal | worse |", "|---|---|---|---|"]
    for m, name in (("relmse", "relMSE"), ("flip-hdr", "HDR-FLIP")):
        verdicts: dict[str, list[str]] = {"better": [], "equal": [], "worse": []}
        for (scene, alpha), g in df[df[m].notna()].groupby(["scene", "roughness"], sort=True):
            sc = g[kind[g.index] == "variant"]
            sr = g[(kind[g.index] == "rays") & (g.resolve == "ratio")]
            if not len(sc):
                continue
            best = sc.loc[sc[m].idxmin()]
            fast = sr[sr.time_s <= WITHIN_SLACK * best.time_s]
            frame = f"{scene} {alpha:g}"
            if not len(fast):
                verdicts["better"].append(frame + " (no SSSR that fast)")
                continue
            a, b = f"{best[m]:.3f}", f"{fast[m].min():.3f}"
            verdicts["equal" if a == b else "better" if float(a) < float(b) else "worse"].append(
                f"{frame} ({a} against {b})")
        out.append(f"| {name} | " + " | ".join(f"{len(v)}: {', '.join(v)}" if v else "0"
                                            for v in verdicts.values()) + " |")
    return "\n".join(out) + "\n"


def method_settings(root: Path) -> str:
    """docs/methods.md's table of the methods and the settings each declares as its own (its
    file's `Settings`), from the method records and TraceParams' fields."""
    import dataclasses

    from ..trace import TraceParams
    from ..trace.methods import registry
    docs = {f.name: f for f in dataclasses.fields(TraceParams)}
    out = ["| method | what it does | its own settings (default): meaning |", "|---|---|---|"]
    for m in registry().values():
        if m.source != "built-in":
            continue
        own = "; ".join(f"`{k}` ({docs[k].default!r}): {docs[k].metadata.get('help', '')}" for k in m.settings) or "none"
        out.append(f"| `{m.name}` | {m.help} | {own} |".replace("\n", " "))
    return "\n".join(out) + "\n"


BLOCKS = {"answer": answer, "method-settings": method_settings, "content": content, "findings-filters": findings_filters,
          "findings-content": findings_content, "findings-methods": findings_methods, "cone-pareto-counts": cone_pareto_counts,
          "methods-frame-times": methods_frame_times, "methods-counts": methods_counts,
          "methods-equal-time-relmse": methods_equal_time("relmse"),
          "methods-equal-time-flip": methods_equal_time("flip-hdr"),
          "frame-time": bench_file("frame_time.md"), "dry-run": bench_file("dry_run.md"),
          "exact-cost": bench_file("exact_cost.md")}


CLI_PYTHON_LINE = "argparse of Python "     # its help layout changes between Python versions


def cli_reference(root: Path, build_parser) -> str:
    """docs/cli.md: every command's --help, from the parser itself (`build_parser()`: the CLI
    hands it in, the CLI being above this stage)."""
    import argparse
    import os
    import sys
    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"            # argparse wraps at the terminal's width
    try:
        p = build_parser()
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        out = ["# Command-line reference", "", "Generated by `make docs` from the parser (`ssct COMMAND --help` "
               f"prints the same), with {CLI_PYTHON_LINE}{sys.version_info.major}.{sys.version_info.minor}.",
               "", "```", p.format_help().rstrip(), "```", ""]
        for name, cmd in sub.choices.items():
            out += [f"## ssct {name}", "", "```", cmd.format_help().rstrip(), "```", ""]
    finally:
        if columns is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = columns
    return "\n".join(out)


def sweep_keys(root: Path, build_parser=None) -> str:
    """docs/sweep-keys.md: a sweep config's sections and keys, from the dataclasses they fill."""
    import dataclasses

    from ..gbuffer.settings import GBufferSettings
    from ..paths import PathParams
    from ..probe import ProbeParams
    from ..reference import ReferenceParams
    from ..sweeps import TOP_LEVEL
    from ..sweeps.axes import docs_md
    from ..trace import TraceParams
    out = ["# Sweep config keys", "", "Generated by `make docs` from the parameter dataclasses (a key is a "
           "field; its help is the field's). Top-level keys: " + ", ".join(f"`{k}`" for k in TOP_LEVEL) + ".",
           "", "## [grid] (sweeps/axes.py: one record per axis; every combination is a configuration)", "",
           *docs_md(), ""]
    sections = (("[quality] (TraceParams; a list is an axis)", TraceParams, ("filter", "cone_mapping")),
                ("[gbuffer] (GBufferSettings)", GBufferSettings, ()),
                ("[reference] (ReferenceParams)", ReferenceParams, ("furnace",)),
                ("[probe] (ProbeParams)", ProbeParams, ()),
                ("[path] (PathParams; a list is an axis)", PathParams, ()))
    for title, cls, skip in sections:
        out += [f"## {title}", "", "| key | default | choices | meaning |", "|---|---|---|---|"]
        defaults = cls()
        for f in dataclasses.fields(cls):
            if f.name in skip:
                continue
            choices = ", ".join(f.metadata.get("choices") or ()) or "-"
            meaning = str(f.metadata.get("help", "-")).replace("|", "\\|")
            out.append(f"| `{f.name}` | `{getattr(defaults, f.name)!r}` | {choices} | {meaning} |")
        out.append("")
    return "\n".join(out)


FILES = {"docs/cli.md": cli_reference, "docs/sweep-keys.md": sweep_keys}


def _pages(root: Path) -> list[Path]:
    return sorted({p for pattern in PAGES for p in root.glob(pattern)})


def made(root: str | Path, build_parser) -> dict[Path, str]:
    """Every generated page and every page with blocks, as `make docs` would write it
    (`build_parser`: `ssct_drjit.cli.build_parser`)."""
    root = Path(root)
    out = {root / rel: make(root, build_parser) for rel, make in FILES.items()}
    for page in _pages(root):
        if page in out:
            continue
        text = page.read_text()

        def fill(m, _page=page):
            name = m.group("name")
            if name not in BLOCKS:
                from ..base.errors import SSCTError
                raise SSCTError(f"{_page}: unknown generated block '{name}' (known: {', '.join(BLOCKS)})")
            return m.group(1) + BLOCKS[name](root) + m.group(4)
        new = MARK.sub(fill, text)
        if new != text or MARK.search(text):
            out[page] = new
    return out


def stale(root: str | Path, build_parser) -> list[str]:
    """The pages (and blocks) whose committed text is not what `make docs` makes."""
    root = Path(root)
    bad = []
    for path, text in made(root, build_parser).items():
        old = path.read_text() if path.is_file() else ""
        if old == text:
            continue
        olds = {m.group("name"): m.group("body") for m in MARK.finditer(old)}
        news = {m.group("name"): m.group("body") for m in MARK.finditer(text)}
        names = [n for n in news if olds.get(n) != news[n]]
        bad.append(f"{path.relative_to(root)}" + (f" (block {', '.join(names)})" if names else ""))
    return bad


def write(root: str | Path, build_parser) -> list[Path]:
    """Rewrite the pages that are stale; returns them."""
    from ..base.files import write_text_atomic
    root = Path(root)
    written = []
    for path, text in made(root, build_parser).items():
        if not path.is_file() or path.read_text() != text:
            write_text_atomic(path, text)
            written.append(path)
    return written


TEASER = "docs/teaser.png"
TEASER_PANELS = (("reference/composite.png", "reference"), ("mip/composite.png", "SSCT, MIP"),
                 ("gaussian/composite.png", "SSCT, Gaussian stack"), ("mip/relerr.png", "error, MIP"),
                 ("gaussian/relerr.png", "error, Gaussian"))


def write_teaser(run_dir: str | Path, out: str | Path) -> Path:
    """The README's picture from an `ssct run` folder: `TEASER_PANELS` side by side, labelled."""
    import io

    from PIL import Image, ImageDraw

    from ..base.errors import SSCTError
    from ..base.files import write_bytes_atomic
    run_dir = Path(run_dir)
    missing = [f for f, _ in TEASER_PANELS if not (run_dir / f).is_file()]
    if missing:
        raise SSCTError(f"{run_dir}: not an `ssct run` folder ({missing[0]} is missing)")
    panels = [Image.open(run_dir / f).convert("RGB") for f, _ in TEASER_PANELS]
    w, h = panels[0].size
    label = 18
    sheet = Image.new("RGB", (w * len(panels) + 4 * (len(panels) - 1), h + label), "white")
    draw = ImageDraw.Draw(sheet)
    for i, (img, (_, text)) in enumerate(zip(panels, TEASER_PANELS)):
        x = i * (w + 4)
        sheet.paste(img.resize((w, h)), (x, label))
        draw.text((x + 4, 3), text, fill="black")
    buf = io.BytesIO()
    sheet.save(buf, "PNG", optimize=True)
    return write_bytes_atomic(Path(out), buf.getvalue())
