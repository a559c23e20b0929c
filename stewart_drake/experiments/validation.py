"""Checks that Drake's typed YAML loading and the dataclasses' ``validate`` leave open: an
empty document, duplicate keys, quoted numbers, the ``simulator`` section, the scenario's
name (it names the results folder) and a relative ``csv_file``; and the one-line
explanation of what Drake's loader refused (:func:`explain_refusal`).

Each raises :class:`.ConfigurationError` with one line naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import re
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed

from stewart_drake.framework.errors import ConfigurationError, require

#: A scenario name becomes the folder results/<name>_<controller>: no separators, no '..'.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")
#: simulator.target_realtime_rate: 0 (as fast as possible) or within these bounds.
REALTIME_RATE_RANGE = (0.1, 100.0)
_NUMBERS = (float, int)
#: libyaml's parser when PyYAML has it (about 10x faster; the same nodes and marks).
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def check_document(text: str, where: str, schema, field_types) -> None:
    """Refuse an empty document (say to write ``{}``), a key given twice in a mapping and
    a quoted number where the schema (a dataclass, through ``field_types(schema)``) wants
    a number. YAML syntax errors are left to the loader."""
    try:
        root = yaml.compose(text, Loader=_LOADER)
    except yaml.YAMLError:
        return
    if root is None:
        raise ConfigurationError(
            f"{where} is invalid: it is empty (write {{}} to run the defaults)"
        )
    _walk(root, schema, "", where, field_types)


def _walk(node, schema, key: str, where: str, field_types) -> None:
    schema = union_member(schema, _checked_tag(node, schema, key, where))
    if isinstance(node, yaml.MappingNode):
        _walk_mapping(node, schema, key, where, field_types)
    elif isinstance(node, yaml.SequenceNode):
        args = typing.get_args(schema) if typing.get_origin(schema) is list else ()
        for i, item in enumerate(node.value):
            _walk(item, args[0] if len(args) == 1 else None, f"{key}[{i}]", where, field_types)
    elif isinstance(node, yaml.ScalarNode) and schema in _NUMBERS and node.style in ("'", '"'):
        raise ConfigurationError(
            f"{where} is invalid: key {key!r}: {node.style}{node.value}{node.style} is a "
            f"quoted string; a number must be written without quotes"
        )


def _walk_mapping(node, schema, key: str, where: str, field_types) -> None:
    fields = field_types(schema) if schema is not None else None
    seen = {}
    for key_node, value_node in node.value:
        name = key_node.value
        path = f"{key}.{name}" if key else str(name)
        if name != "<<" and name in seen:
            raise ConfigurationError(
                f"{where} is invalid: key {path!r} is given twice (lines {seen[name]} "
                f"and {key_node.start_mark.line + 1})"
            )
        seen[name] = key_node.start_mark.line + 1
        _walk(value_node, (fields or {}).get(name), path, where, field_types)


def _checked_tag(node, schema, key: str, where: str) -> str | None:
    """A node's local tag ``!Name``, refused unless it names a type the key accepts."""
    tag = node.tag if node.tag.startswith("!") and not node.tag.startswith("!!") else None
    if tag is None or schema is None:
        return tag
    members = (
        [m for m in typing.get_args(schema) if m is not type(None)]
        if typing.get_origin(schema) is typing.Union
        else [schema]
    )
    names = [getattr(m, "__name__", str(m)) for m in members]
    if tag[1:] not in names:
        raise ConfigurationError(
            f"{where} is invalid: key {key!r}: the tag {tag} names no type this key "
            f"accepts (allowed: {', '.join(names)}; a controller of your own is made "
            "known by importing the module that registers it, e.g. with --plugin)"
        )
    return tag


def check_simulator(config, prefix: str = "simulator") -> None:
    """Drake's SimulatorConfig fields that a run depends on."""
    from pydrake.systems.analysis import GetIntegrationSchemes

    schemes = GetIntegrationSchemes()
    require(
        config.integration_scheme in schemes,
        f"{prefix}.integration_scheme",
        config.integration_scheme,
        f"one of {schemes}",
    )
    require(
        _finite(config.accuracy) and 0 < config.accuracy < 1,
        f"{prefix}.accuracy",
        config.accuracy,
        "(0, 1)",
    )
    require(
        _finite(config.max_step_size) and 0 < config.max_step_size <= 0.1,
        f"{prefix}.max_step_size",
        config.max_step_size,
        "(0, 0.1] s",
    )
    require(
        _finite(config.start_time) and config.start_time == 0,
        f"{prefix}.start_time",
        config.start_time,
        "0 (a run starts at t = 0, where its command and logs begin)",
    )
    lo, hi = REALTIME_RATE_RANGE
    rate = config.target_realtime_rate
    require(
        _finite(rate) and (rate == 0 or lo <= rate <= hi),
        f"{prefix}.target_realtime_rate",
        rate,
        f"0 (as fast as possible) or [{lo:g}, {hi:g}] (times real time)",
    )
    require(
        config.publish_every_time_step is False,
        f"{prefix}.publish_every_time_step",
        config.publish_every_time_step,
        "false (the loggers publish every logging.period; publishing at every integrator "
        "step adds rows that misalign the logs)",
    )
    require(
        isinstance(config.use_error_control, bool),
        f"{prefix}.use_error_control",
        config.use_error_control,
        "true or false",
    )


def check_name(name, field: str = "name", folder: str = "results/<name>_<controller>") -> None:
    """A name that becomes a folder (a scenario's: ``results/<name>_<controller>``; a
    study's: ``results/studies/<name>``): refused (never rewritten) unless it stays inside
    its parent folder."""
    require(
        isinstance(name, str) and NAME_PATTERN.fullmatch(name) is not None and ".." not in name,
        field,
        name,
        "1-100 letters, digits, '_', '-' or '.', starting with a letter or digit, without "
        f"'..' or path separators (it names the folder {folder})",
    )


def resolve_csv_file(command, scenario_file) -> None:
    """A relative ``command.csv_file`` resolves against the scenario file's folder (or the
    current folder for a scenario given as text); made absolute here, and refused with
    both paths named when missing."""
    name = command.csv_file
    if not isinstance(name, str) or not name or Path(name).is_absolute():
        return
    base = Path(scenario_file).resolve().parent if scenario_file is not None else Path.cwd()
    resolved = base / name
    require(
        resolved.is_file(),
        "command.csv_file",
        name,
        f"an existing CSV file (a relative path resolves against the "
        f"{'scenario file' if scenario_file is not None else 'current'} folder: "
        f"{resolved} does not exist)",
    )
    command.csv_file = str(resolved)


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def union_member(schema, tag: str | None):
    """For a ``Union[...]`` field, the member a YAML ``tag`` (``!ClassName``) selects, or
    the first (an untagged mapping, as Drake's loader reads it); any other schema as it is."""
    if typing.get_origin(schema) is not typing.Union:
        return schema
    members = [m for m in typing.get_args(schema) if m is not type(None)]
    if tag:
        for member in members:
            if getattr(member, "__name__", None) == tag.lstrip("!"):
                return member
    return members[0] if members else None


class _PlainLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """PyYAML's safe loader, which keeps a local tag ``!Name`` of a mapping as its
    ``_tag`` key (Drake's convention for the variant a mapping selects)."""


def _tagged_mapping(loader, suffix, node):
    value = loader.construct_mapping(node, deep=True) if isinstance(node, yaml.MappingNode) else {}
    return {"_tag": f"!{suffix}", **value}


_PlainLoader.add_multi_constructor("!", _tagged_mapping)


def plain_yaml(text: str):
    """``text`` as plain YAML data (dicts, lists, scalars), a local tag ``!Name`` of a
    mapping kept as its ``_tag`` key."""
    return yaml.load(text, Loader=_PlainLoader)  # noqa: S506 - a safe loader plus one tag


def _one_line(error: Exception) -> str:
    return " ".join(str(error).split()) or type(error).__name__


def explain_refusal(text: str, error: Exception, schema, child_name: str | None = None) -> str:
    """Drake's message for a refused document of ``schema`` (a dataclass, e.g. the
    Scenario), prefixed with the key it is about.

    Drake names unknown keys but not their parents, and a wrong type only by its value
    ("could not convert string to float: 'abc'"); so each entry of the document is loaded
    alone, at its place in an otherwise empty document, until the one Drake refuses is found.
    """
    try:
        data = plain_yaml(text)
    except yaml.YAMLError:
        return _one_line(error)
    if child_name is not None and isinstance(data, dict):
        data = data.get(child_name)
    if not isinstance(data, dict):
        return f"the top level must be a mapping of scenario keys, not {type(data).__name__}"
    found = _find_refused_entry(data, schema, "", lambda value: value, schema)
    if found is None:
        return _one_line(error)
    key, message = found
    return f"key {key!r}: {message}"


def field_types(schema) -> dict | None:
    """Field name -> type of a dataclass or of a Drake pybind struct (``__fields__``)."""
    if dataclasses.is_dataclass(schema):
        return typing.get_type_hints(schema)
    fields = getattr(schema, "__fields__", None)
    if isinstance(fields, tuple) and all(hasattr(f, "name") for f in fields):
        return {f.name: f.type for f in fields}
    return None


def _find_refused_entry(value, schema, key: str, wrap, root):
    """``(dotted key, message)`` of the first entry under ``value`` that Drake refuses, or
    None. ``wrap(v)`` places ``v`` at ``key`` in a document of ``root`` that is otherwise
    empty."""
    schema = union_member(schema, value.get("_tag") if isinstance(value, dict) else None)
    fields = field_types(schema)
    if fields is not None:
        return _refused_in_mapping(value, schema, fields, key, wrap, root)
    if typing.get_origin(schema) is list:
        return _refused_in_list(value, schema, key, wrap, root)
    try:
        yaml_load_typed(schema=root, data=yaml.safe_dump(wrap(value)), defaults=root())
    except Exception as error:  # noqa: BLE001 - any refusal is the answer
        return key, _one_line(error)
    return None


def _refused_in_mapping(value, schema, fields: dict, key: str, wrap, root):
    if not isinstance(value, dict):
        return key, (
            f"expected a mapping of {schema.__name__} keys, got {type(value).__name__} {value!r}"
        )
    tag = {"_tag": value["_tag"]} if "_tag" in value else {}
    for name, sub in value.items():
        if name == "_tag":
            continue
        path = f"{key}.{name}" if key else str(name)
        if name not in fields:
            return path, f"unknown key (known here: {', '.join(fields)})"
        found = _find_refused_entry(
            sub, fields[name], path, lambda v, n=name, w=wrap, t=tag: w({**t, n: v}), root
        )
        if found is not None:
            return found
    return None


def _refused_in_list(value, schema, key: str, wrap, root):
    (item_schema,) = typing.get_args(schema)
    if not isinstance(value, list):
        shown = "null" if value is None else f"{type(value).__name__} {value!r}"
        return key, (
            f"expected a list of {getattr(item_schema, '__name__', item_schema)} "
            f"entries (e.g. [{{...}}, {{...}}], or [] for none), got {shown}"
        )
    for i, sub in enumerate(value):
        found = _find_refused_entry(
            sub, item_schema, f"{key}[{i}]", lambda v, w=wrap: w([v]), root
        )
        if found is not None:
            return found
    return None
