"""Griffe extension for the API reference: Sphinx roles in docstrings as code.

jaxbeam's docstrings name other objects with Sphinx roles (``:func:`simulate```,
``:class:`~jaxbeam.SimulationError```), which Markdown would show as the literal role text. This
renders each as inline code of the name (``~`` keeps its last component, as Sphinx does).
"""

import re

import griffe

_ROLE = re.compile(r":(?:py:)?(?:func|class|mod|meth|attr|data|obj|exc|const):`(~?)([^`]+)`")


def _code(m):
    name = m.group(2).strip()
    if m.group(1):
        name = name.rsplit(".", 1)[-1]
    return f"`{name}`"


class RstRoles(griffe.Extension):
    def on_instance(self, *, obj, **kwargs):
        if obj.docstring is not None and ":" in obj.docstring.value:
            obj.docstring.value = _ROLE.sub(_code, obj.docstring.value)
