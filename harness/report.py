"""The report: ``<name>.md`` and ``<name>.html`` (figures embedded as base64 PNG, so the HTML file
alone is the whole report) from any number of :class:`Section` (paragraphs, tables, figures).
"""
from __future__ import annotations

import base64
import html
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Section", "Result", "write_report", "start"]


def start(out_dir) -> tuple[Path, float]:
    """A run's output folder (created) and its start time (time.perf_counter) [s]."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    return Path(out_dir), time.perf_counter()


@dataclass
class Section:
    """One part of the report: a title and an ordered list of blocks."""
    title: str
    blocks: list = field(default_factory=list)

    def text(self, text):
        """Add a paragraph (Markdown subset: blank-line paragraphs, ``- `` bullets, `code`, **bold**)."""
        self.blocks.append(("text", str(text).strip()))
        return self

    def table(self, header, rows, caption=""):
        """Add a table: header list of str, rows list of lists (cells converted with str)."""
        header = [str(h) for h in header]
        rows = [[str(c) for c in r] for r in rows]
        bad = [r for r in rows if len(r) != len(header)]
        if bad:
            raise ValueError(f"every table row must have {len(header)} cells, got {len(bad[0])}: {bad[0]}")
        self.blocks.append(("table", header, rows, str(caption)))
        return self

    def figure(self, png, caption=""):
        """Add a figure from a PNG file (kept by name in Markdown, embedded in HTML)."""
        self.blocks.append(("figure", Path(png), str(caption)))
        return self


@dataclass
class Result:
    """What every scenario returns: its report section, its key figures as numbers, the files it
    wrote, its wall time [s]."""
    section: Section
    numbers: dict
    files: list
    seconds: float = float("nan")


def _md_block(b, out_dir):
    if b[0] == "text":
        return [b[1], ""]
    if b[0] == "table":
        _, header, rows, caption = b
        cell = lambda s: s.replace("|", "\\|").replace("\n", " ")
        return ([f"*{caption}*", ""] if caption else []) + [
            "| " + " | ".join(cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|",
            *("| " + " | ".join(cell(c) for c in r) + " |" for r in rows), ""]
    _, png, caption = b
    rel = Path(os.path.relpath(Path(png).resolve(), Path(out_dir).resolve())).as_posix()
    return [f"![{caption}]({rel})", ""] + ([f"*{caption}*", ""] if caption else [])


def _markdown(sections, title, intro, out_dir):
    out = [f"# {title}", ""] + ([intro.strip(), ""] if intro else [])
    for sec in sections:
        out += [f"## {sec.title}", ""] + [line for b in sec.blocks for line in _md_block(b, out_dir)]
    return "\n".join(out).rstrip() + "\n"


def _inline(s):
    s = html.escape(s, quote=False)
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", s)


def _html_text(text):
    parts = []
    for para in re.split(r"\n\s*\n", text):
        lines = para.splitlines()
        if lines and all(ln.lstrip().startswith("- ") for ln in lines if ln.strip()):
            parts.append("<ul>" + "".join(f"<li>{_inline(ln.lstrip()[2:])}</li>" for ln in lines if ln.strip())
                         + "</ul>")
        else:
            parts.append(f"<p>{_inline(' '.join(ln.strip() for ln in lines))}</p>")
    return "\n".join(parts)


def _html_block(b):
    if b[0] == "text":
        return _html_text(b[1])
    if b[0] == "table":
        _, header, rows, caption = b
        cap = f"<caption>{_inline(caption)}</caption>" if caption else ""
        head = "".join(f"<th>{_inline(h)}</th>" for h in header)
        body = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in rows)
        return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
    _, png, caption = b
    data = base64.b64encode(Path(png).read_bytes()).decode("ascii")
    return (f"<figure><img alt=\"{html.escape(caption)}\" src=\"data:image/png;base64,{data}\">"
            f"<figcaption>{_inline(caption)}</figcaption></figure>")


_CSS = """body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.2em}td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}
th{background:#eee}caption{caption-side:top;font-style:italic;text-align:left;padding-bottom:3px}
figure{margin:1em 0}figure img{max-width:100%}figcaption{font-style:italic}code{background:#f3f3f3}"""


def _html(sections, title, intro):
    out = ["<!DOCTYPE html>", "<html lang=\"en\"><head><meta charset=\"utf-8\">",
           f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
           f"<h1>{html.escape(title)}</h1>"] + ([_html_text(intro)] if intro else [])
    for sec in sections:
        out += [f"<h2>{html.escape(sec.title)}</h2>"] + [_html_block(b) for b in sec.blocks]
    return "\n".join(out + ["</body></html>"]) + "\n"


def write_report(out_dir, sections, title="Reproduction report", intro="", name="report"):
    """Write ``<name>.md`` and ``<name>.html`` into out_dir; returns (md_path, html_path)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sections = [s for s in sections if s is not None]
    md, page = out_dir / f"{name}.md", out_dir / f"{name}.html"
    md.write_text(_markdown(sections, title, intro, out_dir), encoding="utf-8")
    page.write_text(_html(sections, title, intro), encoding="utf-8")
    return md, page
