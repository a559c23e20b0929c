"""``--set KEY=VALUE``: change any field of a scenario from the command line, before it is
validated, instead of one option per field.

``KEY`` is the dotted path of the field (``controller.robust.r0``, ``plant.friction.enabled``,
``command.sinusoids[1].amplitude``); ``VALUE`` is YAML (``3``, ``false``, ``[1, 2, 3]``,
``{axis: z, amplitude: 1, frequency: 2}``). The overrides become one YAML document loaded
onto the scenario with ``yaml_load_typed(..., defaults=scenario)`` (Drake's
``hardware_sim`` applies its ``--scenario_text`` the same way); a refused one raises
:class:`ConfigurationError` naming the ``--set`` item and the key.
"""

import copy
import re

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from stewart_drake.experiments.validation import explain_refusal, plain_yaml
from stewart_drake.framework.errors import ConfigurationError

_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def _fail(item: str, why: str):
    raise ConfigurationError(f"--set {item!r} is invalid: {why}")


def parse(item: str) -> tuple[list, object]:
    """``"a.b[2].c=VALUE"`` -> (``["a", "b", 2, "c"]``, the YAML value)."""
    key, sep, text = item.partition("=")
    if not sep or not key.strip():
        _fail(item, "expected KEY=VALUE, e.g. controller.kind=NCFFC")
    path = []
    for part in key.strip().split("."):
        match = _PART.match(part)
        if match is None:
            _fail(item, f"{part!r} is not a field name (letters, digits, _) with optional [index]")
        path.append(match.group(1))
        path += [int(i) for i in re.findall(r"\[(\d+)\]", match.group(2))]
    try:
        value = plain_yaml(text) if text.strip() else ""  # a tag !Name kept as _tag
    except yaml.YAMLError as error:
        _fail(item, f"the value is not YAML ({' '.join(str(error).split())})")
    return path, value


def _dotted(path: list) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")


def _set(document: dict, current: dict, path: list, value, item: str) -> None:
    """Put ``value`` at ``path`` in ``document``; a list on the way is copied whole from
    ``current`` (the scenario as YAML), since a YAML document replaces lists, not items."""
    node, here = document, current
    for i, key in enumerate(path[:-1]):
        here = here[key] if isinstance(here, (dict, list)) and _has(here, key) else None
        if isinstance(path[i + 1], int):
            if not isinstance(here, list):
                _fail(item, f"key {_dotted(path[: i + 1])!r} is not a list")
            node[key] = node.get(key) if isinstance(node.get(key), list) else copy.deepcopy(here)
            node = node[key]
        else:
            if isinstance(node, list):
                if not _has(node, key):
                    _fail(
                        item,
                        f"index {key} is out of range for "
                        f"{_dotted(path[:i])!r} (length {len(node)})",
                    )
                node = node[key]
                continue
            node = node.setdefault(key, {})
            if isinstance(here, dict) and "_tag" in here:  # keep the variant it holds
                node["_tag"] = here["_tag"]
    last = path[-1]
    if isinstance(last, int):
        if not _has(node, last):
            _fail(
                item,
                f"index {last} is out of range for {_dotted(path[:-1])!r} (length {len(node)})",
            )
    node[last] = value


def _has(container, key) -> bool:
    if isinstance(container, list):
        return isinstance(key, int) and 0 <= key < len(container)
    return key in container


def apply(scenario, items) -> object:
    """A copy of ``scenario`` with every ``KEY=VALUE`` of ``items`` applied (in order; a
    later one wins), not yet validated."""
    current = plain_yaml(yaml_dump_typed(scenario))
    result = copy.deepcopy(scenario)
    for item in items:
        path, value = parse(item)
        document = {}
        _set(document, current, path, value, item)
        text = yaml.safe_dump(document)
        try:
            result = yaml_load_typed(schema=type(scenario), data=text, defaults=result)
        except (RuntimeError, ValueError, TypeError, AssertionError, AttributeError) as error:
            _fail(item, explain_refusal(text, error, type(scenario)))
        current = plain_yaml(yaml_dump_typed(result))
    return result
