"""Griffe extension for the API reference: the package's docstrings use a little reStructuredText
(Sphinx roles such as :class:`~ibmdem_jax.errors.SceneError`, ``::`` literal blocks); mkdocstrings
renders docstrings as Markdown. This rewrites, in the loaded docstrings only (the source is not
touched):

- a Sphinx role ``:mod:`x```, ``:func:`x```, ``:class:`~a.b.C``` … to inline code (the last
  component for a ``~`` target);
- a paragraph ending in ``::`` followed by an indented block to the paragraph ending in ``:`` and a
  fenced text block.

Registered in mkdocs.yml under the Python handler's ``extensions``.
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:mod|func|class|data|meth|attr|obj|exc|const):`(~?)([^`]+)`")


def _role(m: re.Match) -> str:
    target = m.group(2).strip()
    if m.group(1):
        target = target.split(".")[-1]
    return f"`{target}`"


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip(" "))


def convert(text: str) -> str:
    text = ROLE.sub(_role, text)
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.rstrip().endswith("::") and not line.strip().startswith((">>>", "...")):
            base = _indent(line)
            j = i + 1
            while j < len(lines) and not lines[j].strip():
                j += 1
            block = []
            while j < len(lines) and (not lines[j].strip() or _indent(lines[j]) > base):
                block.append(lines[j])
                j += 1
            while block and not block[-1].strip():
                block.pop()
            if block:
                head = line.rstrip()[:-2].rstrip()
                if head.strip():
                    out.append(head + ":")
                cut = min(_indent(b) for b in block if b.strip())
                pad = " " * base
                out += ["", pad + "```text", *(pad + b[cut:] if b.strip() else "" for b in block), pad + "```", ""]
                i = j
                continue
        out.append(line)
        i += 1
    return "\n".join(out)


class RstToMarkdown(griffe.Extension):
    def on_object(self, *, obj, **kwargs) -> None:
        if obj.is_alias or obj.docstring is None:
            return
        obj.docstring.value = convert(obj.docstring.value)
