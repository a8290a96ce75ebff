"""Reading a YAML file a user wrote: UTF-8 text, valid syntax, no key given twice; one-line errors.

PyYAML's ``safe_load`` keeps the last of two equal keys silently (``hold_s: 1, hold_s: 2``
runs with 2), decodes any bytes it is given, and reports errors over several lines with a
source excerpt. :func:`load_yaml` refuses the first two and reduces the third to ``line,
column: problem``. Scenario files and ``track --config`` both read through it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml


class YamlFileError(ValueError):
    """The file is not UTF-8 YAML, or gives a key twice; the message starts with the file name."""


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping."""


def _construct_unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"the key {key!r} is given twice (lines {seen[key] + 1} and {key_node.start_mark.line + 1}); "
                "keep one", key_node.start_mark)
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping)


def yaml_problem(exc: yaml.YAMLError) -> str:
    """What PyYAML found wrong and where, on one line, without its source excerpt."""
    problem = getattr(exc, "problem", None) or " ".join(str(exc).split())
    mark = getattr(exc, "problem_mark", None)
    return f"line {mark.line + 1}, column {mark.column + 1}: {problem}" if mark is not None else problem


def load_yaml(path: str | Path, what: str = "file") -> Any:
    """The parsed content of ``path``; :class:`YamlFileError` for binary, non-UTF-8, invalid or duplicate-key files."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise YamlFileError(f"{path}: cannot be read ({err.strerror or err})") from None
    if b"\x00" in data[:4096] or data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise YamlFileError(f"{path}: not a text file (binary or UTF-16); save the {what} as UTF-8 YAML")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise YamlFileError(f"{path}: not UTF-8 text (byte {err.start}); save the {what} as UTF-8 YAML") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as err:
        raise YamlFileError(f"{path}: not valid YAML at {yaml_problem(err)}") from None
