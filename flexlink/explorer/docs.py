"""docs/model.md as a page of the explorer (``GET /docs/model``), so that each field's help links to its section.

The page stays offline: the Markdown is shown as it is written (formulas in their TeX source), in blocks,
with every heading an element whose id is ``words.anchor`` of its text, as GitHub makes it. Every character
of the file is escaped; nothing of it becomes markup but the headings, the code blocks and inline code.
"""

import html
import pathlib
import re

from flexlink.explorer import words

ROUTE = "/docs/model"
SOURCE = pathlib.Path(__file__).resolve().parents[2] / words.MODEL_DOC  # the repository's docs/model.md


def headings(text):
    """``[(level, heading)]`` of a Markdown text, outside code blocks."""
    out, fenced = [], False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and (match := re.match(r"(#{1,6}) (.+)", line)):
            out.append((len(match.group(1)), match.group(2).strip()))
    return out


def _inline(text):
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", html.escape(text))


def _blocks(text):
    """The HTML of the Markdown ``text``: headings with ids, code blocks, the rest as paragraphs."""
    out, block, fenced = [], [], None
    for line in text.splitlines() + [""]:
        if fenced is not None:
            if line.startswith("```"):
                out.append("<pre>" + html.escape("\n".join(fenced)) + "</pre>")
                fenced = None
            else:
                fenced.append(line)
            continue
        heading = re.match(r"(#{1,6}) (.+)", line)
        if line.startswith("```") or heading or not line.strip():
            if block:
                out.append('<p class="md">' + _inline("\n".join(block)) + "</p>")
                block = []
            if line.startswith("```"):
                fenced = []
            elif heading:
                level, title = len(heading.group(1)), heading.group(2).strip()
                out.append(f'<h{level} id="{words.anchor(title)}">{_inline(title)}</h{level}>')
        else:
            block.append(line)
    return "\n".join(out)


def page(source=SOURCE):
    """The page of ``source`` (bytes of HTML); a short page that says so when the file is not there."""
    try:
        body = _blocks(source.read_text(encoding="utf-8"))
    except OSError:
        body = f"<p>{html.escape(words.MODEL_DOC)} is not installed with this copy of flexlink.</p>"
    return ('<!doctype html><html lang="en"><head><meta charset="utf-8"><title>Model and methods</title>'
            '<link rel="icon" href="data:,"><link rel="stylesheet" href="/static/explorer.css"></head>'
            '<body class="doc">'
            '<p><a href="/">back to the explorer</a></p>' + body + "</body></html>").encode()
