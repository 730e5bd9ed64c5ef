"""A griffe extension for the docs build: Sphinx roles in pitchcal's docstrings -> cross-references.

The docstrings are Google style with reStructuredText roles (``:class:`~pitchcal.pipeline.Detector```,
``:func:`calibrate```, ``:mod:`.planar```). Markdown would show those verbatim, so each role becomes an optional
mkdocs-autorefs reference: a link where the object is rendered on some page, plain code text where it is not (an
optional reference never fails ``mkdocs build --strict``). A name is resolved the way a reader would: relative to
the object's own scopes (class, module, package), then as an absolute path. A trailing ``::`` (a reST literal
block) becomes ``:`` (a line of its own is dropped); the indented block after it is a Markdown code block already.
"""

from __future__ import annotations

import html
import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|exc|obj|const):`(?P<body>[^`]+)`")
_LITERAL = re.compile(r"::$", flags=re.MULTILINE)
_LITERAL_ALONE = re.compile(r"^[ \t]*::[ \t]*\n", flags=re.MULTILINE)


class RstRoles(griffe.Extension):
    """Rewrites every object's docstring once the package is loaded (before any docstring is parsed)."""

    def on_object(self, *, obj: griffe.Object, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        if obj.is_alias or obj.docstring is None:
            return
        text = obj.docstring.value
        if ":`" not in text and "::" not in text:
            return
        text = _ROLE.sub(lambda m: _reference(m["body"], obj, loader), text)
        obj.docstring.value = _LITERAL.sub(":", _LITERAL_ALONE.sub("", text))


def _reference(body: str, obj: griffe.Object, loader: griffe.GriffeLoader) -> str:
    """One role's body (``~a.b.C``, ``.planar``, ``title <a.b.C>``) -> an optional autorefs element."""
    body = body.strip()
    title = None
    explicit = re.fullmatch(r"(?P<title>.+?)\s*<(?P<target>[^>]+)>", body)
    if explicit:
        title, body = explicit["title"], explicit["target"]
    short = body.startswith("~")
    name = body.lstrip("~").rstrip("()")
    target = _resolve(name, obj, loader)
    if title is None:
        title = name.rsplit(".", 1)[-1] if short else name.lstrip(".")
        if body.endswith("()"):
            title += "()"
    return f'<autoref identifier="{html.escape(target)}" optional><code>{html.escape(title)}</code></autoref>'


def _resolve(name: str, obj: griffe.Object, loader: griffe.GriffeLoader) -> str:
    """The full path ``name`` means in ``obj``'s docstring; the name itself when nothing matches."""
    scopes = []
    scope: griffe.Object | None = obj if (obj.is_class or obj.is_module) else obj.parent
    while scope is not None:
        scopes.append(scope.path)
        scope = scope.parent
    if name.startswith("."):  # relative: a package's ``.planar``, a module's sibling
        module = obj if obj.is_module else obj.module
        base = module if module.is_package or module.parent is None else module.parent
        candidates = [base.path + name]
    else:
        candidates = [f"{s}.{name}" for s in scopes] + [name]
    for path in candidates:
        try:
            loader.modules_collection[path]
        except (KeyError, ValueError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            continue
        return path
    return candidates[-1]
