"""Where in a mission file: `MissionFileError` ("FILE:LINE: item N field F: message") and the
JSON and YAML loaders whose objects and arrays remember their offset or line, so that the
readers can name the line of a bad value.
"""

from __future__ import annotations

import json
import json.scanner
from pathlib import Path
from typing import Any

import yaml


class MissionFileError(ValueError):
    """A mission file that cannot be read or written: "FILE:LINE: item N field F: message"."""

    def __init__(self, path: Path | str, message: str, *, line: int | None = None,
                 item: int | None = None, field: str | None = None) -> None:
        self.path, self.line, self.item, self.field = str(path), line, item, field
        self.reason = message
        head = f"{path}:{line}" if line is not None else f"{path}"
        where = " ".join(p for p in (f"item {item}" if item is not None else "",
                                     f"field {field}" if field else "") if p)
        super().__init__(f"{head}: {where}: {message}" if where else f"{head}: {message}")


class _LDict(dict):
    """A dict that knows where in its source it started (pos: JSON offset, line: YAML)."""

    pos: int | None = None
    line: int | None = None
    key_lines: dict | None = None


class _LList(list):
    pos: int | None = None
    line: int | None = None


class _Src:
    """A source text and its path, to turn nodes into line numbers for errors."""

    def __init__(self, path: Path | str, text: str) -> None:
        self.path, self.text = path, text

    def line(self, node: Any, key: str | None = None) -> int | None:
        if getattr(node, "line", None) is not None:  # YAML
            key_lines = getattr(node, "key_lines", None) or {}
            return key_lines.get(key, node.line)
        pos = getattr(node, "pos", None)
        if pos is None:
            return None
        if key is not None:
            at = self.text.find(f'"{key}"', pos)
            pos = at if at >= 0 else pos
        return self.text.count("\n", 0, pos) + 1

    def error(self, message: str, node: Any = None, key: str | None = None, *,
              item: int | None = None, field: str | None = None) -> MissionFileError:
        return MissionFileError(self.path, message, line=self.line(node, key), item=item,
                                field=field)


def _json_load(text: str, path: Path | str) -> Any:
    """json.loads, with each object and array remembering its offset in the text."""
    decoder = json.JSONDecoder()
    parse_object, parse_array = decoder.parse_object, decoder.parse_array

    def located_object(s_and_end, *args):
        value, end = parse_object(s_and_end, *args)
        out = _LDict(value)
        out.pos = s_and_end[1] - 1
        return out, end

    def located_array(s_and_end, *args):
        value, end = parse_array(s_and_end, *args)
        out = _LList(value)
        out.pos = s_and_end[1] - 1
        return out, end

    decoder.parse_object, decoder.parse_array = located_object, located_array
    decoder.scan_once = json.scanner.py_make_scanner(decoder)
    try:
        return decoder.decode(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(path, f"not JSON: {exc.msg} (column {exc.colno})",
                               line=exc.lineno) from None
    except RecursionError:
        raise MissionFileError(path, "not JSON: nested too deeply") from None


class _YamlLoader(yaml.SafeLoader):
    """SafeLoader whose mappings and sequences remember their line (and their keys' lines)."""


def _yaml_map(loader: _YamlLoader, node: yaml.MappingNode) -> _LDict:
    loader.flatten_mapping(node)
    out, lines = _LDict(), {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, "a mapping key must be a plain value", key_node.start_mark
            ) from None
        if key in out:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=True)
        lines[key] = key_node.start_mark.line + 1
    out.line, out.key_lines = node.start_mark.line + 1, lines
    return out


def _yaml_seq(loader: _YamlLoader, node: yaml.SequenceNode) -> _LList:
    out = _LList(loader.construct_object(child, deep=True) for child in node.value)
    out.line = node.start_mark.line + 1
    return out


_YamlLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _yaml_map)
_YamlLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _yaml_seq)
