"""The template registry: a name maps to a template and to a stable integer id, and back.

Ids are fixed by the table below, not by position, so adding a template never renumbers the others
(classifier heads index by id). The name is only a referent.
"""

from __future__ import annotations

from .composite import COMPOSITES
from .geometric import BASIC_GEOMETRIC
from .kinematic import KINEMATIC
from .template import Template

# Stable ids: append new entries, never reuse or change one.
_IDS: dict[str, int] = {
    "cuboid": 0, "cylinder": 1, "ring": 2, "tube": 3,
    "revolute": 4, "prismatic": 5,
    "bar_handle": 6, "ring_handle": 7, "knob": 8, "lever": 9,
    "panel": 10, "drawer": 11, "round_container": 12,
}
_TEMPLATES: dict[str, Template] = {t.name: t for t in BASIC_GEOMETRIC + KINEMATIC + COMPOSITES}
assert set(_TEMPLATES) == set(_IDS), "every built-in template needs a stable id"
_NAMES = {i: n for n, i in _IDS.items()}
KINDS = ("geometric", "kinematic")


def names(kind: str | None = None) -> list[str]:
    """Sorted template names, all or of one kind ("geometric" or "kinematic")."""
    if kind is not None and kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}; valid kinds: {', '.join(KINDS)}")
    return sorted(n for n, t in _TEMPLATES.items() if kind is None or t.kind == kind)


def get(name: str) -> Template:
    """The template called `name`; KeyError listing the valid names otherwise."""
    if name not in _TEMPLATES:
        raise KeyError(f"unknown template {name!r}; valid names: {', '.join(names())}")
    return _TEMPLATES[name]


def template_id(name: str) -> int:
    """Stable integer id of a template name."""
    get(name)
    return _IDS[name]


def template_name(template_id: int) -> str:
    """Name of a stable id; KeyError listing the valid ids otherwise."""
    if template_id not in _NAMES:
        raise KeyError(f"unknown template id {template_id!r}; valid ids: {sorted(_NAMES)}")
    return _NAMES[template_id]


def register(template: Template, template_id: int) -> None:
    """Add a user template under a new name and a new id (both must be unused)."""
    if template.kind not in KINDS:
        raise ValueError(f"template {template.name!r} has kind {template.kind!r}; valid kinds: {', '.join(KINDS)}")
    if template.name in _TEMPLATES:
        raise ValueError(f"template name {template.name!r} is already registered")
    if template_id in _NAMES:
        raise ValueError(f"template id {template_id} is already used by {_NAMES[template_id]!r}")
    _TEMPLATES[template.name] = template
    _IDS[template.name] = template_id
    _NAMES[template_id] = template.name


def unregister(name: str) -> None:
    """Remove a user template added by `register` (built-ins cannot be removed)."""
    if name in {t.name for t in BASIC_GEOMETRIC + KINEMATIC + COMPOSITES}:
        raise ValueError(f"{name!r} is built in and cannot be unregistered")
    get(name)
    del _TEMPLATES[name]
    del _NAMES[_IDS.pop(name)]
