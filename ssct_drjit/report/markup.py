"""The HTML pieces every page shares: the page head with its style, and the Markdown the report
tables write (headings, paragraphs, pipe tables) as HTML."""
from __future__ import annotations

import html

_HEAD = ("<!doctype html><meta charset=utf-8><title>{title}</title><style>"
         "body{{font-family:system-ui,sans-serif;margin:2em;max-width:1400px}}"
         "img{{max-width:100%;margin:0 .5em .5em 0}} table{{border-collapse:collapse;margin:.5em 0}}"
         "td,th{{border:1px solid #ccc;padding:.25em .6em;text-align:right}} .warn{{color:#a60}}"
         "figure{{display:inline-block;margin:0 1em 1em 0}} figure img{{width:320px}} "
         "tr.win td{{background:#f4f8ff}} .cmp{{position:relative;display:inline-block;width:320px}}"
         ".cmp img{{width:320px;display:block;margin:0}} .cmp .top{{position:absolute;top:0;left:0;width:50%;"
         "overflow:hidden}} .cmp .top img{{max-width:none}} .cmp input{{width:320px}} "
         "figure.crop img{{width:auto;image-rendering:pixelated}} figure.video img{{width:auto;max-width:100%}}"
         "</style>")


def _md_table_html(cells: list[list[str]]) -> str:
    """An HTML table of Markdown table cells (first row the header; `**x**` cells bold)."""
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cells[0])
    body = "".join("<tr>" + "".join(
        f"<td><b>{html.escape(c.strip('*'))}</b></td>" if c.startswith("**") else f"<td>{html.escape(c)}</td>"
        for c in r) + "</tr>" for r in cells[1:])
    return f"<table><tr>{head}</tr>{body}</table>"


def _md_cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip("|").split("|")]


def md_html(md: str) -> str:
    """The Markdown the report tables write (`#` headings, paragraphs, pipe tables) as HTML."""
    out, table = [], []
    for ln in md.splitlines() + [""]:
        if ln.startswith("|"):
            if not ln.startswith("|---"):
                table.append(_md_cells(ln))
            continue
        if table:
            out.append(_md_table_html(table))
            table = []
        if ln.startswith("#"):
            level = min(len(ln) - len(ln.lstrip("#")) + 1, 4)     # '## x' under the page's h2: h3
            out.append(f"<h{level}>{html.escape(ln.lstrip('#').strip())}</h{level}>")
        elif ln.strip():
            out.append(f"<p>{html.escape(ln)}</p>")
    return "".join(out)
