"""Griffe extension of the documentation site: Sphinx roles in the docstrings become links.

The docstrings are NumPy style and name other objects with Sphinx roles (``:func:`quat_exp```,
``:class:`eskf.filter.Filter```, ``:meth:`Filter.update```). mkdocstrings renders Markdown, so
this extension rewrites each role before rendering:

* to a cross-reference ``[`quat_exp`][eskf.quaternion.quat_exp]`` when the target is a public
  object of the package that the API pages render (a module, or an object with a docstring), resolved like Sphinx does (the full path, then relative to the
  docstring's class, module and package). autorefs then links it, and ``mkdocs build --strict``
  fails when the target is not rendered on any page: a public object a docstring points to must
  be in the API reference;
* to plain code otherwise (a private helper such as ``_fast._run_local``, a name of another
  package such as ``os.replace``), as Sphinx shows an unresolved role.

``mkdocs.yml`` loads it: ``extensions: [scripts/griffe_sphinx_roles.py:SphinxRoles]``.
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:func|class|mod|meth|attr|data|exc|obj|const):`(~?)([\w.]+)(\(\))?`")


def _public(path: str) -> bool:
    return not any(part.startswith("_") for part in path.split("."))


class SphinxRoles(griffe.Extension):
    """Rewrite Sphinx roles to autorefs cross-references or code spans (see the module)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        self._walk(pkg, pkg)

    def _walk(self, obj, pkg) -> None:
        if obj.docstring is not None:
            obj.docstring.value = ROLE.sub(lambda m: self._replace(m, obj, pkg), obj.docstring.value)
        for member in obj.members.values():
            if not member.is_alias and member.parent is obj:
                self._walk(member, pkg)

    def _resolve(self, target: str, obj, pkg) -> str | None:
        scopes = []
        scope = obj
        while scope is not None:
            scopes.append(scope.path)
            scope = scope.parent
        candidates = [target] + [f"{s}.{target}" for s in scopes]
        for path in candidates:
            if not path.startswith(pkg.name + ".") and path != pkg.name:
                continue
            try:
                found = pkg.modules_collection.get_member(path)
            except (KeyError, ValueError, griffe.AliasResolutionError, griffe.CyclicAliasError):
                continue
            try:
                final = found.final_target if found.is_alias else found
            except (griffe.AliasResolutionError, griffe.CyclicAliasError):
                continue
            # a public re-export (eskf.viz.rerun_logger.make_blueprint of viz._layout) is rendered
            # where it is exported: link there
            return (found.path if found.is_alias and _public(found.path) else final.path), final
        return None

    def _replace(self, m: re.Match, obj, pkg) -> str:
        tilde, target, call = m.group(1), m.group(2), m.group(3) or ""
        shown = (target.rsplit(".", 1)[-1] if tilde else target) + call
        found = self._resolve(target, obj, pkg)
        if found is None:
            return f"`{shown}`"
        path, final = found
        # mkdocstrings renders public objects with a docstring (and modules): link those only
        if not _public(path) or (final.docstring is None and not final.is_module):
            return f"`{shown}`"
        return f"[`{shown}`][{path}]"
